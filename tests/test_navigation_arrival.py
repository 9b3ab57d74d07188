"""ArrivalCheck: the photometric score on plain images, the geometric confirmation scripted."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from anyimagenav.backends.base import GeometryView
from anyimagenav.errors import ConfigError
from anyimagenav.localization import LocalizationResult, VerificationResult
from anyimagenav.navigation import (
    ApproachConfig,
    ArrivalCheck,
    ArrivalVerdict,
    CascadeConfig,
    EventKind,
    GeometryGuard,
    grey_grid,
    photometric_match,
)
from anyimagenav.types import CameraIntrinsics, Observation

K = CameraIntrinsics.from_hfov(64, 64, 90.0)
RNG = np.random.default_rng(0)
IMG = RNG.integers(0, 255, (64, 64, 3), dtype=np.uint8)
OTHER = RNG.integers(0, 255, (64, 64, 3), dtype=np.uint8)
EYE = np.eye(4)


def test_grey_grid_and_ncc() -> None:
    assert grey_grid(np.full((64, 64, 3), 7, np.uint8)) is None  # flat
    assert grey_grid(IMG[:16, :16]) is None  # smaller than 32 x 32
    g = grey_grid(IMG)
    assert g is not None and g.shape == (32, 32)
    assert abs(float(g.sum())) < 1e-9 and float(np.linalg.norm(g)) == pytest.approx(1.0)
    assert photometric_match(IMG, K, IMG, K) == pytest.approx(1.0)
    assert photometric_match(IMG, K, (255 - IMG).astype(np.uint8), K) == pytest.approx(-1.0)
    assert abs(photometric_match(IMG, K, OTHER, K) or 1.0) < 0.2  # type: ignore[arg-type]
    assert photometric_match(IMG, K, IMG, None) is None  # unknown goal camera
    assert photometric_match(IMG, K, IMG, CameraIntrinsics.from_hfov(64, 64, 60.0)) is None
    assert photometric_match(IMG, K, IMG[:32], K) is None


class Verifier:
    def __init__(self, accepted: bool = True, crash: bool = False) -> None:
        self.accepted, self.crash = accepted, crash

    def verify(self, frames: Sequence[Observation], goal: GeometryView) -> VerificationResult:
        if self.crash:
            raise RuntimeError("backend down")
        pred: Any = object()  # the scripted localizer ignores it
        return VerificationResult(
            self.accepted, 0.3, "" if self.accepted else "rejected", prediction=pred
        )


class Localizer:
    def __init__(self, goal_x: float) -> None:
        self.goal_x = goal_x

    def localize_prediction(
        self, frames: Sequence[Observation], pred: object
    ) -> LocalizationResult:
        pose = np.eye(4)
        pose[0, 3] = self.goal_x
        return LocalizationResult(True, "", goal_world_from_cam=pose)


def check(
    verifier: Any,
    localizer: Any,
    *,
    rgb: np.ndarray = IMG,
    goal_rgb: np.ndarray = IMG,
    photometric: bool = True,
    estimate: np.ndarray | None = EYE,
    depth: np.ndarray | None = None,
    **cfg: Any,
) -> tuple[ArrivalCheck, Any, list]:
    arrival = ArrivalCheck(
        ApproachConfig(**cfg),
        verifier,
        localizer,
        GeometryGuard(CascadeConfig()),
        photometric=photometric,
    )
    depth = np.ones((64, 64), np.float32) if depth is None else depth
    cur = Observation(rgb, depth, np.eye(4), K)
    notes: list = []
    res = arrival.check(
        np.zeros(2),
        np.zeros(2),
        [cur],
        GeometryView(rgb=goal_rgb, intrinsics=K),
        5,
        notes,
        estimate,
    )
    return arrival, res, notes


def test_confirmed_within_tolerance() -> None:
    _, res, notes = check(Verifier(), Localizer(0.3))
    assert res.verdict is ArrivalVerdict.CONFIRMED and res.offset_m == pytest.approx(0.3)
    assert res.ncc == pytest.approx(1.0) and res.verify_called
    assert [e.kind for e in notes] == [EventKind.ARRIVAL_VIEW_MATCHED, EventKind.ARRIVAL_CONFIRMED]


def test_rejections_are_remembered() -> None:
    arrival, res, _ = check(Verifier(), Localizer(0.6))  # registers 0.6 m > 0.5 m away
    assert res.verdict is ArrivalVerdict.REJECTED and res.offset_m == pytest.approx(0.6)
    # The target (0, 0) is remembered; after refuse_after_failures (2) failed checks
    # there, estimates within refuse_radius_m (0.25) are refused.
    assert arrival.rejected_xy == [(0.0, 0.0)]
    assert not arrival.was_rejected_near(np.array([0.2, 0.0]))  # one failure: a second try
    arrival.rejected_xy.append((0.1, 0.0))
    assert arrival.was_rejected_near(np.array([0.2, 0.0]))  # both within 0.25 m
    assert not arrival.was_rejected_near(np.array([0.3, 0.0]))  # (0, 0) is 0.3 m away
    arrival.config = ApproachConfig(refuse_after_failures=1)
    assert arrival.was_rejected_near(np.array([-0.2, 0.0]))
    _, res, _ = check(Verifier(accepted=False), Localizer(0.0))
    assert res.verdict is ArrivalVerdict.REJECTED and res.offset_m == float("inf")
    # Photometric: a different view here is rejected before any backend call.
    arrival, res, _ = check(Verifier(crash=True), Localizer(0.0), rgb=OTHER)
    assert res.verdict is ArrivalVerdict.REJECTED and not res.verify_called
    assert arrival.guard.calls == 0 and res.ncc is not None and res.ncc < 0.9
    # Switched off, or no estimated pose to re-render from: straight to the geometric check.
    _, res, _ = check(Verifier(), Localizer(0.1), rgb=OTHER, photometric=False)
    assert res.verdict is ArrivalVerdict.CONFIRMED and res.ncc is None
    _, res, _ = check(Verifier(), Localizer(0.1), rgb=OTHER, estimate=None)
    assert res.verdict is ArrivalVerdict.CONFIRMED and res.ncc is None
    _, res, _ = check(Verifier(), Localizer(0.1), rgb=OTHER, photometric_min_ncc=-1.0)
    assert res.verdict is ArrivalVerdict.CONFIRMED and res.ncc is None


@pytest.mark.parametrize("free_space", [True, False])
def test_the_free_space_setting_reaches_the_view_agreement(
    free_space: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    import anyimagenav.navigation.arrival as arrival_module

    seen: list[bool] = []
    real = arrival_module.best_view_agreement

    def spy(*args: Any, **kwargs: Any) -> Any:
        seen.append(kwargs["free_space"])
        return real(*args, **kwargs)

    monkeypatch.setattr(arrival_module, "best_view_agreement", spy)
    _, res, _ = check(Verifier(), Localizer(0.3), photometric_free_space=free_space)
    assert seen == [free_space]
    # A flat frame facing the camera hides nothing: the verdict is the same either way.
    assert res.verdict is ArrivalVerdict.CONFIRMED and res.ncc == pytest.approx(1.0)


def test_photometric_check_rerenders_from_the_estimate() -> None:
    # The frame is the goal photo seen 1 m in front of a plane. An estimate 0.4 m to the
    # side re-renders a shifted image (rejected); one that looks away covers nothing,
    # so the check does not judge (coverage below photometric_min_coverage).
    side = np.eye(4)
    side[0, 3] = 0.4
    _, res, _ = check(Verifier(crash=True), Localizer(0.0), estimate=side)
    assert res.verdict is ArrivalVerdict.REJECTED and not res.verify_called
    assert res.ncc is not None and res.ncc < 0.8
    away = np.diag([-1.0, 1.0, -1.0, 1.0])
    _, res, _ = check(Verifier(), Localizer(0.0), rgb=OTHER, estimate=away)
    assert res.verdict is ArrivalVerdict.CONFIRMED
    assert res.ncc is None and res.coverage == 0.0


def test_a_view_lacking_part_of_the_photo_is_rejected() -> None:
    # The view agrees with the photo everywhere but in one 16 x 16 cell (inverted there:
    # a picture the view lacks): the whole image still correlates (0.8), the cell not.
    part = IMG.copy()
    part[16:32, 16:32] = 255 - IMG[16:32, 16:32]
    arrival, res, _ = check(Verifier(crash=True), Localizer(0.0), rgb=part)
    assert res.verdict is ArrivalVerdict.REJECTED and not res.verify_called
    assert res.ncc is not None and res.ncc > 0.65 + 0.1
    assert res.cell_ncc is not None and res.cell_ncc < -0.5
    assert "structured parts" in res.reason and arrival.guard.calls == 0
    # Disabled: the geometric check decides.
    _, res, _ = check(Verifier(), Localizer(0.1), rgb=part, photometric_min_cell_ncc=-1.0)
    assert res.verdict is ArrivalVerdict.CONFIRMED


def test_a_view_covering_little_of_the_photos_structure_is_rejected() -> None:
    # The goal photo's left half shows a high-contrast picture, its right half a bare
    # wall of faint texture. The frame has depth only on the right: it covers half
    # the photo's area and agrees there perfectly, but holds almost none of what the
    # photo shows (a target snapped out of an obstacle, the furniture out of view).
    photo = IMG.copy()
    photo[:, 32:] = (128 + 0.2 * (IMG[:, 32:].astype(np.float64) - 128)).astype(np.uint8)
    depth = np.ones((64, 64), np.float32)
    depth[:, :32] = 0.0
    arrival, res, _ = check(
        Verifier(crash=True), Localizer(0.0), rgb=photo, goal_rgb=photo, depth=depth
    )
    assert res.verdict is ArrivalVerdict.REJECTED and not res.verify_called
    assert res.coverage == pytest.approx(0.5) and res.ncc is not None and res.ncc > 0.75
    assert "structure" in res.reason and arrival.guard.calls == 0
    # Disabled, the NCC passes and the geometric check decides.
    _, res, _ = check(
        Verifier(),
        Localizer(0.1),
        rgb=photo,
        goal_rgb=photo,
        depth=depth,
        photometric_min_structure=0.0,
    )
    assert res.verdict is ArrivalVerdict.CONFIRMED
    # The picture's half in view: confirmed with the default.
    depth = np.ones((64, 64), np.float32)
    depth[:, 32:] = 0.0
    _, res, _ = check(Verifier(), Localizer(0.1), rgb=photo, goal_rgb=photo, depth=depth)
    assert res.verdict is ArrivalVerdict.CONFIRMED


def _seen_through(camera: CameraIntrinsics, photo: np.ndarray) -> np.ndarray:
    """What ``camera`` sees of the wall that the 90 deg photo ``K`` shows (same pose)."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    x = (u + 0.5 - camera.cx) / camera.fx
    y = (v + 0.5 - camera.cy) / camera.fy
    return np.ascontiguousarray(
        photo[np.floor(K.fy * y + K.cy).astype(int), np.floor(K.fx * x + K.cx).astype(int)]
    )


