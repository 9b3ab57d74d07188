"""anyimagenav.testing: pose helpers, the synthetic room, and the conformance checks
catching broken backends (each check must be able to fail)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.backends.base import FeatureMap, GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ConfigError, ShapeError
from anyimagenav.geometry import invert_se3, look_at, make_pose, rot_x, rot_z
from anyimagenav.testing import (
    ConformanceError,
    GeometryCase,
    SyntheticRoom,
    assert_pose_close,
    check_feature_backend,
    check_geometry_backend,
    make_geometry_case,
    pose_error,
    procedural_texture,
    yaw_error_deg,
)
from anyimagenav.types import CameraIntrinsics

# ------------------------------------------------------------------ pose helpers


def test_pose_error_hand_worked() -> None:
    a = make_pose(rot_z(math.radians(30.0)), [3.0, 4.0, 0.0])
    pos, rot = pose_error(a, np.eye(4))
    assert pos == pytest.approx(5.0)
    assert rot == pytest.approx(30.0)
    assert pose_error(a, a) == pytest.approx((0.0, 0.0), abs=1e-6)


def test_yaw_error_wraps() -> None:
    cam_at = lambda deg: look_at(  # noqa: E731
        [0, 0, 1], [math.cos(math.radians(deg)), math.sin(math.radians(deg)), 1]
    )
    assert yaw_error_deg(cam_at(350.0), cam_at(10.0)) == pytest.approx(20.0)
    assert yaw_error_deg(cam_at(-170.0), cam_at(170.0)) == pytest.approx(20.0)
    assert yaw_error_deg(cam_at(0.0), cam_at(180.0)) == pytest.approx(180.0)


def test_assert_pose_close_says_what_failed() -> None:
    a = make_pose(rot_x(math.radians(2.0)), [0.0, 0.0, 0.03])
    assert_pose_close(a, np.eye(4), pos_atol_m=0.05, rot_atol_deg=2.5)
    with pytest.raises(ConformanceError, match=r"goal: position error 0\.0300 m") as info:
        assert_pose_close(a, np.eye(4), pos_atol_m=0.01, rot_atol_deg=5.0, what="goal")
    assert isinstance(info.value, AssertionError)
    with pytest.raises(ConformanceError, match=r"rotation error 2\.000 deg"):
        assert_pose_close(a, np.eye(4), pos_atol_m=1.0, rot_atol_deg=1.0)


@settings(max_examples=30, deadline=None)
@given(
    st.floats(-math.pi, math.pi),
    st.floats(-1.0, 1.0),
    st.lists(st.floats(-5, 5), min_size=3, max_size=3),
)
def test_pose_error_is_invariant_to_a_common_rigid_motion(
    yaw: float, tilt: float, t: list[float]
) -> None:
    a = make_pose(rot_z(0.3) @ rot_x(0.2), [1.0, 2.0, 0.5])
    b = make_pose(rot_z(0.1), [1.2, 1.9, 0.4])
    g = make_pose(rot_z(yaw) @ rot_x(tilt), t)
    # Left-multiplying both poses by g changes neither the distance nor the relative angle.
    assert pose_error(g @ a, g @ b) == pytest.approx(pose_error(a, b), abs=1e-6)


# ------------------------------------------------------------------ synthetic room


def test_room_depth_is_exact_on_a_hand_worked_view() -> None:
    room = SyntheticRoom.generate(0, size_m=(5.0, 4.0, 2.6), n_blocks=0)
    k = CameraIntrinsics.from_hfov(64, 48, 60.0)
    eye = np.array([1.0, 2.0, 1.3])
    rgb, depth = room.render(look_at(eye, eye + [1.0, 0.0, 0.0]), k)
    assert rgb.shape == (48, 64, 3) and rgb.dtype == np.uint8
    assert depth.dtype == np.float32
    # Looking along +X at the wall x = 5 from x = 1: z-depth 4 m at every pixel of that wall.
    centre = depth[20:28, 28:36]
    np.testing.assert_allclose(centre, 4.0, rtol=1e-6)


@settings(max_examples=10, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-0.6, 0.6))
def test_room_surface_points_lie_on_the_walls(yaw: float, pitch: float) -> None:
    size = (5.0, 4.0, 2.6)
    room = SyntheticRoom.generate(1, size_m=size, n_blocks=0, texels_per_m=16.0)
    k = CameraIntrinsics.from_hfov(24, 18, 90.0)
    eye = np.array([2.0, 1.5, 1.2])
    fwd = np.array(
        [math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), math.sin(pitch)]
    )
    pose = look_at(eye, eye + fwd)
    _, depth = room.render(pose, k)
    j, i = np.meshgrid(np.arange(24) + 0.5, np.arange(18) + 0.5)
    cam = np.stack([(j - k.cx) / k.fx * depth, (i - k.cy) / k.fy * depth, depth], axis=-1)
    pts = cam.reshape(-1, 3) @ pose[:3, :3].T + pose[:3, 3]
    # Every hit point is on a face: some coordinate is 0 or the room extent.
    on_face = np.min(np.abs(np.concatenate([pts, pts - np.array(size)], axis=1)), axis=1)
    assert float(on_face.max()) < 1e-6


def test_room_generation_is_seeded() -> None:
    a = SyntheticRoom.generate(3, texels_per_m=30.0)
    b = SyntheticRoom.generate(3, texels_per_m=30.0)
    assert all(np.array_equal(a.textures[f], b.textures[f]) for f in a.textures)
    c = SyntheticRoom.generate(4, texels_per_m=30.0)
    assert not np.array_equal(a.textures["x0"], c.textures["x0"])
    tex = procedural_texture(32, 48, np.random.default_rng(0))
    assert tex.shape == (32, 48, 3) and tex.dtype == np.uint8


def test_room_rejects_bad_configuration() -> None:
    room = SyntheticRoom.generate(0, n_blocks=0, texels_per_m=16.0)
    with pytest.raises(ConfigError, match="outside the room"):
        room.render(
            look_at([-1.0, 1.0, 1.0], [1.0, 1.0, 1.0]), CameraIntrinsics.from_hfov(8, 8, 90)
        )
    with pytest.raises(ConfigError, match="lacks faces"):
        SyntheticRoom((1.0, 1.0, 1.0), {"x0": room.textures["x0"]})
    with pytest.raises(ConfigError, match="n_keyframes"):
        make_geometry_case(0, n_keyframes=0)


def test_geometry_case_layout() -> None:
    case = make_geometry_case(5, n_keyframes=3, image_size=(96, 72), goal_intrinsics_known=False)
    assert len(case.views) == 4 and case.goal_index == 3
    for view in case.views[:-1]:
        assert view.depth_m is not None and view.world_from_cam is not None
        assert view.intrinsics is not None and view.rgb.shape == (72, 96, 3)
    goal = case.views[-1]
    assert goal.depth_m is None and goal.world_from_cam is None and goal.intrinsics is None
    for kf in case.world_from_cam[:-1]:
        dist = float(np.linalg.norm(kf[:3, 3] - case.world_from_cam[-1][:3, 3]))
        assert 0.4 <= dist <= 2.2
        assert pose_error(kf, case.world_from_cam[-1])[1] <= 45.0 + 1e-6


# ------------------------------------------------------------------ feature checks


class _GoodFeatures:
    name = "good"

    def extract(self, rgb: np.ndarray) -> FeatureMap:
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.dtype != np.uint8:
            raise ShapeError("rgb", "(H, W, 3) uint8", getattr(rgb, "shape", rgb))
        h, w = rgb.shape[0] // 8, rgb.shape[1] // 8
        f = rgb[: h * 8, : w * 8].reshape(h, 8, w, 8, 3).mean(axis=(1, 3)).astype(np.float32)
        return FeatureMap(f, 8.0, (rgb.shape[1], rgb.shape[0]))


class _NoisyFeatures(_GoodFeatures):
    name = "noisy"

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def extract(self, rgb: np.ndarray) -> FeatureMap:
        fm = super().extract(rgb)
        return FeatureMap(
            fm.features + self.rng.normal(size=fm.features.shape).astype(np.float32),
            8.0,
            fm.image_size,
        )


class _LaxFeatures(_GoodFeatures):
    name = "lax"

    def extract(self, rgb: np.ndarray) -> FeatureMap:  # accepts anything array-like
        arr = np.asarray(rgb)
        if arr.ndim == 2:
            arr = np.repeat(arr[..., None], 3, axis=2)
        return super().extract(arr.astype(np.uint8))


class _WrongSizeFeatures(_GoodFeatures):
    name = "wrong-size"

    def extract(self, rgb: np.ndarray) -> FeatureMap:
        fm = super().extract(rgb)
        return FeatureMap(fm.features, 8.0, (fm.image_size[1], fm.image_size[0]))


class _WrongStrideFeatures(_GoodFeatures):
    name = "wrong-stride"

    def extract(self, rgb: np.ndarray) -> FeatureMap:
        fm = super().extract(rgb)
        return FeatureMap(fm.features, 16.0, fm.image_size)


class _CrashingFeatures(_GoodFeatures):
    name = "crash"

    def extract(self, rgb: np.ndarray) -> FeatureMap:
        raise RuntimeError("out of memory")


def test_feature_check_passes_a_good_backend() -> None:
    check_feature_backend(_GoodFeatures(), image_sizes=((96, 72), (64, 64)))


@pytest.mark.parametrize(
    ("backend", "match"),
    [
        (_NoisyFeatures(), "not deterministic"),
        (_LaxFeatures(), "was accepted"),
        (_WrongSizeFeatures(), "image_size"),
        (_WrongStrideFeatures(), "does not cover"),
        (_CrashingFeatures(), "raised RuntimeError: out of memory"),
        (object(), "string attribute 'name'"),
    ],
)
def test_feature_check_catches_broken_backends(backend: object, match: str) -> None:
    with pytest.raises(ConformanceError, match=match):
        check_feature_backend(backend, image_sizes=((96, 72),))  # type: ignore[arg-type]


# ------------------------------------------------------------------ geometry checks


@pytest.fixture(scope="module")
def case() -> GeometryCase:
    return make_geometry_case(0, n_keyframes=3, image_size=(96, 72))


class _Oracle:
    """Knows the truth; ``mode`` breaks it in one specific way."""

    def __init__(self, case: GeometryCase, *, frame: str = "view0", mode: str = "ok") -> None:
        self.case, self.frame, self.mode = case, frame, mode
        self.name = f"oracle-{frame}-{mode}"
        self.calls = 0

    def infer(self, views: list[GeometryView]) -> MultiViewPrediction:
        self.calls += 1
        if not views:
            if self.mode == "accepts-empty":
                return MultiViewPrediction(np.eye(4)[None], (self.case.intrinsics[0],))
            raise BackendError("no views")
        truth = self.case.world_from_cam.copy()
        if self.frame == "view0":
            scale = 0.37  # arbitrary model scale
            poses = np.stack([invert_se3(truth[0]) @ p for p in truth])
            poses[:, :3, 3] *= scale
        else:
            poses = truth
        if self.mode == "cam-from-world":
            poses = np.stack([invert_se3(p) for p in poses])
        if self.mode == "not-anchored":
            poses = truth
        if self.mode == "noisy":
            poses = poses.copy()
            poses[1:, :3, 3] += 1e-4 * self.calls
        if self.mode == "moved-keyframes":
            poses = poses.copy()
            poses[0, 0, 3] += 0.5
        intr = list(self.case.intrinsics)
        if self.mode == "wrong-intrinsics":
            intr[0] = intr[0].scaled(48, 36)
        n = len(views) - 1 if self.mode == "wrong-count" else len(views)
        return MultiViewPrediction(
            poses[:n],
            tuple(intr[:n]),
            frame=self.frame,  # type: ignore[arg-type]
            attention_scores=np.linspace(0, 1, n),
            feature_scores=np.ones(n),
        )


def test_geometry_check_passes_oracles(case: GeometryCase) -> None:
    check_geometry_backend(_Oracle(case), case=case, metric_world=False)
    check_geometry_backend(_Oracle(case, frame="world"), case=case, metric_world=True)
    check_geometry_backend(_Oracle(case, frame="world"), case=case)


@pytest.mark.parametrize(
    ("frame", "mode", "metric_world", "match"),
    [
        ("view0", "cam-from-world", None, "relative to view 0|view 0 is not"),
        ("view0", "not-anchored", None, "view 0 is not the identity"),
        ("view0", "noisy", None, "not deterministic"),
        ("view0", "accepts-empty", None, "empty view list was accepted"),
        ("view0", "wrong-count", None, "poses for 4 views"),
        ("view0", "wrong-intrinsics", None, "intrinsics\\[0\\] is for 48x36"),
        ("view0", "ok", True, "expected 'world'"),
        ("world", "ok", False, "expected 'view0'"),
        ("world", "moved-keyframes", None, "must keep the keyframes' given poses"),
        ("world", "cam-from-world", None, "keyframes' given poses"),
    ],
)
def test_geometry_check_catches_broken_backends(
    case: GeometryCase, frame: str, mode: str, metric_world: bool | None, match: str
) -> None:
    with pytest.raises(ConformanceError, match=match):
        check_geometry_backend(
            _Oracle(case, frame=frame, mode=mode), case=case, metric_world=metric_world
        )


def test_cam_from_world_mixup_is_named(case: GeometryCase) -> None:
    # Re-anchored camera-from-world poses keep view 0 at the identity: only relative rotations expose them.
    class Mixed(_Oracle):
        def infer(self, views: list[GeometryView]) -> MultiViewPrediction:
            pred = super().infer(views)
            poses = np.stack([invert_se3(p) for p in pred.world_from_cam])
            return MultiViewPrediction(poses, pred.intrinsics, frame="view0")

    with pytest.raises(ConformanceError, match="camera-from-world"):
        check_geometry_backend(Mixed(case), case=case)
    # Random-weight models: skip accuracy, keep every other check.
    check_geometry_backend(_Oracle(case), case=case, pose_tolerance=None)
