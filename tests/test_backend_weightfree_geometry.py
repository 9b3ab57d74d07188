"""Weight-free geometry backend: accuracy, confidence, self-checks, FOV search, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.backends.base import GeometryBackend, GeometryView
from anyimagenav.backends.geometry import _pnp
from anyimagenav.backends.geometry.weightfree import (
    WeightFreeGeometry,
    WeightFreeGeometryConfig,
    _Features,
    estimate_noise_grey,
)
from anyimagenav.errors import BackendError, ConfigError, ShapeError
from anyimagenav.geometry import look_at, make_pose, rot_x, rot_z
from anyimagenav.localization.verifier import s_conf_from_scores
from anyimagenav.testing import (
    GeometryCase,
    SyntheticRoom,
    check_geometry_backend,
    make_geometry_case,
    pose_error,
    procedural_texture,
    yaw_error_deg,
)
from anyimagenav.types import CameraIntrinsics

SIZE = (256, 256)
TAU = 0.1  # the paper's default acceptance threshold on S_conf (Eq. 8)


@pytest.fixture(scope="module")
def room() -> SyntheticRoom:
    return SyntheticRoom.generate(100)


@pytest.fixture(scope="module")
def other_room() -> SyntheticRoom:
    return SyntheticRoom.generate(200)


@pytest.fixture(scope="module")
def backend() -> WeightFreeGeometry:
    return WeightFreeGeometry()


def _cases(room: SyntheticRoom, n: int, **kw: object) -> list[GeometryCase]:
    return [
        make_geometry_case(seed, n_keyframes=4, image_size=SIZE, room=room, **kw)  # type: ignore[arg-type]
        for seed in range(n)
    ]


def _s_conf(backend: WeightFreeGeometry, case: GeometryCase) -> tuple[float, bool]:
    pred = backend.infer(list(case.views))
    s = s_conf_from_scores(pred.attention_scores, pred.feature_scores, goal_index=-1)
    return s, bool(pred.pose_valid[-1])


def test_recovers_goal_pose_in_synthetic_room(
    room: SyntheticRoom, backend: WeightFreeGeometry
) -> None:
    """Keyframes 0.5-2 m from the goal and up to 45 deg apart: median <= 5 cm and <= 1 deg."""
    pos, rot, yaw = [], [], []
    for case in _cases(room, 10):
        truth = case.world_from_cam
        goal = truth[-1]
        for k in truth[:-1]:  # the generator's promise, checked
            assert 0.45 <= np.linalg.norm(k[:3, 3] - goal[:3, 3]) <= 2.2
            assert pose_error(k, goal)[1] <= 45.0 + 1e-6
        pred = backend.infer(list(case.views))
        assert pred.frame == "world"
        np.testing.assert_array_equal(pred.world_from_cam[:-1], truth[:-1])  # passed through
        if pred.pose_valid[-1]:
            p, r = pose_error(pred.world_from_cam[-1], goal)
            pos.append(p)
            rot.append(r)
            yaw.append(yaw_error_deg(pred.world_from_cam[-1], goal))
    assert len(pos) >= 9, f"only {len(pos)} of 10 goals registered"
    assert float(np.median(pos)) <= 0.05
    assert float(np.median(rot)) <= 1.0
    assert float(np.median(yaw)) <= 1.0
    assert max(pos) <= 0.15


def test_confidence_separates_correct_goals_from_another_room(
    room: SyntheticRoom, other_room: SyntheticRoom, backend: WeightFreeGeometry
) -> None:
    same = [_s_conf(backend, c) for c in _cases(room, 8)]
    other = [_s_conf(backend, c) for c in _cases(room, 8, goal_room=other_room)]
    # Photos of another room: never posed, S_conf exactly 0 (the minimum of both lists).
    assert all(not valid for _, valid in other)
    assert all(s == 0.0 for s, _ in other)
    # Correct registrations are accepted at the paper's tau.
    accepted = [s for s, valid in same if valid]
    assert len(accepted) >= 7
    assert min(accepted) > TAU
    assert min(s for s, _ in same if _) > max(s for s, _ in other)


def test_scores_follow_the_documented_layout(
    room: SyntheticRoom, backend: WeightFreeGeometry
) -> None:
    case = make_geometry_case(3, n_keyframes=4, image_size=SIZE, room=room)
    pred = backend.infer(list(case.views))
    assert pred.pose_valid is not None and pred.pose_valid.all()
    att, feat = pred.attention_scores, pred.feature_scores
    assert att is not None and feat is not None
    x = pred.extras
    inl = np.asarray(x["inliers_per_view"])
    assert inl[-1] == 0 and inl.sum() == x["inliers"] >= 12
    np.testing.assert_allclose(att[:-1], inl[:-1] / inl.sum())  # inlier shares
    assert att[:-1].sum() == pytest.approx(1.0)
    assert att[-1] == pytest.approx(x["confidence"])
    assert 0.0 < att[-1] <= 1.0
    assert np.all((feat >= 0) & (feat <= 1))
    assert feat[-1] == pytest.approx(min(1.0, x["photometric_ncc"]))  # type: ignore[type-var]
    assert x["goal_index"] == 4 and x["failure"] is None
    assert x["pnp_method"] == "USAC"
    assert x["hfov_deg"] == pytest.approx(90.0) and x["hfov_estimated"] is False
    assert float(x["reproj_error_px"]) < 1.5  # type: ignore[arg-type]
    assert set(x["timing_ms"]) >= {"features", "matching", "pnp", "photometric", "total"}  # type: ignore[arg-type]
    no_photo = WeightFreeGeometry(photometric_check=False).infer(list(case.views))
    assert no_photo.feature_scores is None and no_photo.pose_valid[-1]  # type: ignore[index]


@pytest.mark.parametrize("goal_hfov", [60.0, 105.0])
def test_field_of_view_search_recovers_unknown_goal_intrinsics(
    room: SyntheticRoom, backend: WeightFreeGeometry, goal_hfov: float
) -> None:
    errors = []
    for seed in (1, 2, 5):
        case = make_geometry_case(
            seed,
            n_keyframes=4,
            image_size=SIZE,
            room=room,
            goal_hfov_deg=goal_hfov,
            goal_intrinsics_known=False,
        )
        assert case.views[-1].intrinsics is None
        pred = backend.infer(list(case.views))
        assert pred.pose_valid[-1]  # type: ignore[index]
        assert pred.extras["hfov_estimated"] is True
        assert pred.intrinsics[-1].hfov_deg == pytest.approx(goal_hfov, abs=2.0)
        assert set(pred.extras["hfov_search"]) == set(WeightFreeGeometryConfig().hfov_grid_deg)  # type: ignore[arg-type]
        errors.append(pose_error(pred.world_from_cam[-1], case.world_from_cam[-1]))
    assert float(np.median([e[0] for e in errors])) <= 0.05
    assert float(np.median([e[1] for e in errors])) <= 1.0


def test_large_goal_photo_is_downscaled_for_sift(room: SyntheticRoom) -> None:
    case = make_geometry_case(2, n_keyframes=4, image_size=SIZE, room=room)
    k_big = CameraIntrinsics.from_hfov(800, 600, 70.0)
    photo, _ = room.render(case.world_from_cam[-1], k_big)
    backend = WeightFreeGeometry(max_image_side_px=400)
    for known in (k_big, None):
        pred = backend.infer([*case.views[:-1], GeometryView(rgb=photo, intrinsics=known)])
        assert pred.pose_valid[-1]  # type: ignore[index]
        assert (pred.intrinsics[-1].width, pred.intrinsics[-1].height) == (800, 600)
        assert pred.intrinsics[-1].hfov_deg == pytest.approx(70.0, abs=1.0)
        pos, rot = pose_error(pred.world_from_cam[-1], case.world_from_cam[-1])
        assert pos < 0.05 and rot < 1.0


def _repeated_poster_case() -> tuple[list[GeometryView], np.ndarray, SyntheticRoom]:
    """The same poster on two walls; keyframes only see the copy (a confident wrong pose)."""
    base = SyntheticRoom.generate(3, n_blocks=0)
    textures = dict(base.textures)
    poster = procedural_texture(110, 154, np.random.default_rng(5), shapes=60)
    sx, sy, sz = base.size_m
    texels = textures["y1"].shape[1] / sx

    def paste(face: str, x_m: float, flip: bool) -> None:
        tex = textures[face].copy()
        r0, c0 = int((sz - 0.7 - 1.0) * texels), int(x_m * texels)
        # Walls y0 and y1 are seen from opposite sides: mirror the copy so it reads the same.
        tex[r0 : r0 + 110, c0 : c0 + 154] = poster[:, ::-1] if flip else poster
        textures[face] = tex

    paste("y1", 0.8, flip=False)
    paste("y0", 3.0, flip=True)
    room = SyntheticRoom(base.size_m, textures, ())
    k = CameraIntrinsics.from_hfov(*SIZE, 90.0)
    goal_pose = look_at([1.5, sy - 1.4, 1.2], [1.5, sy, 1.2])
    views = []
    for dx, dist in [(-0.3, 1.2), (0.2, 1.5), (0.4, 1.0), (0.0, 1.8)]:
        pose = look_at([3.7 + dx, dist, 1.2 + 0.1 * dx], [3.7, 0.0, 1.2])
        rgb, depth = room.render(pose, k)
        views.append(GeometryView(rgb=rgb, depth_m=depth, intrinsics=k, world_from_cam=pose))
    goal_rgb, _ = room.render(goal_pose, k)
    views.append(GeometryView(rgb=goal_rgb, intrinsics=k))
    return views, goal_pose, room


def test_photometric_check_rejects_a_repeated_object() -> None:
    views, goal_pose, _ = _repeated_poster_case()
    unchecked = WeightFreeGeometry(photometric_check=False).infer(views)
    # Without the check the copy gives a confident pose metres and ~180 deg away.
    assert unchecked.pose_valid[-1]  # type: ignore[index]
    assert int(unchecked.extras["inliers"]) > 50  # type: ignore[call-overload]
    pos, rot = pose_error(unchecked.world_from_cam[-1], goal_pose)
    assert pos > 1.0 and rot > 90.0
    checked = WeightFreeGeometry().infer(views)
    assert not checked.pose_valid[-1]  # type: ignore[index]
    assert "photometric check" in str(checked.extras["failure"])
    assert float(checked.extras["photometric_ncc"]) < 0.35  # the default gate is 0.7  # type: ignore[arg-type]
    np.testing.assert_array_equal(checked.world_from_cam[-1], np.eye(4))
    assert s_conf_from_scores(checked.attention_scores, checked.feature_scores) == 0.0
    # The rejected pose is kept for diagnosis: the copy's, metres from the goal.
    rejected = np.asarray(checked.extras["rejected_world_from_cam"])
    assert rejected.shape == (4, 4)
    pos, rot = pose_error(rejected, goal_pose)
    assert pos > 1.0 and rot > 90.0


def test_a_pose_rejected_for_too_few_inliers_is_kept_for_diagnosis(room: SyntheticRoom) -> None:
    case = make_geometry_case(1, n_keyframes=4, image_size=SIZE, room=room)
    accepted = WeightFreeGeometry().infer(list(case.views))
    assert accepted.pose_valid[-1]
    assert "rejected_world_from_cam" not in accepted.extras
    n_inliers = int(accepted.extras["inliers"])  # type: ignore[call-overload]
    strict = WeightFreeGeometry(min_inliers=n_inliers + 1).infer(list(case.views))
    assert not strict.pose_valid[-1]
    assert "fewer than min_inliers" in str(strict.extras["failure"])
    np.testing.assert_array_equal(strict.world_from_cam[-1], np.eye(4))
    # The same correspondences, the same pose: what the gate turned down was right.
    rejected = np.asarray(strict.extras["rejected_world_from_cam"])
    pos, rot = pose_error(rejected, case.world_from_cam[-1])
    assert pos < 0.05 and rot < 1.0


def test_competing_hypotheses_are_arbitrated_photometrically() -> None:
    views, goal_pose, room = _repeated_poster_case()
    # One distant keyframe sees the true poster: fewer matches than the copy's four.
    k = CameraIntrinsics.from_hfov(*SIZE, 90.0)
    pose = look_at([2.4, room.size_m[1] - 2.4, 1.3], [1.5, room.size_m[1], 1.2])
    rgb, depth = room.render(pose, k)
    extra = GeometryView(rgb=rgb, depth_m=depth, intrinsics=k, world_from_cam=pose)
    both = [*views[:-1], extra, views[-1]]
    # With one hypothesis the copy's larger consensus wins: a confident pose 2.5 m off.
    single = WeightFreeGeometry(max_hypotheses=1, min_ncc=-1.0).infer(both)
    assert pose_error(single.world_from_cam[-1], goal_pose)[0] > 1.0
    arbitrated = WeightFreeGeometry().infer(both)
    assert arbitrated.pose_valid[-1]  # type: ignore[index]
    pos, rot = pose_error(arbitrated.world_from_cam[-1], goal_pose)
    assert pos < 0.05 and rot < 1.0
    hyps = arbitrated.extras["hypotheses"]
    assert isinstance(hyps, list) and len(hyps) == 2
    (big, big_ncc), (small, small_ncc) = hyps
    assert big > small and big_ncc < 0.35 < 0.9 < small_ncc
    assert arbitrated.extras["inliers"] == small
    inl = np.asarray(arbitrated.extras["inliers_per_view"])
    assert inl[4] == small and inl[:4].sum() == 0  # only the true-poster keyframe supports it


def test_texture_poor_room_gives_no_confident_wrong_pose() -> None:
    room = SyntheticRoom.generate(11, contrast=0.3)
    backend = WeightFreeGeometry()
    for seed in range(6):
        case = make_geometry_case(seed, n_keyframes=4, image_size=SIZE, room=room)
        pred = backend.infer(list(case.views))
        if pred.pose_valid[-1]:  # type: ignore[index]
            pos, rot = pose_error(pred.world_from_cam[-1], case.world_from_cam[-1])
            assert pos < 0.15 and rot < 3.0, (seed, pos, rot)


def test_deterministic_with_and_without_cache(room: SyntheticRoom) -> None:
    case = make_geometry_case(4, n_keyframes=3, image_size=(192, 160), room=room)
    a = WeightFreeGeometry().infer(list(case.views))
    b = WeightFreeGeometry(feature_cache_size=0).infer(list(case.views))
    cached = WeightFreeGeometry()
    cached.infer(list(case.views))
    c = cached.infer(list(case.views))  # every image now from the cache
    for other in (b, c):
        np.testing.assert_array_equal(a.world_from_cam, other.world_from_cam)
        np.testing.assert_array_equal(a.attention_scores, other.attention_scores)  # type: ignore[arg-type]
        np.testing.assert_array_equal(a.feature_scores, other.feature_scores)  # type: ignore[arg-type]


def test_usac_is_seeded_and_the_default_and_classic_ransac_works(room: SyntheticRoom) -> None:
    case = make_geometry_case(2, n_keyframes=4, image_size=SIZE, room=room)
    truth = case.world_from_cam[-1]
    runs = {
        seed: WeightFreeGeometry(
            ransac_method="usac", ransac_seed=seed, feature_cache_size=0
        ).infer(list(case.views))
        for seed in (0, 7)
    }
    again = WeightFreeGeometry(ransac_method="usac", ransac_seed=0).infer(list(case.views))
    np.testing.assert_array_equal(runs[0].world_from_cam, again.world_from_cam)
    for pred in runs.values():
        assert pred.pose_valid[-1] and pred.extras["pnp_method"] == "USAC"  # type: ignore[index]
        pos, rot = pose_error(pred.world_from_cam[-1], truth)
        assert pos < 0.05 and rot < 1.0
    assert WeightFreeGeometryConfig().ransac_method == "usac"
    classic = WeightFreeGeometry(ransac_method="classic").infer(list(case.views))
    assert classic.extras["pnp_method"] in ("SOLVEPNP_SQPNP", "SOLVEPNP_EPNP", "SOLVEPNP_ITERATIVE")
    pos, rot = pose_error(classic.world_from_cam[-1], truth)
    assert pos < 0.05 and rot < 1.0
    with pytest.raises(ConfigError, match="ransac_method"):
        WeightFreeGeometryConfig(ransac_method="magic")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="match_cache_size"):
        WeightFreeGeometryConfig(match_cache_size=-1)


def test_sliding_window_reuses_features_and_matches(room: SyntheticRoom) -> None:
    """A window shifted by one keyframe computes one new image and matches one new pair."""
    case = make_geometry_case(5, n_keyframes=5, image_size=SIZE, room=room)
    views = list(case.views)
    goal = views[-1]
    backend = WeightFreeGeometry()
    first = backend.infer([*views[0:4], goal])
    assert backend.cache_stats == {"feature_hits": 0, "feature_misses": 5, "match_hits": 0}
    second = backend.infer([*views[1:5], goal])
    assert backend.cache_stats == {"feature_hits": 4, "feature_misses": 6, "match_hits": 3}
    fresh = WeightFreeGeometry(feature_cache_size=0).infer([*views[1:5], goal])
    np.testing.assert_array_equal(second.world_from_cam, fresh.world_from_cam)
    np.testing.assert_array_equal(second.attention_scores, fresh.attention_scores)  # type: ignore[arg-type]
    assert first.pose_valid[-1] and second.pose_valid[-1]  # type: ignore[index]
    no_match_cache = WeightFreeGeometry(match_cache_size=0)
    no_match_cache.infer([*views[0:4], goal])
    no_match_cache.infer([*views[1:5], goal])
    assert no_match_cache.cache_stats["match_hits"] == 0


def test_frame_budget_keeps_first_and_last_keyframes(room: SyntheticRoom) -> None:
    case = make_geometry_case(6, n_keyframes=5, image_size=(160, 128), room=room)
    pred = WeightFreeGeometry(max_keyframes=3).infer(list(case.views))
    assert pred.extras["keyframes_used"] == [0, 2, 4]
    inl = np.asarray(pred.extras["inliers_per_view"])
    assert inl[1] == 0 and inl[3] == 0  # skipped keyframes contribute nothing
    assert pred.attention_scores is not None and pred.attention_scores[1] == 0.0


def test_goal_anywhere_and_several_queries(
    room: SyntheticRoom, backend: WeightFreeGeometry
) -> None:
    case = make_geometry_case(2, n_keyframes=3, image_size=SIZE, room=room)
    kf, goal = list(case.views[:-1]), case.views[-1]
    pred = backend.infer([goal, *kf])  # goal first: found by its missing pose
    assert pred.extras["goal_index"] == 0
    assert pose_error(pred.world_from_cam[0], case.world_from_cam[-1])[0] < 0.05
    two = backend.infer([*kf, goal, goal])
    assert two.extras["goal_index"] == 4 and set(two.extras["queries"]) == {3, 4}  # type: ignore[arg-type]
    assert two.pose_valid is not None and two.pose_valid.all()


def test_keyframes_only_is_a_normal_case(room: SyntheticRoom, backend: WeightFreeGeometry) -> None:
    case = make_geometry_case(2, n_keyframes=2, image_size=(128, 96), room=room)
    pred = backend.infer(list(case.views[:-1]))
    np.testing.assert_array_equal(pred.world_from_cam, case.world_from_cam[:-1])
    assert pred.extras["goal_index"] is None
    np.testing.assert_array_equal(pred.attention_scores, [0.0, 0.0])  # type: ignore[arg-type]


def test_textureless_goal_is_rejected_with_a_reason(
    room: SyntheticRoom, backend: WeightFreeGeometry
) -> None:
    case = make_geometry_case(0, n_keyframes=2, image_size=(128, 96), room=room)
    blank = GeometryView(rgb=np.full((96, 128, 3), 127, np.uint8))
    pred = backend.infer([*case.views[:-1], blank])
    assert not pred.pose_valid[-1]  # type: ignore[index]
    assert "fewer than min_inliers" in str(pred.extras["failure"])
    assert "rejected_world_from_cam" not in pred.extras  # no pose was found at all
    assert pred.intrinsics[-1].hfov_deg == pytest.approx(90.0)  # the fallback


def test_bad_input(room: SyntheticRoom, backend: WeightFreeGeometry) -> None:
    case = make_geometry_case(0, n_keyframes=1, image_size=(96, 96), room=room)
    kf, goal = case.views
    with pytest.raises(BackendError, match="empty"):
        backend.infer([])
    with pytest.raises(ShapeError, match=r"views\[1\]"):
        backend.infer([kf, goal.rgb])  # type: ignore[list-item]
    with pytest.raises(BackendError, match="at least one keyframe"):
        backend.infer([goal])
    rgb_only_posed = GeometryView(rgb=kf.rgb, world_from_cam=kf.world_from_cam)
    with pytest.raises(BackendError, match="no intrinsics"):
        backend.infer([rgb_only_posed, goal])
    no_depth = GeometryView(rgb=kf.rgb, intrinsics=kf.intrinsics, world_from_cam=kf.world_from_cam)
    with pytest.raises(BackendError, match="at least one keyframe"):
        backend.infer([no_depth, goal])


@pytest.mark.parametrize(
    "options",
    [
        {"ratio": 0.0},
        {"ratio": 1.5},
        {"min_inliers": 3},
        {"ransac_reproj_px": 0.0},
        {"ransac_confidence": 1.0},
        {"depth_range_m": (1.0, 0.5)},
        {"min_ncc": 0.9, "good_ncc": 0.8},
        {"min_coverage": 1.0},
        {"hfov_grid_deg": ()},
        {"hfov_grid_deg": (5.0, 90.0)},
        {"max_keyframes": 0},
        {"feature_cache_size": -1},
        {"photometric_width": 8},
        {"max_image_side_px": 16},
        {"max_hypotheses": 0},
        {"hypothesis_min_share": 0.0},
        {"denoise_target_grey": 0.0},
        {"noise_threshold_grey": -1.0},
        {"photometric_highpass_px": 0.0},
        {"photometric_refine_from": 1.5},
        {"photometric_refine_from": float("nan")},
    ],
)
def test_config_validation(options: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        WeightFreeGeometryConfig(**options)  # type: ignore[arg-type]


def test_unknown_option_is_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown option"):
        WeightFreeGeometry(inlier_gate=3)


class _SqpnpAlwaysFails:
    """cv2 stand-in whose SQPnP raises like OpenCV's occasional assertion."""

    def __init__(self, cv2: object) -> None:
        self._cv2 = cv2
        self.calls: list[int] = []

    def __getattr__(self, name: str) -> object:
        return getattr(self._cv2, name)

    def solvePnPRansac(self, *args: object, flags: int, **kw: object) -> object:
        self.calls.append(flags)
        if flags == self._cv2.SOLVEPNP_SQPNP:  # type: ignore[attr-defined]
            raise self._cv2.error("(-215:Assertion failed) in SQPnP")  # type: ignore[attr-defined]
        return self._cv2.solvePnPRansac(*args, flags=flags, **kw)  # type: ignore[attr-defined]


