"""Bootstrap confidence intervals over episodes.

With 20-100 episodes a success rate moves by several points from one seed set to
the next; an interval says how much. :func:`bootstrap_ci` is the percentile
bootstrap (Efron & Tibshirani 1993, ch. 13): resample the episodes with
replacement, recompute the statistic, take the ``(1 - level) / 2`` and
``(1 + level) / 2`` quantiles. Seeded: the same values and seed give the same
interval.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.eval.records import STATUS_OK

__all__ = ["CI_METRICS", "bootstrap_ci", "ci_summary", "proportion_ci"]


def bootstrap_ci(
    values: Sequence[float] | NDArray[np.floating],
    statistic: Callable[[NDArray[np.float64]], float] | str = "mean",
    *,
    level: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Point estimate and percentile-bootstrap interval of a statistic over episodes.

    Args:
        values: (N,) one value per episode (e.g. success as 0/1, eps_pos in metres).
        statistic: ``"mean"``, ``"median"`` (both vectorised), or a function of an
            (N,) array returning a float (called once per resample).
        level: Coverage of the interval, in (0, 1).
        n_resamples: Bootstrap resamples.
        seed: Seed of the resampling.

    Returns:
        ``(estimate, low, high)``; all NaN when ``values`` is empty.

    Raises:
        ConfigError: ``level`` outside (0, 1), ``n_resamples < 1``, or a non-finite value.

    Example:
        >>> est, lo, hi = bootstrap_ci([1, 1, 1, 0], seed=0)
        >>> est, lo <= est <= hi
        (0.75, True)
    """
    if not 0.0 < level < 1.0:
        raise ConfigError(f"level must be in (0, 1), got {level}")
    if not (isinstance(n_resamples, int) and n_resamples >= 1):
        raise ConfigError(f"n_resamples must be a positive integer, got {n_resamples!r}")
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.size == 0:
        return math.nan, math.nan, math.nan
    if not np.all(np.isfinite(x)):
        raise ConfigError("bootstrap_ci: values must be finite")
    rng = np.random.default_rng([int(seed), 0xB007])
    idx = rng.integers(0, x.size, size=(n_resamples, x.size))
    samples = x[idx]
    if statistic == "mean":
        est, stats = float(x.mean()), samples.mean(axis=1)
    elif statistic == "median":
        est, stats = float(np.median(x)), np.median(samples, axis=1)
    elif callable(statistic):
        est = float(statistic(x))
        stats = np.array([float(statistic(s)) for s in samples])
    else:
        raise ConfigError(f"statistic must be 'mean', 'median' or a function, got {statistic!r}")
    lo, hi = np.quantile(stats, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return est, float(lo), float(hi)


def proportion_ci(successes: int, n: int, *, level: float = 0.95) -> tuple[float, float, float]:
    """Point estimate and Wilson score interval of a success rate.

    Args:
        successes: Episodes that succeeded, in ``[0, n]``.
        n: Episodes.
        level: Coverage of the interval, in (0, 1).

    Returns:
        ``(successes / n, low, high)``; all NaN when ``n`` is 0.

    Raises:
        ConfigError: ``level`` outside (0, 1), a negative ``n``, or ``successes``
            outside ``[0, n]``.

    Example:
        >>> est, lo, hi = proportion_ci(120, 120)
        >>> est, round(lo, 3), hi
        (1.0, 0.969, 1.0)
    """
    if not 0.0 < level < 1.0:
        raise ConfigError(f"level must be in (0, 1), got {level}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ConfigError(f"n must be a non-negative integer, got {n!r}")
    if isinstance(successes, bool) or not isinstance(successes, (int, np.integer)):
        raise ConfigError(f"successes must be an integer, got {successes!r}")
    if not 0 <= successes <= n:
        raise ConfigError(f"successes must be in [0, n={n}], got {successes}")
    if n == 0:
        return math.nan, math.nan, math.nan
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return successes / n, float(max(0.0, ci.low)), float(min(1.0, ci.high))


CI_METRICS: tuple[str, ...] = ("success", "spl", "eps_pos_m", "eps_head_deg", "geometry_calls")
"""What :func:`ci_summary` reports: the record's ``metrics`` keys and ``geometry_calls``."""


def _value(record: Mapping[str, Any], name: str) -> float | None:
    v = record.get(name) if name == "geometry_calls" else (record.get("metrics") or {}).get(name)
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def ci_summary(
    records: Iterable[Mapping[str, Any]],
    *,
    by: Sequence[str] = (),
    level: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Means, medians and intervals of the episode metrics, per group.

    Every interval is the percentile bootstrap of :func:`bootstrap_ci`, except the
    mean of ``success`` when every value is 0 or 1: that is a success rate, and it
    gets the Wilson score interval of :func:`proportion_ci` (a bootstrap interval
    of an all-success group is a point).

    Args:
        records: Result records (one per episode); only ``status == "ok"`` ones count.
        by: Record keys to group by (e.g. ``("task", "difficulty")``); every prefix
            of ``by`` is a group too, and ``"all"`` is every record.
        level: Interval coverage.
        n_resamples: Bootstrap resamples per statistic.
        seed: Resampling seed (the same for every group and statistic).

    Returns:
        ``{group: {"n": N, "n_errors": E, METRIC: {"mean": [est, lo, hi],
        "median": [est, lo, hi]}}}`` for each name in :data:`CI_METRICS` (NaN when
        no value); group names join the key values with ``"/"``.
    """
    recs = list(records)
    keys = list(by)
    groups: dict[str, list[Mapping[str, Any]]] = {"all": recs}
    for depth in range(1, len(keys) + 1):
        for r in recs:
            name = "/".join(str(r.get(k)) for k in keys[:depth])
            groups.setdefault(name, []).append(r)
    out: dict[str, dict[str, Any]] = {}
    for name, members in groups.items():
        ok = [r for r in members if r.get("status") == STATUS_OK]
        entry: dict[str, Any] = {"n": len(ok), "n_errors": len(members) - len(ok)}
        for metric in CI_METRICS:
            vals = [v for v in (_value(r, metric) for r in ok) if v is not None]
            rate = metric == "success" and bool(vals) and all(v in (0.0, 1.0) for v in vals)
            entry[metric] = {
                stat: list(
                    proportion_ci(int(sum(vals)), len(vals), level=level)
                    if rate and stat == "mean"
                    else bootstrap_ci(vals, stat, level=level, n_resamples=n_resamples, seed=seed)
                )
                for stat in ("mean", "median")
            }
        out[name] = entry
    return out
