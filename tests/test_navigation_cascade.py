"""CascadeController and GeometryGuard with scripted verifier and localizer results."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from anyimagenav.backends.base import GeometryView
from anyimagenav.localization import (
    KeyframeMemory,
    LocalizationResult,
    PoseRefiner,
    VerificationResult,
)
from anyimagenav.navigation import (
    CascadeConfig,
    CascadeController,
    CascadeStatus,
    EventKind,
    GeometryGuard,
)
from anyimagenav.types import CameraIntrinsics, Observation

K = CameraIntrinsics.from_hfov(8, 8, 90.0)
GOAL = GeometryView(rgb=np.zeros((8, 8, 3), np.uint8))
POSE = np.eye(4)
POSE[:3, 3] = [1.0, 2.0, 0.88]


class Verifier:
    def __init__(self, *answers: tuple[bool, float]) -> None:
        self.answers = list(answers)
        self.calls = 0

    def verify(self, frames: Sequence[Observation], goal: GeometryView) -> VerificationResult:
        self.calls += 1
        ok, s = self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]
        return VerificationResult(accepted=ok, s_conf=s, reason="" if ok else "S_conf <= tau")


class Localizer:
    def __init__(self, accepted: bool = True) -> None:
        self.accepted = accepted
        self.calls = 0

    def localize(self, frames: Sequence[Observation], goal: GeometryView) -> LocalizationResult:
        self.calls += 1
        if not self.accepted:
            return LocalizationResult(accepted=False, reason="degenerate")
        return LocalizationResult(accepted=True, reason="", goal_world_from_cam=POSE)


def memory(n: int = 4, x0: float = 0.0) -> KeyframeMemory:
    mem = KeyframeMemory()
    for i in range(n):
        pose = np.eye(4)
        pose[0, 3] = x0 + 0.1 * i
        mem.add(
            Observation(np.zeros((8, 8, 3), np.uint8), np.ones((8, 8), np.float32), pose, K, step=i)
        )
    return mem


def controller(verifier: Any, localizer: Any, **cfg: Any) -> CascadeController[str]:
    # These memories repeat the same poses: the seen-view rule has its own test.
    config = CascadeConfig(**{"seen_view_radius_m": 0.0, **cfg})
    return CascadeController(config, verifier, localizer, PoseRefiner(), GeometryGuard(config))


def step(
    c: CascadeController[str], t: int, mem: KeyframeMemory, notes: list | None = None, **kw: Any
):
    args = {"gate_open": True, "scanning": False, "has_estimate": False, **kw}
    return c.step(t, mem, GOAL, [] if notes is None else notes, **args)


def test_gate_window_and_cooldown_after_a_rejection() -> None:
    ver = Verifier((False, 0.05))
    c = controller(ver, Localizer(), verify_cooldown_steps=2)
    assert step(c, 0, memory(3)).status is CascadeStatus.IDLE  # short window not full
    assert step(c, 0, memory(), gate_open=False).status is CascadeStatus.IDLE
    assert ver.calls == 0
    notes: list = []
    out = step(c, 1, memory(), notes)
    assert out.status is CascadeStatus.REJECTED and out.verify_called and out.s_conf == 0.05
    assert [e.kind for e in notes] == [EventKind.VERIFICATION_REJECTED]
    # Cool-down: steps 2 and 3 wait, step 4 verifies again.
    assert [step(c, t, memory()).status for t in (2, 3, 4)] == [
        CascadeStatus.IDLE,
        CascadeStatus.IDLE,
        CascadeStatus.REJECTED,
    ]


def test_accept_localize_offer_and_refinement() -> None:
    loc = Localizer()
    c = controller(Verifier((True, 0.3), (True, 0.2), (True, 0.5)), loc)
    out = step(c, 0, memory())
    assert out.status is CascadeStatus.LOCALIZED and out.localize_called
    assert out.localization is not None and out.localization.goal_world_from_cam is POSE
    assert c.offer(0.3, "first")
    # With an estimate: refine every step; a lower S_conf wants no new localization.
    assert (
        step(c, 1, memory(), has_estimate=True, gate_open=False).status is CascadeStatus.NOT_BETTER
    )
    assert step(c, 2, memory(), has_estimate=True).status is CascadeStatus.LOCALIZED
    assert c.offer(0.5, "better") and c.refiner.estimate == "better"
    assert not c.offer(0.4, "worse") and loc.calls == 2


def test_localization_failure_blocks_retries_at_that_confidence() -> None:
    c = controller(Verifier((True, 0.3)), Localizer(accepted=False), retry_after_steps=8)
    notes: list = []
    out = step(c, 0, memory(), notes)
    assert out.status is CascadeStatus.LOCALIZATION_FAILED and out.localization is not None
    assert EventKind.LOCALIZATION_REJECTED in [e.kind for e in notes]
    # Same confidence: the refiner declines until retry_after_steps have passed.
    assert step(c, 3, memory()).status is CascadeStatus.NOT_BETTER
    assert step(c, 8, memory()).status is CascadeStatus.LOCALIZATION_FAILED


def test_scan_clock_ignores_the_gate() -> None:
    ver = Verifier((False, 0.0))
    c = controller(ver, Localizer())
    c.restart_scan_clock(10)
    got = [step(c, t, memory(), gate_open=False, scanning=True).status for t in range(10, 15)]
    assert got == [
        CascadeStatus.IDLE,
        CascadeStatus.IDLE,
        CascadeStatus.REJECTED,
        CascadeStatus.IDLE,
        CascadeStatus.REJECTED,
    ]


def test_budget_is_noted_once_per_step() -> None:
    c = controller(Verifier((True, 0.3)), Localizer(), max_geometry_calls=1)
    notes: list = []
    out = step(c, 0, memory(), notes)
    assert out.status is CascadeStatus.BUDGET_EXHAUSTED and out.verify_called  # verify used it
    assert [e.kind for e in notes] == [EventKind.BUDGET_EXHAUSTED]
    later: list = []
    assert step(c, 1, memory(), later).status is CascadeStatus.BUDGET_EXHAUSTED
    assert step(c, 1, memory(), later).status is CascadeStatus.BUDGET_EXHAUSTED  # same step
    assert [e.kind for e in later] == [EventKind.BUDGET_EXHAUSTED]
    assert c.guard.calls == 1 and c.guard.exhausted


def test_the_call_budget_scales_with_the_step_budget() -> None:
    from anyimagenav.errors import ConfigError

    cfg = CascadeConfig()
    assert cfg.max_geometry_calls is None and cfg.call_budget == 150  # undecided
    assert cfg.for_steps(500).max_geometry_calls == 200  # ImageNav
    assert cfg.for_steps(1000).max_geometry_calls == 400  # Instance ImageNav
    assert CascadeConfig(geometry_calls_per_step=0.5).for_steps(700).call_budget == 350
    assert cfg.for_steps(200).max_geometry_calls == 150  # shorter episodes keep 150
    assert cfg.for_steps(374).max_geometry_calls == 150  # 0.4 x 374 = 149.6
    assert cfg.for_steps(376).max_geometry_calls == 150  # 150.4, rounded
    assert cfg.for_steps(380).max_geometry_calls == 152
    fixed = CascadeConfig(max_geometry_calls=10)
    assert fixed.for_steps(1000) is fixed and fixed.call_budget == 10
    guard = GeometryGuard(CascadeConfig(max_geometry_calls=3))
    notes: list = []
    for i in range(3):
        assert not guard.exhausted
        guard.call("verify", lambda: None, step=i, notes=notes)
    assert guard.exhausted and guard.calls == 3
    for bad in (
        {"max_geometry_calls": -1},
        {"max_geometry_calls": 1.5},
        {"geometry_calls_per_step": 0.0},
    ):
        with pytest.raises(ConfigError):
            CascadeConfig(**bad)  # type: ignore[arg-type]


def test_guard_isolates_faults_and_timeouts(monkeypatch: pytest.MonkeyPatch) -> None:
    import anyimagenav.navigation.cascade as cascade_mod

    guard = GeometryGuard(CascadeConfig(fault_cooldown_steps=5, geometry_timeout_s=0.5))
    notes: list = []
    assert guard.call("verify", lambda: 42, 3, notes) == 42 and not notes

    def crash() -> int:
        raise RuntimeError("boom")

    assert guard.call("verify", crash, 3, notes) is None
    assert guard.faults == 1 and guard.fault_until == 9
    assert guard.cooling_down(8) and not guard.cooling_down(9)
    clock = iter([0.0, 1.0])
    monkeypatch.setattr(cascade_mod.time, "perf_counter", lambda: next(clock))
    assert guard.call("localize", lambda: 1, 20, notes) is None
    assert [e.kind for e in notes] == [EventKind.GEOMETRY_FAULT, EventKind.GEOMETRY_TIMEOUT]
    assert guard.calls == 3 and guard.faults == 2
    guard.reset()
    assert (guard.calls, guard.faults, guard.fault_until) == (0, 0, -1)


def test_placement_turns_a_localization_into_a_new_estimate() -> None:
    c = controller(Verifier((True, 0.3), (True, 0.4), (True, 0.2), (True, 0.6)), Localizer())
    placed: list[float] = []

    def place(loc: LocalizationResult, s_conf: float) -> str | None:
        placed.append(s_conf)
        return None if s_conf == 0.4 else f"estimate@{s_conf}"

    out = step(c, 0, memory(), place=place)
    assert out.status is CascadeStatus.NEW_ESTIMATE and out.estimate == "estimate@0.3"
    # Refused by the placement: a failure at that confidence, no estimate.
    out = step(c, 1, memory(), place=place, has_estimate=True)
    assert out.status is CascadeStatus.REFUSED and out.estimate is None
    # Less confident than the kept one: the refiner declines before localizing.
    assert step(c, 2, memory(), place=place, has_estimate=True).status is CascadeStatus.NOT_BETTER
    out = step(c, 3, memory(), place=place, has_estimate=True)
    assert out.status is CascadeStatus.NEW_ESTIMATE and c.refiner.estimate == "estimate@0.6"
    assert placed == [0.3, 0.4, 0.6]


def test_gate_follows_the_backend_cost_unless_set() -> None:
    class Cheap:
        cheap_calls = True

    auto = CascadeConfig()
    assert auto.gate_always_open is None and auto.verify_cooldown_steps is None
    cheap = auto.for_backend(Cheap())
    assert cheap.gate_always_open is True and cheap.verify_cooldown_steps == 1
    costly = auto.for_backend(object())  # no cheap_calls: the paper's gate
    assert costly.gate_always_open is False and costly.verify_cooldown_steps == 2
    fixed = CascadeConfig(gate_always_open=False, verify_cooldown_steps=3).for_backend(Cheap())
    assert fixed.gate_always_open is False and fixed.verify_cooldown_steps == 3
    assert auto.cooldown_steps == 2 and cheap.cooldown_steps == 1


def test_no_verification_of_a_view_already_rejected() -> None:
    ver = Verifier((False, 0.05))
    c = controller(ver, Localizer(), verify_cooldown_steps=0, seen_view_radius_m=0.25)
    assert step(c, 0, memory()).status is CascadeStatus.REJECTED  # newest frame at x = 0.3
    assert step(c, 1, memory(x0=0.1)).status is CascadeStatus.IDLE  # newest at 0.4: seen
    assert step(c, 2, memory(x0=0.3)).status is CascadeStatus.REJECTED  # 0.6: new
    assert ver.calls == 2
    # With an estimate (refinement), the rule does not apply.
    assert step(c, 3, memory(), has_estimate=True).verify_called
    c.reset()
    assert step(c, 4, memory()).status is CascadeStatus.REJECTED  # a new episode forgets


def test_a_fresh_view_is_verified_whatever_the_gate_cadence_and_seen_view_rule() -> None:
    ver = Verifier((False, 0.05))
    c = controller(ver, Localizer(), verify_cooldown_steps=5, seen_view_radius_m=0.25)
    assert step(c, 0, memory()).status is CascadeStatus.REJECTED
    # Same view, in the cool-down, gate shut: idle, unless the frame is a fresh image of it.
    assert step(c, 1, memory(), gate_open=False).status is CascadeStatus.IDLE
    out = step(c, 2, memory(), gate_open=False, fresh_view=True)
    assert out.status is CascadeStatus.REJECTED and ver.calls == 2
    # With an estimate the refinement clock still decides.
    c2 = controller(Verifier((True, 0.3)), Localizer(), refine_every_steps=3)
    assert step(c2, 1, memory(), has_estimate=True).verify_called
    assert not step(c2, 2, memory(), has_estimate=True, fresh_view=True).verify_called