def test_sqpnp_assertion_falls_back_to_epnp() -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(0)
    obj = rng.uniform(-1, 1, (60, 3)) + [0.0, 0.0, 4.0]
    k = CameraIntrinsics.from_hfov(256, 256, 90.0).K
    img = obj[:, :2] / obj[:, 2:] * k[0, 0] + k[0, 2]
    fake = _SqpnpAlwaysFails(cv2)
    sol = _pnp.solve_pnp_ransac(
        fake, obj, img, k, reproj_px=2.0, iterations=200, confidence=0.99, method="classic"
    )
    assert sol is not None and sol.method == "SOLVEPNP_EPNP"
    assert fake.calls[:2] == [cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_EPNP]
    assert sol.n_inliers == 60
    np.testing.assert_allclose(sol.cam_from_world, np.eye(4), atol=1e-6)
    assert (
        _pnp.solve_pnp_ransac(
            fake, obj[:5], img[:5], k, reproj_px=2.0, iterations=10, confidence=0.9
        )
        is None
    )


class _UsacAlwaysFails:
    """cv2 stand-in whose USAC entry point (``params=``) raises."""

    def __init__(self, cv2: object) -> None:
        self._cv2 = cv2
        self.usac_calls = 0

    def __getattr__(self, name: str) -> object:
        return getattr(self._cv2, name)

    def solvePnPRansac(self, *args: object, **kw: object) -> object:
        if "params" in kw:
            self.usac_calls += 1
            raise self._cv2.error("(-215:Assertion failed) in USAC")  # type: ignore[attr-defined]
        return self._cv2.solvePnPRansac(*args, **kw)  # type: ignore[attr-defined]


