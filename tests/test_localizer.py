"""LastMeterLocalizer: exact recovery through a random similarity, depth scale, gates, faults."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.backends.base import GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ConfigError
from anyimagenav.geometry import look_at, make_pose, rot_x, yaw_of
from anyimagenav.geometry.sim3 import Sim3
from anyimagenav.localization import (
    LastMeterLocalizer,
    LastMeterLocalizerConfig,
    depth_scale,
)
from anyimagenav.types import CameraIntrinsics, Observation

K = CameraIntrinsics.from_hfov(16, 12, 90.0)


def cam_pose(x: float, y: float, yaw: float, z: float = 0.88) -> np.ndarray:
    """world_from_cam of a level OpenCV camera at (x, y, z) looking along yaw."""
    return look_at([x, y, z], [x + math.cos(yaw), y + math.sin(yaw), z])


def obs(step: int, pose: np.ndarray, depth: float = 2.0) -> Observation:
    d = np.full((12, 16), depth, np.float32)
    d[0, :] = 0.0  # some invalid pixels
    return Observation(
        rgb=np.zeros((12, 16, 3), np.uint8),
        depth_m=d,
        world_from_cam=pose,
        intrinsics=K,
        step=step,
    )


GOAL = GeometryView(rgb=np.zeros((12, 16, 3), np.uint8))


def random_sim3(rng: np.random.Generator) -> Sim3:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return Sim3(float(rng.uniform(0.2, 5.0)), rot, rng.normal(scale=3.0, size=3))


class ExactBackend:
    """Predicts every input view's true pose, expressed in a model frame ``model_from_world``."""

    name = "exact"

    def __init__(
        self,
        model_from_world: Sim3,
        goal_world: np.ndarray,
        *,
        with_depth: bool = False,
        frame: str = "view0",
        position_noise: float = 0.0,
        seed: int = 0,
        goal_valid: bool = True,
    ) -> None:
        self.m = model_from_world
        self.goal_world = goal_world
        self.with_depth = with_depth
        self.frame = frame
        self.noise = position_noise
        self.rng = np.random.default_rng(seed)
        self.goal_valid = goal_valid
        self.calls = 0

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        self.calls += 1
        world = [v.world_from_cam for v in views[:-1]] + [self.goal_world]
        if self.frame == "world":
            poses = np.stack([np.asarray(p) for p in world])
        else:
            poses = np.stack([self.m.apply_pose(p) for p in world])
        poses[:, :3, 3] += self.rng.normal(scale=self.noise, size=(len(views), 3))
        depth = None
        if self.with_depth:
            depth = np.stack(
                [
                    (v.depth_m if v.depth_m is not None else np.ones((12, 16))) * self.m.scale
                    for v in views
                ]
            ).astype(np.float32)
        valid = np.ones(len(views), bool)
        valid[-1] = self.goal_valid
        return MultiViewPrediction(
            world_from_cam=poses,
            intrinsics=tuple(K for _ in views),
            frame=self.frame,  # type: ignore[arg-type]
            depth=depth,
            pose_valid=valid,
        )


def spread_window() -> list[Observation]:
    pts = [(0.0, 0.0, 0.0), (0.5, 0.1, 0.4), (1.0, 0.6, 0.9), (0.6, 1.0, 1.6), (0.2, 0.7, 2.4)]
    return [obs(i, cam_pose(x, y, yaw)) for i, (x, y, yaw) in enumerate(pts)]


GOAL_WORLD = cam_pose(2.0, 1.5, 0.7)


