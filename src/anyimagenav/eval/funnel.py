"""The failure funnel: where each failed episode was lost, from ground truth.

The episode runner stores per-episode funnel fields in the record's ``extra``
under ``"funnel"`` (:func:`anyimagenav.apps.funnel.episode_funnel` computes them
from the simulator's ground truth). This module holds the pure parts: the stage
of one episode (:func:`funnel_stage`) and the counts over a run
(:func:`aggregate_funnel`). The stages, in the order an episode passes them:

1. ``never_seen``: no frame the agent saw overlapped the goal view.
2. ``seen_not_verified``: some did, but no verification ran while one was in
   its window.
3. ``verified_rejected``: verification ran on the goal, but no estimate was
   ever accepted.
4. ``localized_wrong``: only wrong estimates (farther than the success radius
   from the goal) were accepted.
5. ``stopped_off_estimate``: a correct estimate was accepted, and the episode
   still failed (it was replaced or dropped, the agent got stuck, or stopped
   elsewhere).

A failed episode belongs to the first stage it did not pass.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from anyimagenav.eval.records import STATUS_OK

__all__ = ["FUNNEL_STAGES", "aggregate_funnel", "funnel_stage"]

FUNNEL_STAGES: tuple[str, ...] = (
    "never_seen",
    "seen_not_verified",
    "verified_rejected",
    "localized_wrong",
    "stopped_off_estimate",
)
"""The failure stages, in funnel order (see the module docstring)."""


def funnel_stage(fields: Mapping[str, Any], *, success: bool) -> str:
    """The funnel stage of one episode: ``"success"`` or one of :data:`FUNNEL_STAGES`.

    Args:
        fields: The episode's funnel fields; reads ``seen``, ``n_verifications_on_goal``,
            ``correct_estimate`` and ``wrong_estimate``.
        success: Whether the episode succeeded.

    Example:
        >>> funnel_stage({"seen": True, "n_verifications_on_goal": 3,
        ...               "correct_estimate": False, "wrong_estimate": True}, success=False)
        'localized_wrong'
    """
    if success:
        return "success"
    if not fields.get("seen"):
        return "never_seen"
    if not fields.get("n_verifications_on_goal"):
        return "seen_not_verified"
    if fields.get("correct_estimate"):
        return "stopped_off_estimate"
    if fields.get("wrong_estimate"):
        return "localized_wrong"
    return "verified_rejected"


def _group_key(record: Mapping[str, Any], by: str | None) -> str:
    if by is None:
        return "all"
    return str(record.get(by))


def aggregate_funnel(
    records: Iterable[Mapping[str, Any]], *, by: str | None = None
) -> dict[str, dict[str, Any]]:
    """Count the funnel over a run's records (pure; records without funnel fields skipped).

    Args:
        records: Result records (one per episode; pass ``latest_by_id`` values);
            only ``status == "ok"`` records with ``extra["funnel"]`` count.
        by: Group by this record key (e.g. ``"task"``); None: one group ``"all"``.

    Returns:
        ``{group: {...}}`` with ``n`` (episodes with funnel fields), ``n_success``,
        ``n_failed``, ``stages`` (count per :data:`FUNNEL_STAGES` name), ``reached``
        (failed episodes that passed each stage's test: ``seen``, ``verified_on_goal``,
        ``localized``, ``localized_correct``), ``wrong_accepted`` (episodes, success or
        not, in which a wrong estimate was accepted), ``stopped_wrong_by`` (failed
        episodes that stopped on a wrong estimate, by the arrival checks the stop
        passed, or ``"unconfirmed (WHY)"`` with the record's ``stop_unconfirmed_why``
        when it passed none), ``rejected_because`` (``verified_rejected`` episodes per
        rejection note of their on-goal verifications, ``rejections_on_goal``) and
        ``seen_success`` (successes whose goal was seen; a
        success never seen means the overlap test is too strict).
    """
    out: dict[str, dict[str, Any]] = {}
    for r in records:
        if r.get("status") != STATUS_OK:
            continue
        fields = (r.get("extra") or {}).get("funnel")
        if not isinstance(fields, Mapping):
            continue
        g = out.setdefault(
            _group_key(r, by),
            {
                "n": 0,
                "n_success": 0,
                "n_failed": 0,
                "stages": {s: 0 for s in FUNNEL_STAGES},
                "reached": {"seen": 0, "verified_on_goal": 0, "localized": 0,
                            "localized_correct": 0},
                "wrong_accepted": 0,
                "stopped_wrong_by": {},
                "rejected_because": {},
                "seen_success": 0,
            },
        )  # fmt: skip
        success = bool((r.get("metrics") or {}).get("success"))
        stage = funnel_stage(fields, success=success)
        g["n"] += 1
        if fields.get("wrong_estimate"):
            g["wrong_accepted"] += 1
        if success:
            g["n_success"] += 1
            g["seen_success"] += bool(fields.get("seen"))
            continue
        g["n_failed"] += 1
        g["stages"][stage] += 1
        reached = g["reached"]
        reached["seen"] += bool(fields.get("seen"))
        reached["verified_on_goal"] += bool(fields.get("seen")) and bool(
            fields.get("n_verifications_on_goal")
        )
        if stage in ("localized_wrong", "stopped_off_estimate"):
            reached["localized"] += 1
        if stage == "stopped_off_estimate":
            reached["localized_correct"] += 1
        if stage == "verified_rejected":
            for reason in fields.get("rejections_on_goal") or {}:
                g["rejected_because"][reason] = g["rejected_because"].get(reason, 0) + 1
        if fields.get("stopped_on_wrong_estimate"):
            checks = fields.get("stop_checks") or []
            why = fields.get("stop_unconfirmed_why")
            key = (
                "+".join(sorted(str(c) for c in checks))
                if checks
                else ("unconfirmed" + (f" ({why})" if why else ""))
            )
            g["stopped_wrong_by"][key] = g["stopped_wrong_by"].get(key, 0) + 1
    return out