def test_usac_failure_falls_back_to_classic_ransac() -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(0)
    obj = rng.uniform(-1, 1, (60, 3)) + [0.0, 0.0, 4.0]
    k = CameraIntrinsics.from_hfov(256, 256, 90.0).K
    img = obj[:, :2] / obj[:, 2:] * k[0, 0] + k[0, 2]
    usac = _pnp.solve_pnp_ransac(
        cv2, obj, img, k, reproj_px=2.0, iterations=200, confidence=0.99, method="usac"
    )
    assert usac is not None and usac.method == "USAC" and usac.n_inliers == 60
    np.testing.assert_allclose(usac.cam_from_world, np.eye(4), atol=1e-4)
    fake = _UsacAlwaysFails(cv2)
    sol = _pnp.solve_pnp_ransac(
        fake, obj, img, k, reproj_px=2.0, iterations=200, confidence=0.99, method="usac"
    )
    assert fake.usac_calls == 1
    assert sol is not None and sol.method == "SOLVEPNP_SQPNP" and sol.n_inliers == 60
    with pytest.raises(ConfigError, match="method"):
        _pnp.solve_pnp_ransac(
            cv2, obj, img, k, reproj_px=2.0, iterations=9, confidence=0.9, method="x"
        )


def test_refine_pose_and_focal_recovers_the_focal_length() -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(1)
    obj = rng.uniform(-1.5, 1.5, (80, 3)) + [0.0, 0.0, 3.0]
    f_true = (256 / 2) / math.tan(math.radians(70.0) / 2)
    img = obj[:, :2] / obj[:, 2:] * f_true + 128.0
    k_guess = CameraIntrinsics.from_hfov(256, 256, 80.0).K
    sol = _pnp.solve_pnp_ransac(
        cv2, obj, img, k_guess, reproj_px=6.0, iterations=300, confidence=0.99
    )
    assert sol is not None
    refined, k = _pnp.refine_pose_and_focal(
        cv2, obj, img, k_guess, sol, reproj_px=3.0, focal_bounds=(50.0, 500.0), rounds=3
    )
    assert k[0, 0] == pytest.approx(f_true, rel=1e-3)
    assert refined.reproj_px < 0.05
    np.testing.assert_allclose(refined.cam_from_world, np.eye(4), atol=1e-3)