def test_a_robot_camera_narrower_than_the_photos_is_judged_on_what_it_can_see() -> None:
    # The robot's camera is 70 deg across and 4:3 (tan 0.7), the photo's 90 deg
    # square: at the right place the robot sees the middle 45 x 34 of the photo's
    # 64 x 64 pixels, where the photo is faint; its strong structure lies around. Judged
    # on the whole photo the structure floor (0.25) rejected such a robot's right
    # arrivals; judged on what its camera can see, the frame holds all of it.
    narrow = CameraIntrinsics.from_hfov(64, 48, 2.0 * np.degrees(np.arctan(0.7)))
    photo = IMG.copy()
    mid = photo[14:50, 9:55].astype(np.float64)
    photo[14:50, 9:55] = (128 + 0.3 * (mid - 128)).astype(np.uint8)
    frame = _seen_through(narrow, photo)
    arrival = ArrivalCheck(
        ApproachConfig(), Verifier(), Localizer(0.1), GeometryGuard(CascadeConfig()),
        photometric=True,
    )  # fmt: skip
    wall = np.ones((48, 64), np.float32)
    notes: list = []
    goal = GeometryView(rgb=photo, intrinsics=K)
    cur = Observation(frame, wall, np.eye(4), narrow)
    res = arrival.check(np.zeros(2), np.zeros(2), [cur], goal, 5, notes, EYE)
    assert res.verdict is ArrivalVerdict.CONFIRMED
    assert res.coverage == pytest.approx(0.37, abs=0.03)
    assert res.structure_coverage is not None and res.structure_coverage < 0.2
    assert res.ncc is not None and res.ncc > 0.9
    # Another place seen through the same narrow camera still fails the NCC.
    cur = Observation(np.ascontiguousarray(frame[::-1, ::-1]), wall, np.eye(4), narrow)
    res = arrival.check(np.zeros(2), np.zeros(2), [cur], goal, 6, notes, EYE)
    assert res.verdict is ArrivalVerdict.REJECTED and "NCC" in res.reason


