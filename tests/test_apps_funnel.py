"""The ground-truth failure funnel of one episode (apps/funnel.py) and its runner wiring."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from anyimagenav.agent import AgentConfig
from anyimagenav.agent.trace import NavState, StepRecord
from anyimagenav.apps.agent_runner import AgentEpisodeRunner, episode_config
from anyimagenav.apps.funnel import (
    FunnelConfig,
    _verification_events,
    episode_funnel,
    goal_overlap_fractions,
    reprojected_fraction,
)
from anyimagenav.errors import ConfigError
from anyimagenav.geometry.camera import pixel_rays
from anyimagenav.navigation import Event, EventKind
from anyimagenav.sim import GoalImage, camera_world_from_cam
from anyimagenav.types import CameraIntrinsics

K = CameraIntrinsics.from_hfov(48, 48, 90.0)


class PlaneRenderer:
    """Ray-casts the plane x = ``wall_x`` (a wall facing -x); ``near`` occludes every frame."""

    def __init__(self, wall_x: float = 2.0, near: float | None = None) -> None:
        self.wall_x, self.near, self.calls = wall_x, near, 0

    def render(self, world_from_cam, intrinsics, *, mipmap=True):
        self.calls += 1
        rays = pixel_rays(intrinsics)  # z = 1 in the camera
        d = rays @ world_from_cam[:3, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.wall_x - world_from_cam[0, 3]) / d[..., 0]
        depth = np.where(d[..., 0] > 1e-9, t, np.inf).astype(np.float32)
        if self.near is not None and self.calls > 1:
            depth = np.minimum(depth, np.float32(self.near))
        rgb = np.zeros((*depth.shape, 3), np.uint8)
        return rgb, depth, np.zeros(depth.shape, np.int64)


def cam(x=0.0, y=0.0, yaw_deg=0.0):
    return camera_world_from_cam([x, y, 1.0], math.radians(yaw_deg), 0.0)


def test_overlap_of_a_wall_is_one_half_and_zero_where_it_must_be():
    goal = cam()
    # hfov 90 at 2 m sees 4 m of wall; moving 2 m left (+y) keeps half of it.
    poses = [cam(), cam(y=2.0), cam(y=-2.0), cam(y=4.5), cam(yaw_deg=180.0), cam(x=1.0)]
    frac, rendered = goal_overlap_fractions(PlaneRenderer(), goal, K, poses, K)
    assert frac[0] == 1.0
    assert frac[1] == 0.5 and frac[2] == 0.5
    assert frac[3] == 0.0 and frac[4] == 0.0
    # 1 m closer: the goal's 4 m of wall fill more than the frame, which sees the middle 2 m.
    assert frac[5] == 0.25
    assert rendered == 4  # the two frames that cannot see the goal points are not rendered


def test_occluded_frames_do_not_count():
    frac, _ = goal_overlap_fractions(PlaneRenderer(near=1.0), cam(), K, [cam(), cam(y=1.0)], K)
    assert frac.tolist() == [0.0, 0.0]


def test_reprojected_fraction_without_depth_is_the_frustum_bound():
    pts = np.array([[2.0, 0.0, 1.0], [2.0, 5.0, 1.0], [-2.0, 0.0, 1.0]])
    assert reprojected_fraction(pts, 4, cam(), K, None) == 0.25
    assert reprojected_fraction(pts, 0, cam(), K, None) == 0.0


def _rec(step, states, verified=None, s_conf=None, localized=None, events=(), action="x",
         est=None):  # fmt: skip
    return StepRecord(
        step=step, state=states[-1], states=list(states), verified=verified, s_conf=s_conf,
        localized=localized, events=list(events), action=action, estimate_xy=est,
        estimate_yaw_rad=None if est is None else 0.0,
    )  # fmt: skip


def fake_agent(trace, stop_reason="aligned"):
    return SimpleNamespace(config=AgentConfig(), trace=trace, stop_reason=stop_reason)


E, V, L, A, H = (NavState.EXPLORE, NavState.VERIFY, NavState.LOCALIZE, NavState.APPROACH,
                 NavState.ALIGN_HEADING)  # fmt: skip


def test_adapter_reads_windows_estimates_arrival_checks_and_stop_checks():
    trace = [
        _rec(1, [E]),
        _rec(2, [E, V], verified=False, s_conf=0.1,
             events=[Event(EventKind.VERIFICATION_REJECTED, "verification rejected: S_conf 0.100 < tau 0.5"),
                     Event(EventKind.SCAN_STARTED, "scan started: x")]),
        _rec(3, [E]),
        _rec(4, [E, V, L, A], verified=True, s_conf=0.9, localized=True,
             events=[Event(EventKind.ESTIMATE_NEW, "new estimate at (2.000, 0.000)")], est=(2.0, 0.0)),
        _rec(5, [A, V, L, H, V, NavState.STOP], verified=True, s_conf=0.95, action="STOP",
             events=[Event(EventKind.ARRIVAL_VIEW_MATCHED, "arrival view matches (NCC 0.97)"),
                     Event(EventKind.ARRIVAL_CONFIRMED, "arrival confirmed")], est=(2.0, 0.0)),
    ]  # fmt: skip
    acc = _verification_events(fake_agent(trace))
    assert [e.step for e in acc.events] == [1, 3, 4]
    assert acc.events[0].window == (0, 1)
    assert acc.events[0].rejections == ("verification rejected: S_conf 0.100 < tau 0.5",)
    assert acc.events[1].rejections == ()
    assert acc.events[1].window == (0, 1, 2, 3)  # short_m = 4 newest frames
    assert acc.events[2].window == (1, 2, 3, 4)
    assert [e.arrival for e in acc.events] == [False, False, True]
    assert acc.events[1].estimate_xy == (2.0, 0.0) and acc.events[2].estimate_xy is None
    assert acc.stopped and acc.stop_checks == ["photometric", "registration"]
    assert acc.arrival_checks == [(4, True)] and acc.unconfirmed_why is None


def test_a_stop_after_the_heading_correction_keeps_the_checks_it_passed():
    confirmed = [Event(EventKind.ARRIVAL_VIEW_MATCHED, "arrival view matches (NCC 0.97)"),
                 Event(EventKind.ARRIVAL_CONFIRMED, "arrival confirmed"),
                 Event(EventKind.HEADING_CORRECTED, "heading corrected to 10.0 deg")]  # fmt: skip
    new_estimate = [Event(EventKind.ESTIMATE_NEW, "new estimate at (2.000, 0.000)")]
    head = [
        _rec(1, [E, V, L, A], verified=True, s_conf=0.9, localized=True, events=new_estimate,
             est=(2.0, 0.0)),
        _rec(2, [A, V, L, H, V], verified=True, s_conf=0.95, events=confirmed, est=(2.0, 0.0)),
        _rec(3, [H]),
    ]  # fmt: skip
    stop = _rec(4, [H, NavState.STOP], action="STOP")
    acc = _verification_events(fake_agent([*head, stop]))
    assert acc.stop_checks == ["photometric", "registration"] and acc.unconfirmed_why is None
    # Another estimate adopted after the check: its own checks are still to come.
    moved = _rec(3, [H, V, L], verified=True, s_conf=0.99, localized=True, events=new_estimate)
    acc = _verification_events(fake_agent([*head[:2], moved, stop]))
    assert acc.stop_checks == [] and acc.unconfirmed_why == "aligned"


def test_adapter_counts_photometric_rejections_and_says_why_a_stop_was_unconfirmed():
    fail = [
        Event(EventKind.ARRIVAL_REJECTED, "the view here matches the goal photo with NCC 0.20"),
        Event(EventKind.ESTIMATE_DROPPED, "estimate dropped"),
    ]
    trace = [_rec(1, [E])]
    trace += [_rec(k, [A, H], events=fail) for k in (2, 3, 4)]
    trace += [_rec(5, [A, H, NavState.STOP], action="STOP")]
    acc = _verification_events(fake_agent(trace))
    assert acc.events == []  # photometric rejections call no backend
    assert acc.arrival_checks == [(1, False), (2, False), (3, False)]
    assert acc.stop_checks == [] and acc.unconfirmed_why == "max_confirmations (3) used up"


def test_episode_funnel_of_a_wrong_acceptance():
    # The goal is at the origin looking at the wall; the agent never faces it, an
    # estimate 3 m off is accepted and the agent stops there unconfirmed.
    goal = GoalImage(np.zeros((48, 48, 3), np.uint8), K, cam())
    poses = [cam(yaw_deg=180.0, x=-1.0 - 0.1 * i) for i in range(6)]
    trace = [_rec(i + 1, [E]) for i in range(6)]
    trace[3] = _rec(4, [E, V, L], verified=True, s_conf=1.0, localized=True,
                    events=[Event(EventKind.ESTIMATE_NEW, "new estimate")], est=(-3.0, 0.0))  # fmt: skip
    trace[5] = _rec(6, [H, NavState.STOP], action="STOP")
    f = episode_funnel(
        fake_agent(trace), poses, PlaneRenderer(), goal, K, success=False,
        success_distance_m=1.0, final_estimate_error_m=3.0,
    )  # fmt: skip
    assert f["seen"] is False and f["max_overlap"] == 0.0 and f["frames"] == 6
    assert f["closest_m"] == pytest.approx(1.0) and f["closest_heading_error_deg"] == 180.0
    assert f["best_heading_error_in_radius_deg"] == 180.0
    assert f["n_verifications"] == 1 and f["n_verifications_on_goal"] == 0
    assert f["wrong_estimate"] and not f["correct_estimate"]
    assert f["estimates"][0]["error_m"] == 3.0 and f["estimates"][0]["agent_to_goal_m"] == 1.3
    assert f["stopped_on_wrong_estimate"] and f["stop_checks"] == []
    assert f["stop_unconfirmed_why"] == "aligned" and f["n_arrival_checks"] == 0
    assert f["stage"] == "never_seen"
    assert f["rejections_on_goal"] == {}


def test_rejection_notes_are_counted_without_their_numbers():
    from anyimagenav.apps.funnel import _reason_key

    assert _reason_key("verification rejected: S_conf 0.412 < tau 0.5") == (
        "verification rejected: S_conf # < tau #"
    )
    assert _reason_key("estimate rejected: inside an obstacle, no reachable cell within 0.5 m") == (
        "estimate rejected: inside an obstacle, no reachable cell within # m"
    )
    assert _reason_key("estimate rejected: failed the arrival check before") == (
        "estimate rejected: failed the arrival check before"
    )


def test_funnel_config_validation():
    with pytest.raises(ConfigError, match="seen_overlap"):
        FunnelConfig(seen_overlap=0.0)
    with pytest.raises(ConfigError, match="probe_width"):
        FunnelConfig(probe_width=4)


def test_episode_settings_override_the_run_task_settings():
    cfg = {"task": {"action_space": "continuous", "sensor": {"width": 64, "height_m": 0.88}}}
    rec = {"episode_id": "e", "settings": {"max_steps": 7, "sensor": {"height_m": 1.3}}}
    got = episode_config(cfg, rec)
    assert got["task"] == {
        "action_space": "continuous", "max_steps": 7, "sensor": {"width": 64, "height_m": 1.3},
    }  # fmt: skip
    assert cfg["task"]["sensor"]["height_m"] == 0.88  # not modified in place
    assert episode_config(cfg, {"episode_id": "e"}) == cfg
    with pytest.raises(ConfigError, match="settings"):
        episode_config(cfg, {"episode_id": "e", "settings": [1]})


@pytest.mark.slow
def test_runner_stores_the_funnel_only_when_asked():
    pytest.importorskip("open3d")
    from anyimagenav.eval.suites import generalization_suite

    rec = generalization_suite("dev", scenes=1).records[0]
    rec = {**rec, "settings": {**rec["settings"], "max_steps": 12}}
    base = {"task": {"action_space": "continuous", "sensor": {"width": 64, "height": 64}}}
    runner = AgentEpisodeRunner()
    plain = runner(rec, base, 1)
    assert "funnel" not in plain["extra"]
    out = runner(rec, {**base, "funnel": {"probe_width": 32}}, 1)
    f = out["extra"]["funnel"]
    assert out["steps"] == plain["steps"] <= 12
    assert f["frames"] == out["steps"] + (0 if out["extra"]["stopped"] else 1)
    assert f["stage"] in ("success", "never_seen", "seen_not_verified", "verified_rejected",
                          "localized_wrong", "stopped_off_estimate")  # fmt: skip
    with pytest.raises(ConfigError, match="funnel"):
        runner.preflight({**base, "funnel": {"no_such": 1}})