def test_protocol_and_conformance() -> None:
    backend = WeightFreeGeometry()
    assert isinstance(backend, GeometryBackend)
    check_geometry_backend(backend, metric_world=True, pose_tolerance=(0.05, 1.0))
    check_geometry_backend(backend, metric_world=True, seed=1)


# ------------------------------------------------------------------ the built-in simulator


def _builtin_scene_cases(
    n_goals: int,
) -> tuple[list[tuple[list[GeometryView], np.ndarray, np.ndarray]], CameraIntrinsics]:
    """Goals in ProceduralScene(0) with 4 keyframes 0.5-2 m away and <= 45 deg off the
    goal's heading, each paired with a photo taken in another apartment."""
    sim_mod = pytest.importorskip("anyimagenav.sim")
    pytest.importorskip("open3d")
    sim = sim_mod.MeshSimulator(sim_mod.ProceduralScene(seed=0))
    other = sim_mod.MeshSimulator(sim_mod.ProceduralScene(seed=1))
    nav, other_nav = sim.navigability, other.navigability
    free, other_free = nav.largest_component(), other_nav.largest_component()
    height = sim.config.sensor.height_m
    k = sim.intrinsics
    rng = np.random.default_rng(0)
    cases = []
    while len(cases) < n_goals:
        p = nav.sample_cells(rng, free, 1)[0]
        yaw = rng.uniform(-math.pi, math.pi)
        goal = sim_mod.camera_world_from_cam([p[0], p[1], height], yaw)
        goal_rgb, goal_depth = sim.render(goal)
        seen = goal_depth[goal_depth > 0]
        if seen.size < 0.9 * goal_depth.size or np.median(seen) < 1.2:
            continue  # facing a wall up close: nothing to register
        target = goal[:3, 3] + goal[:3, 2] * min(float(np.median(seen)), 3.0)
        keyframes: list[GeometryView] = []
        for _ in range(100):
            if len(keyframes) == 4:
                break
            r, a = rng.uniform(0.5, 2.0), rng.uniform(-math.pi, math.pi)
            q = p + r * np.array([math.cos(a), math.sin(a)])
            if not nav.is_navigable(q):
                continue
            kyaw = math.atan2(target[1] - q[1], target[0] - q[0]) + rng.normal(0.0, 0.1)
            if abs((kyaw - yaw + math.pi) % (2 * math.pi) - math.pi) > math.radians(45.0):
                continue
            pose = sim_mod.camera_world_from_cam([q[0], q[1], height], kyaw)
            rgb, depth = sim.render(pose)
            if depth[depth.shape[0] // 2, depth.shape[1] // 2] < 0.7 * np.linalg.norm(
                target - pose[:3, 3]
            ):
                continue  # a wall between the keyframe and what the goal sees
            keyframes.append(
                GeometryView(rgb=rgb, depth_m=depth, intrinsics=k, world_from_cam=pose)
            )
        if len(keyframes) < 4:
            continue
        q = other_nav.sample_cells(rng, other_free, 1)[0]
        photo, _ = other.render(
            sim_mod.camera_world_from_cam([q[0], q[1], height], rng.uniform(-math.pi, math.pi))
        )
        cases.append((keyframes, goal_rgb, goal, photo))
    return [(kf, g_rgb, g) for kf, g_rgb, g, _ in cases] + [
        (kf, photo, np.full((4, 4), np.nan)) for kf, _, _, photo in cases
    ], k


