"""Bootstrap confidence intervals over episodes (eval/bootstrap.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.eval.bootstrap import bootstrap_ci, ci_summary, proportion_ci


def test_constant_values_give_a_point_interval():
    assert bootstrap_ci([0.25] * 7) == (0.25, 0.25, 0.25)


def test_matches_a_naive_resampling_loop():
    x = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 0.3, 2.5])
    rng = np.random.default_rng([5, 0xB007])
    idx = rng.integers(0, x.size, size=(300, x.size))
    naive = [float(np.median(x[row])) for row in idx]
    lo, hi = np.quantile(naive, [0.05, 0.95])
    est, got_lo, got_hi = bootstrap_ci(x, "median", level=0.9, n_resamples=300, seed=5)
    assert (est, got_lo, got_hi) == (1.0, float(lo), float(hi))
    # A callable statistic goes through the same resamples.
    assert bootstrap_ci(x, np.median, level=0.9, n_resamples=300, seed=5) == (est, lo, hi)


def test_seeded_and_seed_sensitive():
    x = np.random.default_rng(1).random(40)
    assert bootstrap_ci(x, seed=3) == bootstrap_ci(x, seed=3)
    assert bootstrap_ci(x, seed=3) != bootstrap_ci(x, seed=4)


def test_interval_width_matches_the_normal_approximation():
    # 200 Bernoulli(0.3) episodes: the 95 % interval of the mean is about
    # +-1.96 sqrt(p (1 - p) / n) = +-0.0635 around the sample mean.
    x = (np.random.default_rng(0).random(200) < 0.3).astype(float)
    est, lo, hi = bootstrap_ci(x, n_resamples=4000, seed=0)
    half = 1.96 * math.sqrt(est * (1 - est) / x.size)
    assert lo < est < hi
    assert hi - lo == pytest.approx(2 * half, rel=0.1)


def test_empty_and_bad_input():
    est, lo, hi = bootstrap_ci([])
    assert math.isnan(est) and math.isnan(lo) and math.isnan(hi)
    with pytest.raises(ConfigError, match="level"):
        bootstrap_ci([1.0], level=1.0)
    with pytest.raises(ConfigError, match="n_resamples"):
        bootstrap_ci([1.0], n_resamples=0)
    with pytest.raises(ConfigError, match="finite"):
        bootstrap_ci([1.0, math.nan])
    with pytest.raises(ConfigError, match="statistic"):
        bootstrap_ci([1.0], "mode")


def _rec(eid, task, diff, success, pos, calls, status="ok"):
    return {
        "episode_id": eid, "status": status, "task": task, "difficulty": diff,
        "metrics": {"success": float(success), "spl": 0.5 * success, "eps_pos_m": pos,
                    "eps_head_deg": None if pos is None else 10.0 * pos},
        "geometry_calls": calls,
    }  # fmt: skip


def test_ci_summary_groups_every_prefix():
    recs = [
        _rec("a", "imagenav", "easy", 1, 0.1, 10),
        _rec("b", "imagenav", "easy", 0, 3.0, 30),
        _rec("c", "imagenav", "hard", 1, 0.2, 20),
        _rec("d", "instance_imagenav", "easy", 1, 0.4, 40),
        _rec("e", "instance_imagenav", "easy", 0, None, 0, status="error"),
    ]
    s = ci_summary(recs, by=("task", "difficulty"), n_resamples=200)
    assert sorted(s) == [
        "all", "imagenav", "imagenav/easy", "imagenav/hard", "instance_imagenav",
        "instance_imagenav/easy",
    ]  # fmt: skip
    assert s["all"]["n"] == 4 and s["all"]["n_errors"] == 1
    assert s["all"]["success"]["mean"][0] == 0.75
    assert s["imagenav"]["eps_pos_m"]["mean"][0] == pytest.approx(3.3 / 3)
    assert s["imagenav"]["eps_pos_m"]["median"][0] == pytest.approx(0.2)
    assert s["imagenav/easy"]["geometry_calls"]["mean"][0] == 20.0
    assert s["instance_imagenav/easy"]["n_errors"] == 1
    # One success of one: the Wilson interval, not a bootstrap point [1, 1].
    lo = s["imagenav/hard"]["success"]["mean"][1]
    assert s["imagenav/hard"]["success"]["mean"][::2] == [1.0, 1.0]
    assert lo == pytest.approx(1.0 / (1.0 + _Z95**2), abs=1e-4)
    # The other metrics keep the bootstrap (a point for one value).
    assert s["imagenav/hard"]["eps_pos_m"]["mean"] == [0.2, 0.2, 0.2]


# The 97.5 % quantile of the standard normal.
_Z95 = 1.959963984540054


def _wilson(k, n, z=_Z95):
    # Wilson (1927): (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n).
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return p, (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


@pytest.mark.parametrize(("k", "n"), [(18, 20), (58, 60), (0, 12), (7, 7)])
def test_proportion_ci_is_the_wilson_interval(k, n):
    got = proportion_ci(k, n)
    assert got == pytest.approx(_wilson(k, n), abs=1e-9)


def test_all_successes_get_an_interval_below_one():
    # 120 of 120: the bootstrap's [1, 1] would claim no episode could fail;
    # Wilson's lower bound is n / (n + z^2) = 0.969.
    est, lo, hi = proportion_ci(120, 120)
    assert (est, hi) == (1.0, 1.0)
    assert lo == pytest.approx(120 / (120 + _Z95**2), abs=1e-9)
    assert round(lo, 3) == 0.969
    recs = [_rec(str(i), "imagenav", "easy", 1, 0.01, 10) for i in range(120)]
    assert ci_summary(recs, n_resamples=50)["all"]["success"]["mean"] == [1.0, lo, 1.0]
    # 90 % coverage is narrower.
    assert proportion_ci(120, 120, level=0.9)[1] > lo


def test_proportion_ci_bad_input():
    est, lo, hi = proportion_ci(0, 0)
    assert math.isnan(est) and math.isnan(lo) and math.isnan(hi)
    with pytest.raises(ConfigError, match="successes"):
        proportion_ci(5, 4)
    with pytest.raises(ConfigError, match="successes"):
        proportion_ci(-1, 4)
    with pytest.raises(ConfigError, match="successes must be an integer"):
        proportion_ci(2.5, 4)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="n must"):
        proportion_ci(0, -1)
    with pytest.raises(ConfigError, match="level"):
        proportion_ci(1, 2, level=0.0)