def test_a_view_of_other_colours_is_rejected() -> None:
    # Same grey image (the band-passed grey NCC is 1), but the lower half (a floor) is
    # brown in the photo and blue in the view.
    grey = IMG.mean(axis=2, keepdims=True)
    brown, blue = np.array([1.2, 0.9, 0.6]), np.array([0.6, 0.9, 1.2])
    photo = np.repeat(grey, 3, axis=2) * 0.8
    view = photo.copy()
    photo[32:] *= brown
    view[32:] *= blue
    photo, view = photo.astype(np.uint8), view.astype(np.uint8)
    # The colour arrangement (on by default) rejects it before any call: the floor is
    # warmer than the wall in the photo, colder in the view.
    _, res, _ = check(Verifier(crash=True), Localizer(0.0), rgb=view, goal_rgb=photo)
    assert res.verdict is ArrivalVerdict.REJECTED and not res.verify_called
    assert "arranged otherwise (correlation -0.94 < 0.85)" in res.reason
    # Without it, the geometric check decides; the colour distance (off by default)
    # rejects it too.
    _, res, _ = check(
        Verifier(), Localizer(0.1), rgb=view, goal_rgb=photo, photometric_min_chroma_corr=None
    )
    assert res.verdict is ArrivalVerdict.CONFIRMED
    _, res, _ = check(
        Verifier(crash=True),
        Localizer(0.0),
        rgb=view,
        goal_rgb=photo,
        photometric_max_chroma=0.15,
        photometric_min_chroma_corr=None,
    )
    assert res.verdict is ArrivalVerdict.REJECTED and not res.verify_called
    assert res.ncc is not None and res.ncc > 0.95
    assert "colour" in res.reason
    # The same colours under another white balance and exposure still agree.
    tinted = np.clip(view * np.array([1.3, 1.0, 0.8]) * 1.2, 0, 255).astype(np.uint8)
    _, res, _ = check(
        Verifier(), Localizer(0.1), rgb=view, goal_rgb=tinted, photometric_max_chroma=0.15
    )
    assert res.verdict is ArrivalVerdict.CONFIRMED
    with pytest.raises(ConfigError, match="photometric_min_chroma_corr"):
        ApproachConfig(photometric_min_chroma_corr=1.5)


def test_fault_limit_and_switch() -> None:
    arrival, res, _ = check(Verifier(crash=True), Localizer(0.0))
    assert res.verdict is ArrivalVerdict.UNCONFIRMED and arrival.guard.faults == 1
    _, res, _ = check(Verifier(), Localizer(0.0), confirm_on_arrival=False)
    assert res.verdict is ArrivalVerdict.NOT_CHECKED
    _, res, _ = check(Verifier(), Localizer(0.0), max_confirmations=0)
    assert res.verdict is ArrivalVerdict.NOT_CHECKED and res.ncc == pytest.approx(1.0)
    # The photometric check costs no backend call: it still guards STOP once the
    # geometric checks are used up.
    arrival, res, _ = check(Verifier(), Localizer(0.0), rgb=OTHER, max_confirmations=0)
    assert res.verdict is ArrivalVerdict.REJECTED and arrival.guard.calls == 0