@pytest.mark.slow
def test_builtin_scene_registration_and_another_room() -> None:
    """Issue 5: median <= 5 cm / 1 deg in a built-in scene, and S_conf separates
    correct registrations from a goal photo of another room."""
    n = 10
    cases, k = _builtin_scene_cases(n)
    backend = WeightFreeGeometry()
    pos, rot, s_correct, s_other = [], [], [], []
    for i, (keyframes, rgb, truth) in enumerate(cases):
        pred = backend.infer([*keyframes, GeometryView(rgb=rgb, intrinsics=k)])
        s = s_conf_from_scores(pred.attention_scores, pred.feature_scores)
        if i >= n:  # another apartment: never posed, S_conf 0
            assert not pred.pose_valid[-1], pred.extras  # type: ignore[index]
            s_other.append(s)
            continue
        if pred.pose_valid[-1]:  # type: ignore[index]
            p, r = pose_error(pred.world_from_cam[-1], truth)
            pos.append(p)
            rot.append(r)
            if p < 0.1:
                s_correct.append(s)
    assert len(pos) >= 0.7 * n
    assert float(np.median(pos)) <= 0.05
    assert float(np.median(rot)) <= 1.0
    assert len(s_correct) >= 0.6 * n
    assert max(s_other) == 0.0
    assert min(s_correct) > TAU


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-math.pi, math.pi),
    st.floats(-1.0, 1.0),
    st.lists(st.floats(-10, 10), min_size=3, max_size=3),
)
def test_blas_free_transform_matches_matrix_product(
    yaw: float, tilt: float, t: list[float]
) -> None:
    pose = make_pose(rot_z(yaw) @ rot_x(tilt), t)
    pts = np.random.default_rng(0).uniform(-5, 5, (50, 3))
    expected = pts @ pose[:3, :3].T + pose[:3, 3]
    np.testing.assert_allclose(_pnp.transform_points_blas_free(pose, pts), expected, atol=1e-12)


def test_zbuffer_keeps_the_nearest_surface() -> None:
    lin = np.array([3, 3, 1, 3, 0])
    z = np.array([2.0, 0.5, 1.0, 0.7, 4.0])
    val = np.array([0.1, 0.2, 0.3, 0.4, 0.5], np.float32)
    img, mask, depth = _pnp._zbuffer(lin, z, val, 5)
    np.testing.assert_array_equal(mask, [True, True, False, True, False])
    np.testing.assert_allclose(img, [0.5, 0.3, 0.0, 0.2, 0.0])
    np.testing.assert_allclose(depth, [4.0, 1.0, 0.0, 0.5, 0.0])