def test_exact_predictions_recover_goal_in_random_frame() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        backend = ExactBackend(random_sim3(rng), GOAL_WORLD)
        res = LastMeterLocalizer(backend).localize(spread_window(), GOAL)
        assert res.accepted, res.reason
        assert res.goal_world_from_cam is not None
        np.testing.assert_allclose(res.goal_world_from_cam, GOAL_WORLD, atol=1e-8)
        assert res.position_xy is not None
        np.testing.assert_allclose(res.position_xy, [2.0, 1.5], atol=1e-8)
        assert res.yaw_rad == pytest.approx(0.7, abs=1e-8)
        assert res.quality is not None
        assert res.quality.scale_source == "centres"
        assert res.quality.scale == pytest.approx(1.0 / backend.m.scale)
        assert res.quality.rms_residual_m < 1e-8
        assert res.quality.predicted_goal_error_m < 1e-6
        assert backend.calls == 1


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_property_exact_recovery(seed: int) -> None:
    rng = np.random.default_rng(seed)
    goal = cam_pose(*rng.uniform(-2, 2, size=2), float(rng.uniform(-math.pi, math.pi)))
    res = LastMeterLocalizer(ExactBackend(random_sim3(rng), goal)).localize(spread_window(), GOAL)
    assert res.goal_world_from_cam is not None
    np.testing.assert_allclose(res.goal_world_from_cam, goal, atol=1e-7)


def test_depth_scale_used_when_backend_predicts_depth() -> None:
    m = random_sim3(np.random.default_rng(5))
    backend = ExactBackend(m, GOAL_WORLD, with_depth=True, position_noise=0.01 * m.scale)
    res = LastMeterLocalizer(backend).localize(spread_window(), GOAL)
    assert res.quality is not None
    assert res.quality.scale_source == "depth"
    # Depth is exact, so the scale is exact although the centres are noisy.
    assert res.quality.scale == pytest.approx(1.0 / m.scale, rel=1e-6)
    off = LastMeterLocalizer(backend, config=LastMeterLocalizerConfig(depth_scale=False))
    res2 = off.localize(spread_window(), GOAL)
    assert res2.quality is not None and res2.quality.scale_source == "centres"
    assert res2.quality.scale != pytest.approx(1.0 / m.scale, rel=1e-6)


def test_depth_scale_function_hand_worked() -> None:
    metric = np.array([[2.0, 4.0], [0.0, 20.0]])  # 0 invalid, 20 beyond max_depth_m
    pred = np.array([[1.0, 2.0], [1.0, 1.0]])
    assert depth_scale([metric], [pred], min_pixels=2) == pytest.approx(2.0)
    assert depth_scale([metric], [pred], min_pixels=3) is None
    # Predicted map at half resolution is resampled (nearest) to the metric size.
    big = np.full((4, 4), 3.0)
    assert depth_scale([big], [np.full((2, 2), 1.5)], min_pixels=1) == pytest.approx(2.0)
    # Median: robust to a few wild ratios.
    m = np.full((10, 10), 2.0)
    p = np.full((10, 10), 1.0)
    p[0, :3] = 100.0
    assert depth_scale([m], [p], min_pixels=1) == pytest.approx(2.0)
    assert depth_scale([], []) is None


def test_world_frame_prediction_skips_alignment() -> None:
    backend = ExactBackend(Sim3.identity(), GOAL_WORLD, frame="world")
    res = LastMeterLocalizer(backend).localize(spread_window()[:2], GOAL)
    assert res.accepted, res.reason
    assert res.quality is not None and res.quality.scale_source == "world"
    np.testing.assert_allclose(res.goal_world_from_cam, GOAL_WORLD)


def test_gate_rejects_noisy_alignment() -> None:
    m = random_sim3(np.random.default_rng(7))
    backend = ExactBackend(m, GOAL_WORLD, position_noise=0.3 * m.scale, seed=1)
    res = LastMeterLocalizer(backend).localize(spread_window(), GOAL)
    assert not res.accepted
    assert "predicted goal error" in res.reason or "residual" in res.reason
    assert res.quality is not None and res.quality.predicted_goal_error_m > 0.2
    # The estimate is still reported for diagnostics.
    assert res.goal_world_from_cam is not None


