"""Aggregate per-episode records into the run's ``summary.json``.

Schema (every key always present; a statistic over no episode is ``null``)::

    n_episodes            records in the set (ok + error)
    n_ok, n_errors        finished episodes, and episodes with status "error"
    errors                {exception, timeout, worker_died}: error counts by error_kind
    success_rate          mean of metrics.success over ok episodes
    spl                   mean of metrics.spl over ok episodes
    eps_pos_m_mean        mean / median final position error (m), ok episodes
    eps_pos_m_median
    eps_head_deg_mean     mean / median final heading error (deg), ok episodes
    eps_head_deg_median
    geometry_calls_mean   mean geometry-backend calls per ok episode
    steps_mean            mean steps per ok episode
    n_failed              ok episodes with success == 0
    failures              {wrong_pose, goal_not_found, stuck, premature_acceptance,
                           correct_region_rejected, other}: counts over failed episodes
    wall_time_s_total     summed episode wall time (not comparable across machines)

Errors are excluded from the means (a broken scene says nothing about the agent)
and counted in ``n_errors``; report them alongside the success rate.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from anyimagenav.eval.records import FAILURE_LABELS, STATUS_OK, ErrorKind

__all__ = ["SUMMARY_KEYS", "summarize"]

SUMMARY_KEYS: tuple[str, ...] = (
    "n_episodes",
    "n_ok",
    "n_errors",
    "errors",
    "success_rate",
    "spl",
    "eps_pos_m_mean",
    "eps_pos_m_median",
    "eps_head_deg_mean",
    "eps_head_deg_median",
    "geometry_calls_mean",
    "steps_mean",
    "n_failed",
    "failures",
    "wall_time_s_total",
)
"""The keys of :func:`summarize`'s result, in order."""


def _mean(values: Sequence[float]) -> float | None:
    return float(statistics.fmean(values)) if values else None


def _median(values: Sequence[float]) -> float | None:
    return float(statistics.median(values)) if values else None


def _metric(records: Iterable[Mapping[str, Any]], key: str) -> list[float]:
    out = []
    for r in records:
        v = r.get("metrics", {}).get(key)
        if v is not None:
            out.append(float(v))
    return out


def summarize(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Compute the run summary from result records (one per episode).

    Args:
        records: Result records (see :mod:`anyimagenav.eval.records`), one per episode;
            pass :func:`~anyimagenav.eval.records.latest_by_id` values when a file
            holds retries.

    Returns:
        A dict with exactly :data:`SUMMARY_KEYS`.

    Example:
        >>> s = summarize([{"episode_id": "a", "status": "ok", "failure": None,
        ...                 "metrics": {"success": 1.0, "spl": 0.5, "eps_pos_m": 0.1,
        ...                             "eps_head_deg": 2.0}}])
        >>> s["success_rate"], s["spl"], s["failures"]["stuck"]
        (1.0, 0.5, 0)
    """
    recs = list(records)
    ok = [r for r in recs if r.get("status") == STATUS_OK]
    success = _metric(ok, "success")
    failed = [r for r in ok if not r.get("metrics", {}).get("success")]
    failures = {label: 0 for label in FAILURE_LABELS}
    failures["other"] = 0
    for r in failed:
        label = r.get("failure")
        failures[label if label in failures else "other"] += 1
    errors = {kind.value: 0 for kind in ErrorKind}
    for r in recs:
        if r.get("status") != STATUS_OK:
            # Records written before error_kind existed were all exceptions.
            kind = str(r.get("error_kind") or ErrorKind.EXCEPTION.value)
            errors[kind] = errors.get(kind, 0) + 1
    return {
        "n_episodes": len(recs),
        "n_ok": len(ok),
        "n_errors": len(recs) - len(ok),
        "errors": errors,
        "success_rate": _mean(success),
        "spl": _mean(_metric(ok, "spl")),
        "eps_pos_m_mean": _mean(_metric(ok, "eps_pos_m")),
        "eps_pos_m_median": _median(_metric(ok, "eps_pos_m")),
        "eps_head_deg_mean": _mean(_metric(ok, "eps_head_deg")),
        "eps_head_deg_median": _median(_metric(ok, "eps_head_deg")),
        "geometry_calls_mean": _mean([float(r.get("geometry_calls", 0)) for r in ok]),
        "steps_mean": _mean([float(r.get("steps", 0)) for r in ok]),
        "n_failed": len(failed),
        "failures": failures,
        "wall_time_s_total": float(sum(float(r.get("wall_time_s", 0.0)) for r in recs)),
    }