def test_gate_iterations_follow_the_acceptable_inlier_ratio() -> None:
    # 12 of 12: any sample is all-inlier; 12 of 24: p = (12*11*10*9*8)/(24*23*22*21*20).
    assert _pnp.gate_iterations(12, 12, 0.999, 1000) == 1
    p = (12 * 11 * 10 * 9 * 8) / (24 * 23 * 22 * 21 * 20)
    assert _pnp.gate_iterations(24, 12, 0.999, 1000) == math.ceil(
        math.log(0.001) / math.log(1.0 - p)
    )
    assert _pnp.gate_iterations(24, 12, 0.999, 1000) == 368
    assert _pnp.gate_iterations(200, 12, 0.999, 1000) == 1000  # the cap
    assert _pnp.gate_iterations(4, 12, 0.999, 1000) == 1000  # too few to sample


class _CountingCv2:
    """cv2 stand-in that counts classic RANSAC runs."""

    def __init__(self, cv2: object) -> None:
        self._cv2 = cv2
        self.runs: list[tuple[int, int]] = []

    def __getattr__(self, name: str) -> object:
        return getattr(self._cv2, name)

    def solvePnPRansac(self, *args: object, **kw: object) -> object:
        self.runs.append((int(kw["flags"]), int(kw["iterationsCount"])))  # type: ignore[call-overload]
        return self._cv2.solvePnPRansac(*args, **kw)  # type: ignore[attr-defined]


def test_classic_ransac_stops_without_consensus_and_caps_iterations() -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(3)
    k = CameraIntrinsics.from_hfov(256, 256, 90.0).K
    obj = rng.uniform(-1, 1, (20, 3)) + [0.0, 0.0, 4.0]
    noise = rng.uniform(0, 256, (20, 2))  # no consistent pose at all
    fake = _CountingCv2(cv2)
    sol = _pnp.solve_pnp_ransac(
        fake, obj, noise, k, reproj_px=1.0, iterations=1000, confidence=0.999, min_inliers=12
    )
    if sol is None:  # no consensus: SQPnP only, EPnP and the iterative solver not run
        assert [f for f, _ in fake.runs] == [cv2.SOLVEPNP_SQPNP]
    else:
        assert sol.n_inliers < 12
    assert fake.runs[0][1] == _pnp.gate_iterations(20, 12, 0.999, 1000) < 1000
    # The capped run finds the same pose as the uncapped one on a clean problem.
    img = obj[:, :2] / obj[:, 2:] * k[0, 0] + k[0, 2]
    capped = _pnp.solve_pnp_ransac(
        cv2, obj, img, k, reproj_px=2.0, iterations=1000, confidence=0.999, min_inliers=12
    )
    full = _pnp.solve_pnp_ransac(cv2, obj, img, k, reproj_px=2.0, iterations=1000, confidence=0.999)
    assert capped is not None and full is not None and capped.n_inliers == 20
    np.testing.assert_array_equal(capped.cam_from_world, full.cam_from_world)


def test_noise_estimate_measures_additive_white_noise() -> None:
    import cv2

    flat = np.full((128, 128), 120, np.uint8)
    assert estimate_noise_grey(cv2, flat) == 0.0
    rng = np.random.default_rng(3)
    for sigma in (5.0, 20.0):
        noisy = np.clip(120 + rng.normal(0, sigma, flat.shape), 0, 255).astype(np.uint8)
        assert estimate_noise_grey(cv2, noisy) == pytest.approx(sigma, rel=0.05)
    assert estimate_noise_grey(cv2, np.zeros((2, 9), np.uint8)) == 0.0


def test_noisy_images_are_smoothed_before_sift_and_clean_ones_are_not() -> None:
    rgb = procedural_texture(256, 256, np.random.default_rng(5))
    on, off = WeightFreeGeometry(), WeightFreeGeometry(denoise=False)
    clean_on, clean_off = on._features(rgb), off._features(rgb)
    assert clean_on.blur_px == 0.0
    np.testing.assert_array_equal(clean_on.uv, clean_off.uv)  # clean: untouched
    noise = np.random.default_rng(0).normal(0, 25.5, rgb.shape)
    noisy = np.clip(rgb + noise, 0, 255).astype(np.uint8)
    # ~24 grey levels estimated (clipping) -> sigma = 24 / (2 sqrt(pi) 4.5) ~ 1.0 px
    assert on._features(noisy).blur_px == pytest.approx(1.0, abs=0.15)
    assert off._features(noisy).blur_px == 0.0


def test_band_passed_photometric_check_ignores_a_shared_room_layout() -> None:
    """Two unrelated textures on the same bright-top / dark-bottom shading correlate
    without the band-pass and not with it; the same texture correlates with both."""
    import cv2

    h = w = 64  # the check's default width
    shade = np.linspace(0.9, 0.1, h, dtype=np.float32)[:, None] * np.ones((1, w), np.float32)
    rng = np.random.default_rng(1)
    tex_a = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 1.0)
    tex_b = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 1.0)
    goal, same, other = shade + tex_a, (shade + tex_a).ravel(), (shade + tex_b).ravel()
    mask = np.ones(h * w, bool)
    plain = _pnp._ncc(cv2, other, mask, goal, (h, w), 1.0)[0]
    banded = _pnp._ncc(cv2, other, mask, goal, (h, w), 1.0, 4.0)[0]
    assert plain > 0.9  # measured 0.93
    assert abs(banded) < 0.1  # measured 0.01
    assert _pnp._ncc(cv2, same, mask, goal, (h, w), 1.0, 4.0)[0] == pytest.approx(1.0, abs=1e-5)


def test_goal_is_smoothed_like_noisy_keyframes(room: SyntheticRoom) -> None:
    """Keyframes with habitat-like RGB noise are smoothed before SIFT; the clean goal
    is then smoothed with the keyframes' Gaussian, so both are described alike."""
    import dataclasses

    case = _cases(room, 1)[0]
    rng = np.random.default_rng(7)
    views = []
    for v in case.views:
        if v.world_from_cam is not None:
            noisy = np.clip(v.rgb + rng.normal(0, 25.5, v.rgb.shape), 0, 255).astype(np.uint8)
            v = dataclasses.replace(v, rgb=noisy)
        views.append(v)
    backend = WeightFreeGeometry()
    seen: list[tuple[float | None, float]] = []
    inner = backend._features

    def spy(rgb: np.ndarray, max_scale: float = 1.0, blur_px: float | None = None):  # type: ignore[no-untyped-def]
        feats = inner(rgb, max_scale, blur_px)
        seen.append((blur_px, feats.blur_px))
        return feats

    backend._features = spy  # type: ignore[method-assign]
    backend.infer(views)
    kf_blurs = [applied for asked, applied in seen[:-1]]
    assert all(b > 0.5 for b in kf_blurs)  # noise ~25 grey levels: smoothed
    goal_asked, goal_applied = seen[-1]
    assert goal_asked == pytest.approx(float(np.median(kf_blurs)), abs=0.01)
    assert goal_applied == goal_asked
    pred = backend.infer(views)
    assert pred.pose_valid[-1]
    assert pose_error(pred.world_from_cam[-1], case.world_from_cam[-1])[0] <= 0.03
    off = WeightFreeGeometry(match_goal_blur=False)
    assert off._features(case.views[-1].rgb).blur_px == 0.0  # the clean goal alone: untouched