def test_degenerate_alignment_is_rejected_not_raised() -> None:
    # Rotating in place: coincident reference centres, scale undetermined.
    window = [obs(i, cam_pose(1.0, 1.0, 0.5 * i)) for i in range(5)]
    backend = ExactBackend(random_sim3(np.random.default_rng(1)), GOAL_WORLD)
    res = LastMeterLocalizer(backend).localize(window, GOAL)
    assert not res.accepted and "degenerate alignment" in res.reason
    assert res.goal_world_from_cam is None


def test_too_few_keyframes_and_unposed_goal() -> None:
    backend = ExactBackend(random_sim3(np.random.default_rng(2)), GOAL_WORLD)
    res = LastMeterLocalizer(backend).localize(spread_window()[:1], GOAL)
    assert not res.accepted and "min_views" in res.reason and backend.calls == 0
    unposed = ExactBackend(random_sim3(np.random.default_rng(2)), GOAL_WORLD, goal_valid=False)
    res2 = LastMeterLocalizer(unposed).localize(spread_window(), GOAL)
    assert not res2.accepted and "could not pose" in res2.reason


class BadBackend:
    name = "bad"

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        if self.mode == "raise":
            raise TimeoutError("geometry model timed out")
        if self.mode == "nan":
            poses = np.repeat(np.eye(4)[None], len(views), axis=0)
            poses[-1, 0, 3] = np.nan
            return MultiViewPrediction(poses, tuple(K for _ in views))  # raises inside
        return MultiViewPrediction(np.repeat(np.eye(4)[None], 2, axis=0), (K, K))


@pytest.mark.parametrize("mode", ["raise", "nan", "wrong_count"])
def test_backend_faults_become_backend_error(mode: str) -> None:
    with pytest.raises(BackendError):
        LastMeterLocalizer(BadBackend(mode)).localize(spread_window(), GOAL)


def test_non_finite_prediction_is_caught_even_if_constructed() -> None:
    class Sneaky:
        name = "sneaky"

        def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
            pred = MultiViewPrediction(
                np.repeat(np.eye(4)[None], len(views), axis=0), tuple(K for _ in views)
            )
            pred.world_from_cam[-1, 0, 3] = np.inf  # mutated after validation
            return pred

    with pytest.raises(BackendError, match="non-finite"):
        LastMeterLocalizer(Sneaky()).localize(spread_window(), GOAL)


def test_yaw_of_vertical_goal_is_none() -> None:
    from anyimagenav.localization import LocalizationResult

    down = make_pose(rot_x(math.pi), [0.0, 0.0, 1.0])  # camera looks straight down
    assert LocalizationResult(accepted=True, reason="", goal_world_from_cam=down).yaw_rad is None
    level = cam_pose(0, 0, 1.0)
    assert LocalizationResult(True, "", level).yaw_rad == pytest.approx(yaw_of(level))
    assert LocalizationResult(False, "x").position_xy is None


@pytest.mark.parametrize(
    "kwargs", [{"max_goal_error_m": 0.0}, {"min_depth_pixels": 0}, {"min_views": 0}]
)
def test_config_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        LastMeterLocalizerConfig(**kwargs)  # type: ignore[arg-type]


def test_localize_prediction_reuses_a_prediction_without_a_call() -> None:
    m = random_sim3(np.random.default_rng(11))
    backend = ExactBackend(m, GOAL_WORLD)
    window = spread_window()
    from anyimagenav.localization import views_from_observations

    pred = backend.infer(views_from_observations(window, GOAL))
    loc = LastMeterLocalizer(backend)
    res = loc.localize_prediction(window, pred)
    assert backend.calls == 1  # only the call made above
    assert res.accepted and res.goal_world_from_cam is not None
    np.testing.assert_allclose(res.goal_world_from_cam, GOAL_WORLD, atol=1e-8)
    with pytest.raises(BackendError):
        loc.localize_prediction(window[:3], pred)  # 5 + 1 views predicted, 3 + 1 given
