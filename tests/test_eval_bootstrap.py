"""Bootstrap confidence intervals over episodes (eval/bootstrap.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.eval.bootstrap import bootstrap_ci, ci_summary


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
    assert s["imagenav/hard"]["success"]["mean"] == [1.0, 1.0, 1.0]