def _reference_matches(a: np.ndarray, b: np.ndarray, ratio: float) -> tuple[np.ndarray, ...]:
    """Ratio test with np.partition and mutual nearest neighbours (the textbook form)."""
    cv2 = pytest.importorskip("cv2")
    sim = cv2.gemm(a, b, 1.0, None, 0.0, flags=cv2.GEMM_2_T)  # the backend's product
    best = np.argmax(sim, axis=1)
    rows = np.arange(sim.shape[0])
    s1 = sim[rows, best]
    top2 = np.partition(sim, sim.shape[1] - 2, axis=1)[:, -2]
    d1 = np.sqrt(np.maximum(2.0 - 2.0 * s1, 0.0))
    d2 = np.sqrt(np.maximum(2.0 - 2.0 * top2, 0.0))
    keep = (d1 < ratio * d2) & (np.argmax(sim, axis=0)[best] == rows)
    return rows[keep], best[keep], s1[keep]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n_a=st.integers(2, 60), n_b=st.integers(2, 60))
def test_matching_equals_the_partition_ratio_test(seed: int, n_a: int, n_b: int) -> None:
    rng = np.random.default_rng(seed)
    b = rng.random((n_b, 128)).astype(np.float32)
    b[-1] = b[0]  # a tie: both of its nearest neighbours are equally near
    near = b[: n_a // 2] + 0.01 * rng.random((min(n_a // 2, n_b), 128))
    a = np.concatenate([near, rng.random((n_a - near.shape[0], 128))])
    a = (a / np.linalg.norm(a, axis=1, keepdims=True)).astype(np.float32)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    backend = WeightFreeGeometry()
    fa = _Features(np.zeros((n_a, 2)), a)
    fb = _Features(np.zeros((n_b, 2)), b)
    got = backend._match_uncached(fa, fb)
    want = _reference_matches(a, b, backend.config.ratio)
    assert [x.tolist() for x in got[:2]] == [x.tolist() for x in want[:2]]
    np.testing.assert_allclose(got[2], want[2], rtol=1e-5)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n_a=st.integers(2, 60), n_b=st.integers(2, 60))
