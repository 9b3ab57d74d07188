"""The failure funnel over records (eval/funnel.py), on hand-made records."""

from __future__ import annotations

import pytest

from anyimagenav.eval.funnel import FUNNEL_STAGES, aggregate_funnel, funnel_stage


def _fields(seen=True, on_goal=2, correct=False, wrong=False, stopped_wrong=False, checks=None,
            why=None):  # fmt: skip
    return {
        "seen": seen, "n_verifications_on_goal": on_goal, "correct_estimate": correct,
        "wrong_estimate": wrong, "stopped_on_wrong_estimate": stopped_wrong,
        "stop_checks": checks, "stop_unconfirmed_why": why,
    }  # fmt: skip


@pytest.mark.parametrize(
    ("fields", "success", "stage"),
    [
        (_fields(), True, "success"),
        (_fields(seen=False, wrong=True), False, "never_seen"),
        (_fields(on_goal=0), False, "seen_not_verified"),
        (_fields(), False, "verified_rejected"),
        (_fields(wrong=True), False, "localized_wrong"),
        (_fields(correct=True, wrong=True), False, "stopped_off_estimate"),
        (_fields(correct=True), False, "stopped_off_estimate"),
    ],
)
def test_stage_is_the_first_test_missed(fields, success, stage):
    assert funnel_stage(fields, success=success) == stage


def _rec(eid, task, success, fields, status="ok"):
    return {
        "episode_id": eid, "status": status, "task": task,
        "metrics": {"success": float(success)}, "extra": {"funnel": fields},
    }  # fmt: skip


def test_aggregate_counts_stages_checks_and_groups():
    recs = [
        _rec("a", "imagenav", True, _fields(correct=True)),
        _rec("b", "imagenav", True, _fields(seen=False, correct=True)),
        _rec("c", "imagenav", False, _fields(seen=False)),
        _rec("d", "imagenav", False, _fields(on_goal=0)),
        _rec("d2", "imagenav", False,
             {**_fields(), "rejections_on_goal": {"verification rejected: S_conf # < #": 4}}),
        _rec("e", "imagenav", False,
             _fields(wrong=True, stopped_wrong=True, checks=["registration", "photometric"])),
        _rec("f", "instance_imagenav", False,
             _fields(seen=False, wrong=True, stopped_wrong=True, checks=[], why="budget")),
        _rec("g", "instance_imagenav", False, _fields(correct=True)),
        _rec("h", "instance_imagenav", False, _fields(), status="error"),
        {"episode_id": "i", "status": "ok", "task": "imagenav", "metrics": {"success": 0.0}},
    ]  # fmt: skip
    all_ = aggregate_funnel(recs)["all"]
    assert all_["n"] == 8 and all_["n_success"] == 2 and all_["n_failed"] == 6
    assert all_["stages"] == {
        "never_seen": 2, "seen_not_verified": 1, "verified_rejected": 1,
        "localized_wrong": 1, "stopped_off_estimate": 1,
    }  # fmt: skip
    assert list(all_["stages"]) == list(FUNNEL_STAGES)
    assert all_["reached"] == {
        "seen": 4, "verified_on_goal": 3, "localized": 2, "localized_correct": 1,
    }  # fmt: skip
    assert all_["wrong_accepted"] == 2
    assert all_["stopped_wrong_by"] == {"photometric+registration": 1, "unconfirmed (budget)": 1}
    assert all_["seen_success"] == 1
    assert all_["rejected_because"] == {"verification rejected: S_conf # < #": 1}
    by = aggregate_funnel(recs, by="task")
    assert sorted(by) == ["imagenav", "instance_imagenav"]
    assert by["imagenav"]["n_failed"] == 4 and by["instance_imagenav"]["n_failed"] == 2
    assert by["instance_imagenav"]["stages"]["stopped_off_estimate"] == 1