def test_a_pair_smoothed_for_noise_uses_the_noisy_ratio(seed: int, n_a: int, n_b: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.random((n_a, 128)).astype(np.float32)
    b = rng.random((n_b, 128)).astype(np.float32)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    assert WeightFreeGeometry().config.noisy_ratio is None  # measured, off by default
    backend = WeightFreeGeometry(noisy_ratio=0.9)
    cfg = backend.config
    clean = backend._match_uncached(
        _Features(np.zeros((n_a, 2)), a), _Features(np.zeros((n_b, 2)), b)
    )
    want_clean = _reference_matches(a, b, cfg.ratio)
    assert clean[0].tolist() == want_clean[0].tolist()
    smoothed = _Features(np.zeros((n_b, 2)), b, blur_px=1.0)
    noisy = backend._match_uncached(_Features(np.zeros((n_a, 2)), a), smoothed)
    assert noisy[0].tolist() == _reference_matches(a, b, 0.9)[0].tolist()
    plain = WeightFreeGeometry(noisy_ratio=None)._match_uncached(
        _Features(np.zeros((n_a, 2)), a), smoothed
    )
    assert plain[0].tolist() == want_clean[0].tolist()
    with pytest.raises(ConfigError, match="noisy_ratio"):
        WeightFreeGeometry(noisy_ratio=1.5)


def test_noisy_ratio_keeps_a_match_the_clean_ratio_drops() -> None:
    # a lies between b0 and b1 (orthogonal unit descriptors) so that
    # d(a, b0) / d(a, b1) = 0.85: dropped at 0.8, kept at 0.9 once smoothed.
    from scipy.optimize import brentq

    def ratio_at(theta: float) -> float:
        return math.sin(theta / 2) / math.sin((math.pi / 2 - theta) / 2)

    theta = brentq(lambda t: ratio_at(t) - 0.85, 0.01, math.pi / 4)
    b = np.zeros((2, 128), np.float32)
    b[0, 0] = b[1, 1] = 1.0
    a = np.zeros((2, 128), np.float32)
    a[0, 0], a[0, 1] = math.cos(theta), math.sin(theta)
    a[1, 5] = 1.0  # equidistant from both: never a match
    backend = WeightFreeGeometry(noisy_ratio=0.9)
    fa = _Features(np.zeros((2, 2)), a)
    assert backend._match_uncached(fa, _Features(np.zeros((2, 2)), b))[0].size == 0
    kept = backend._match_uncached(fa, _Features(np.zeros((2, 2)), b, blur_px=0.8))
    assert kept[0].tolist() == [0] and kept[1].tolist() == [0]


def _goal_grey_64(goal: GeometryView) -> tuple[np.ndarray, CameraIntrinsics]:
    import cv2

    assert goal.intrinsics is not None
    grey = cv2.cvtColor(np.ascontiguousarray(goal.rgb), cv2.COLOR_RGB2GRAY)
    tw = 64
    th = round(grey.shape[0] * tw / grey.shape[1])
    small = cv2.resize(grey, (tw, th), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
    return small, goal.intrinsics.scaled(tw, th)


def test_photometric_refinement_moves_an_imprecise_pose_toward_the_truth(
    room: SyntheticRoom,
) -> None:
    """A right pose 18 cm off scores 0.40 (below ``min_ncc``); the coordinate ascent of
    the NCC brings it within a few centimetres and scores it as the truth scores;
    started at the truth it stays there."""
    import cv2

    case = make_geometry_case(4, n_keyframes=4, image_size=SIZE, room=room)
    backend = WeightFreeGeometry()
    sources = {k: backend._warp_source(case.views[k]) for k in range(4)}
    goal_grey, target = _goal_grey_64(case.views[-1])
    truth = np.linalg.inv(case.world_from_cam[-1])
    at_truth = _pnp.photometric_scores(cv2, sources, truth, goal_grey, target, highpass_sigma=4.0)
    assert at_truth[0] > 0.95  # measured 0.963
    off = _pnp._pose_from_rt(cv2, np.zeros(3), np.array([0.15, 0.0, 0.1])) @ truth
    before = _pnp.photometric_scores(cv2, sources, off, goal_grey, target, highpass_sigma=4.0)[0]
    assert before < 0.5  # measured 0.398
    pose, ncc, coverage = _pnp.refine_photometric(
        cv2, sources, off, goal_grey, target, highpass_sigma=4.0
    )
    assert ncc > 0.95 and coverage > 0.5  # measured 0.967
    pos, rot = pose_error(np.linalg.inv(pose), case.world_from_cam[-1])
    assert pos < 0.06 and rot < 1.0  # measured 0.021 m, 0.53 deg (from 0.18 m)
    still, ncc_still, _ = _pnp.refine_photometric(
        cv2, sources, truth, goal_grey, target, highpass_sigma=4.0
    )
    assert ncc_still >= at_truth[0]  # it only climbs
    assert pose_error(np.linalg.inv(still), case.world_from_cam[-1])[0] < 0.06


def test_photometric_check_leaves_out_what_the_keyframes_never_saw(room: SyntheticRoom) -> None:
    """The same keyframes scored at the truth with and without the free-space test: it
    only removes goal pixels (coverage falls or stays), and where the goal camera sees
    what the keyframes saw it keeps the score of the truth."""
    import cv2

    from anyimagenav.geometry.visibility import VisibilityConfig

    case = make_geometry_case(4, n_keyframes=4, image_size=SIZE, room=room)
    backend = WeightFreeGeometry()
    sources = {k: backend._warp_source(case.views[k]) for k in range(4)}
    assert all(src.free_space is not None for src in sources.values())
    goal_grey, target = _goal_grey_64(case.views[-1])
    truth = np.linalg.inv(case.world_from_cam[-1])
    plain = _pnp.photometric_scores(cv2, sources, truth, goal_grey, target, highpass_sigma=4.0)
    free = _pnp.photometric_scores(
        cv2, sources, truth, goal_grey, target, highpass_sigma=4.0, visibility=VisibilityConfig()
    )
    assert free[1] <= plain[1] and free[0] > 0.95
    # A keyframe whose depth says a wall stood 0.3 m before it saw nothing beyond, so
    # the goal pixels whose rays it images are not trusted (those it does not image
    # stay: measured 242 of 2,127 warped pixels at 64 px).
    fs = sources[0].free_space
    assert fs is not None
    blind = dataclasses.replace(
        sources[0], free_space=dataclasses.replace(fs, depth_m=np.full_like(fs.depth_m, 0.3))
    )
    seen = _pnp.photometric_scores(cv2, {0: sources[0]}, truth, goal_grey, target)[1]
    hidden = _pnp.photometric_scores(
        cv2, {0: blind}, truth, goal_grey, target, visibility=VisibilityConfig()
    )[1]
    assert hidden < 0.25 * seen


@given(st.lists(st.floats(-0.3, 0.3, allow_nan=False), min_size=6, max_size=6))
@settings(max_examples=50, deadline=None)
def test_small_motion_is_a_rigid_transform(params: list[float]) -> None:
    """The refinement's steps: ``_pose_from_rt`` of (rotation vector, translation)."""
    import cv2

    m = _pnp._pose_from_rt(cv2, np.array(params[3:]), np.array(params[:3]))
    np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(m[:3, 3], params[:3])
    np.testing.assert_array_equal(m[3], [0.0, 0.0, 0.0, 1.0])
    angle = math.degrees(math.acos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(math.degrees(float(np.linalg.norm(params[3:]))), abs=1e-6)


def _pushed(backend: WeightFreeGeometry) -> WeightFreeGeometry:
    """Every PnP pose pushed 12 cm off, as imprecise noisy keypoints leave a right pose."""
    import dataclasses

    import cv2

    push = _pnp._pose_from_rt(cv2, np.zeros(3), np.array([0.1, 0.0, 0.06]))
    inner = backend._solve

    def solve(*args, **kwargs):  # type: ignore[no-untyped-def]
        sol, k = inner(*args, **kwargs)
        if sol is None:
            return sol, k
        return dataclasses.replace(sol, cam_from_world=push @ sol.cam_from_world), k

    backend._solve = solve  # type: ignore[method-assign]
    return backend


def _with_noisy_keyframes(views: list[GeometryView], seed: int = 7) -> list[GeometryView]:
    import dataclasses

    rng = np.random.default_rng(seed)
    out = []
    for v in views:
        if v.world_from_cam is not None:
            noisy = np.clip(v.rgb + rng.normal(0, 25.5, v.rgb.shape), 0, 255).astype(np.uint8)
            v = dataclasses.replace(v, rgb=noisy)
        out.append(v)
    return out


def test_a_right_noisy_pose_short_of_min_ncc_is_refined_and_accepted(
    room: SyntheticRoom,
) -> None:
    """Keyframes with habitat-like RGB noise and the PnP pose pushed 12 cm off: without
    the refinement the photometric gate rejects the pose (NCC 0.59); with it (the
    default) it is refined, accepted (0.95) and lies about a centimetre from the truth."""
    case = make_geometry_case(4, n_keyframes=4, image_size=SIZE, room=room)
    views = _with_noisy_keyframes(list(case.views))
    plain = _pushed(WeightFreeGeometry(max_hypotheses=1, photometric_refine_from=None)).infer(views)
    assert not plain.pose_valid[-1]
    assert "photometric check" in str(plain.extras["failure"])
    before = float(plain.extras["photometric_ncc"])  # type: ignore[arg-type]
    assert 0.4 <= before < 0.7
    refined = _pushed(WeightFreeGeometry(max_hypotheses=1)).infer(views)
    assert refined.pose_valid[-1]
    assert refined.extras["photometric_ncc_before_refinement"] == pytest.approx(before)
    assert float(refined.extras["photometric_ncc"]) >= 0.85  # type: ignore[arg-type]
    pos, rot = pose_error(refined.world_from_cam[-1], case.world_from_cam[-1])
    assert pos < 0.05 and rot < 1.0
    # Below the floor nothing is refined.
    high = _pushed(WeightFreeGeometry(max_hypotheses=1, photometric_refine_from=0.69)).infer(views)
    assert not high.pose_valid[-1] and "photometric_ncc_before_refinement" not in high.extras


def test_a_clean_pose_short_of_min_ncc_is_never_refined(room: SyntheticRoom) -> None:
    """On clean keyframes a low photometric score means a wrong pose: the same pushed
    pose is rejected with the default settings and not refined."""
    case = make_geometry_case(4, n_keyframes=4, image_size=SIZE, room=room)
    pred = _pushed(WeightFreeGeometry(max_hypotheses=1)).infer(list(case.views))
    assert not pred.pose_valid[-1]
    assert 0.4 <= float(pred.extras["photometric_ncc"]) < 0.7  # type: ignore[arg-type]
    assert "photometric_ncc_before_refinement" not in pred.extras
