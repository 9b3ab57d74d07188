"""Relevance map: Eq. 1-4 by hand, VLFM fusion, the forms, normalisations and the gate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.backends import FeatureMap
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.geometry import look_at
from anyimagenav.mapping import (
    GridSpec,
    OccupancyMap,
    RelevanceGate,
    RelevanceGateConfig,
    RelevanceMap,
    RelevanceMapConfig,
    best_match_relevance,
    calibrate_rays,
    column_max_depth,
    cone_mask,
    dense_relevance,
    fuse_confidence_weighted,
    gaussian_row_weights,
    mutual_nn_fraction,
    normalise_relevance,
    positional_relevance,
    project_relevance,
    row_weighted_max,
)
from anyimagenav.mapping.similarity import best_match_and_mutual_nn
from anyimagenav.types import CameraIntrinsics, Observation

POSE = look_at([0.0, 0.0, 0.88], [1.0, 0.0, 0.88])  # at the origin, looking along +X
# Cell centres on the 5 cm lattice through 0: -5.0, -4.95, ..., 5.0.
SPEC = GridSpec((-5.025, -5.025), 0.05, (201, 201))


def at(spec: GridSpec, x: float, y: float) -> tuple[int, int]:
    r, c = spec.world_to_cell([x, y]).tolist()
    return int(r), int(c)


# ---------------------------------------------------------------- Eq. 2
def test_eq2_gaussian_row_weighted_max_by_hand() -> None:
    w = gaussian_row_weights(4, 1.0)  # row centres 0.5..3.5, midpoint 2 -> offsets +-0.5, +-1.5
    np.testing.assert_allclose(w, np.exp(-np.array([1.125, 0.125, 0.125, 1.125])))
    s = np.array(
        [
            [1.0, 0.0, 0.2],
            [0.0, 0.5, 0.2],
            [0.0, 0.0, 0.2],
            [0.0, 0.0, 0.9],
        ]
    )
    out = row_weighted_max(s, 1.0)
    np.testing.assert_allclose(
        out,
        [
            math.exp(-1.125),
            0.5 * math.exp(-0.125),
            max(0.9 * math.exp(-1.125), 0.2 * math.exp(-0.125)),
        ],
    )
    # Equal raw values: the centre row's weight wins.
    assert row_weighted_max(np.array([[0.5], [0.5]]), 1.0)[0] == pytest.approx(
        0.5 * math.exp(-0.125)
    )


# ---------------------------------------------------------------- Eq. 3
def test_eq3_cone_mask_by_hand() -> None:
    hfov = math.radians(90.0)
    m = cone_mask(np.radians([0.0, 22.5, -22.5, 30.0, 45.0, 50.0]), hfov)
    np.testing.assert_allclose(m, [1.0, 0.5, 0.5, 0.25, 0.0, 0.0], atol=1e-12)


# ---------------------------------------------------------------- Eq. 4
def test_eq4_column_max_depth_and_one_near_column_truncates_that_ray() -> None:
    depth = np.full((4, 8), 3.0, dtype=np.float32)
    depth[:, 5] = 1.0  # one near column
    depth[0, 0] = np.nan  # invalid pixels are ignored
    depth[1, 1] = -2.0
    depth[:, 7] = 0.0  # a column with no valid pixel reaches nowhere
    d = column_max_depth(depth, 8)
    np.testing.assert_allclose(d, [3, 3, 3, 3, 3, 1, 3, 0])
    np.testing.assert_allclose(column_max_depth(depth, 4), [3, 3, 3, 3])  # strips of 2
    np.testing.assert_allclose(
        column_max_depth(depth, 8, max_depth_m=2.0), [2, 2, 2, 2, 2, 1, 2, 0]
    )

    k = CameraIntrinsics.from_hfov(
        8, 4, 90.0
    )  # fx = 4: column j spans tan(phi) in [(j-4)/4, (j-3)/4)
    cone = project_relevance(np.ones(8), d, k, POSE, SPEC)
    r0, r1, c0, c1 = cone.window
    full = np.zeros(SPEC.shape)
    full[r0:r1, c0:c1] = cone.values
    # Column 5 is to the image right = world -Y at yaw 0; u = 4 + 4 * lat / fwd.
    assert full[at(SPEC, 0.8, -0.3)] > 0  # u = 5.5, forward 0.8 <= 1.0
    assert full[at(SPEC, 2.0, -0.75)] == 0  # u = 5.5, forward 2.0 > 1.0: truncated
    phi = math.atan2(0.75, 2.0)
    assert full[at(SPEC, 2.0, 0.75)] == pytest.approx(cone_mask(phi, math.pi / 2))  # u = 2.5
    assert full[at(SPEC, 2.9, 0.0)] == pytest.approx(1.0)  # on the axis, m = 1
    assert full[at(SPEC, 3.1, 0.0)] == 0  # beyond the column depth
    assert full[at(SPEC, 2.0, -1.9)] == 0  # column 7: no valid depth
    assert full[at(SPEC, -1.0, 0.0)] == 0  # behind the camera
    # Exactly the column-5 rays are truncated: every visible cell's forward distance <= d[col].
    vis = np.argwhere(cone.visible) + np.array([r0, c0])
    xy = SPEC.cell_to_world(vis)
    u = 4 + 4 * (-xy[:, 1]) / xy[:, 0]
    cols = np.floor(u).astype(int)
    assert (xy[:, 0] <= d[cols] + 1e-9).all()
    assert (xy[cols == 5, 0] <= 1.0 + 1e-9).all() and (xy[cols == 4, 0] > 2.5).any()
    # Radial truncation (Eq. 4 as printed) is stricter off-axis.
    radial = project_relevance(np.ones(8), d, k, POSE, SPEC, truncation="radial")
    assert radial.visible.sum() < cone.visible.sum()


# ---------------------------------------------------------------- fusion
def test_vlfm_fusion_rule_by_hand() -> None:
    v_old = np.array([0.5, 0.2, 0.0, 0.0, 0.7])
    c_old = np.array([0.5, 0.8, 0.2, 0.0, 0.6])
    v_new = np.array([1.0, 1.0, 1.0, 0.0, 0.1])
    c_new = np.array([0.5, 0.3, 0.3, 0.0, 0.0])
    v, c = fuse_confidence_weighted(v_old, c_old, v_new, c_new, 0.35)
    # (C V + c v)/(C + c), (C^2 + c^2)/(C + c); c = 0.3 < 0.35 and < C = 0.8 is ignored.
    np.testing.assert_allclose(v, [0.75, 0.2, 0.6, 0.0, 0.7])
    np.testing.assert_allclose(c, [0.5, 0.8, 0.26, 0.0, 0.6])


def test_relevance_map_update_and_fusion_end_to_end() -> None:
    k = CameraIntrinsics.from_hfov(8, 4, 90.0)
    depth = np.full((4, 8), 3.0, dtype=np.float32)
    obs = Observation(np.zeros((4, 8, 3), np.uint8), depth, POSE, k)
    rel = RelevanceMap(
        RelevanceMapConfig(sigma_h_fraction=0.25, calibration="none"), spec=SPEC
    )  # sigma = 1 row; the paper's uncalibrated rays
    rel.update(obs, np.ones((4, 4)))
    w_max = math.exp(-0.125)
    cell = at(SPEC, 2.0, 0.0)
    assert rel.value[cell] == pytest.approx(w_max)  # m(0) * s, s = max_i w_i * 1
    assert rel.confidence[cell] == pytest.approx(1.0)  # 0.25 + 0.75 * m(0)
    assert rel.s_rel == 1.0
    np.testing.assert_allclose(rel.last_cone_on()[cell], w_max)
    rel.update(obs, np.zeros((4, 4)))
    assert rel.value[cell] == pytest.approx(w_max / 2)
    assert rel.confidence[cell] == pytest.approx(1.0)
    assert rel.s_rel == 0.0
    # Edge of the cone: confidence floored at 0.25 + 0.75 m.
    edge = at(SPEC, 1.0, 0.9)
    m = cone_mask(math.atan2(0.9, 1.0), math.pi / 2)
    rel.reset()
    rel.update(obs, np.ones((4, 4)))
    assert rel.confidence[edge] == pytest.approx(0.25 + 0.75 * float(m))
    # "ray" fusion stores s without the cone mask.
    ray = RelevanceMap(RelevanceMapConfig(fusion_value="ray", calibration="none"), spec=SPEC)
    ray.update(obs, np.ones((4, 4)))
    assert ray.value[edge] == pytest.approx(w_max)


def test_relevance_map_follows_occupancy_grid_and_explored_mask() -> None:
    k = CameraIntrinsics.from_hfov(32, 24, 90.0)
    depth = np.full((24, 32), 2.0, dtype=np.float32)
    obs = Observation(np.zeros((24, 32, 3), np.uint8), depth, POSE, k)
    occ = OccupancyMap()
    occ.update(obs)
    rel = RelevanceMap(RelevanceMapConfig(calibration="none"))
    rel.update(obs, np.ones((6, 8)), occupancy=occ)
    assert rel.spec == occ.spec
    assert (rel.value[~occ.explored] == 0).all()
    assert rel.value[occ.explored].max() > 0


# ---------------------------------------------------------------- forms and normalisation
def _fm(a: np.ndarray) -> FeatureMap:
    return FeatureMap(features=a.astype(np.float32), stride_px=14.0, image_size=(28, 28))


def test_positional_vs_best_match_and_mutual_nn() -> None:
    rng = np.random.default_rng(0)
    cur = rng.normal(size=(2, 3, 16))
    goal = np.roll(cur, 1, axis=1)  # the same patches, shifted one column
    pos = positional_relevance(_fm(cur), _fm(goal))
    best = best_match_relevance(_fm(cur), _fm(goal))
    np.testing.assert_allclose(best, 1.0, atol=1e-6)
    assert pos.max() < 0.9  # random 16-D vectors at other positions
    np.testing.assert_allclose(positional_relevance(_fm(cur), _fm(cur)), 1.0, atol=1e-6)
    assert mutual_nn_fraction(_fm(cur), _fm(goal)) == pytest.approx(1.0)
    other = rng.normal(size=(2, 3, 16))
    assert mutual_nn_fraction(_fm(cur), _fm(other)) < 1.0
    other_best, other_mnn = best_match_and_mutual_nn(_fm(cur), _fm(other))
    np.testing.assert_allclose(other_best, best_match_relevance(_fm(cur), _fm(other)))
    assert other_mnn == mutual_nn_fraction(_fm(cur), _fm(other))
    # Best-match accepts a goal grid of another size; positional does not.
    assert best_match_relevance(_fm(cur), _fm(cur[:1])).shape == (2, 3)
    with pytest.raises(ShapeError, match="goal"):
        positional_relevance(_fm(cur), _fm(cur[:1]))
    # A zero descriptor has cosine 0 with everything (no NaN).
    z = cur.copy()
    z[0, 0] = 0.0
    assert positional_relevance(_fm(z), _fm(cur))[0, 0] == 0.0


def test_normalisations_are_explicit() -> None:
    s = np.array([[0.5, -0.2], [0.3, 0.2]])
    np.testing.assert_allclose(normalise_relevance(s, "none"), s)
    np.testing.assert_allclose(normalise_relevance(s, "sum1"), [[0.5, 0.0], [0.3, 0.2]])
    soft = normalise_relevance(s, "softmax_sum1", temperature=0.1)
    assert soft.sum() == pytest.approx(1.0) and soft.argmax() == 0
    uniform = normalise_relevance(np.ones((37, 37)), "sum1")
    assert uniform.max() == pytest.approx(1 / 1369)  # theta = 0.0014 is ~2x this share
    assert (normalise_relevance(-np.ones((2, 2)), "sum1") == 0).all()
    with pytest.raises(ConfigError):
        normalise_relevance(s, "minmax")  # type: ignore[arg-type]
    d = dense_relevance(_fm(np.ones((2, 2, 3))), _fm(np.ones((2, 2, 3))), "positional", "sum1")
    np.testing.assert_allclose(d, 0.25)


def test_update_from_features_sets_gate_score() -> None:
    k = CameraIntrinsics.from_hfov(28, 28, 90.0)
    obs = Observation(np.zeros((28, 28, 3), np.uint8), np.full((28, 28), 2.0, np.float32), POSE, k)
    rng = np.random.default_rng(1)
    cur = rng.normal(size=(2, 2, 8))
    rel = RelevanceMap(spec=SPEC)
    rel.update(obs, current=_fm(cur), goal=_fm(cur))
    assert rel.last_gate_score == pytest.approx(1.0)
    assert rel.s_rel == pytest.approx(1.0, abs=1e-6)
    rel2 = RelevanceMap(
        RelevanceMapConfig(gate_score="s_rel", form="positional", calibration="none"), spec=SPEC
    )
    rel2.update(obs, current=_fm(cur), goal=_fm(-cur))
    assert rel2.s_rel == pytest.approx(-1.0, abs=1e-6) and rel2.last_gate_score == rel2.s_rel
    assert rel2.value.max() == 0.0  # negatives are clipped before projection


# ---------------------------------------------------------------- calibration
def test_goal_quantile_calibration_by_hand() -> None:
    hist = np.arange(101, dtype=float)  # median 50, 95th percentile 95
    np.testing.assert_allclose(
        calibrate_rays(np.array([10.0, 50.0, 72.5, 95.0, 120.0]), hist), [0, 0, 0.5, 1, 1]
    )
    np.testing.assert_allclose(calibrate_rays(np.array([1.0, 2.0]), np.ones(5)), [0.0, 1.0])
    # In the map: a constant scene calibrates to 0; a column that stands out reaches 1.
    k = CameraIntrinsics.from_hfov(8, 4, 90.0)
    obs = Observation(np.zeros((4, 8, 3), np.uint8), np.full((4, 8), 3.0, np.float32), POSE, k)
    rel = RelevanceMap(spec=SPEC)
    for _ in range(5):
        rel.update(obs, np.full((4, 8), 0.9))
    assert rel.value.max() == 0.0 and rel.last_raw_rays is not None
    hot = np.full((4, 8), 0.9)
    hot[:, 3] = 0.99
    rel.update(obs, hot)
    assert rel.last_rays is not None and rel.last_rays.tolist() == [0, 0, 0, 1, 0, 0, 0, 0]
    assert rel.value.max() > 0


def test_gate_fallback_table() -> None:
    assert RelevanceGateConfig.for_backend("handcrafted").fallback_theta == 0.22
    assert RelevanceGateConfig.for_backend("efficientnet-lite0", quantile=0.9).quantile == 0.9
    assert RelevanceGateConfig.for_backend("someone-elses").fallback_theta == 0.25


# ---------------------------------------------------------------- the gate
def test_quantile_gate() -> None:
    gate = RelevanceGate(RelevanceGateConfig(exclude_recent=5, min_history=20, fallback_theta=0.5))
    decisions = [gate.update(i / 100) for i in range(25)]
    assert not any(decisions)  # all below the fallback 0.5
    assert gate.threshold() == pytest.approx(np.quantile(np.arange(20) / 100, 0.95))
    assert gate.update(0.19) is True  # 0.19 > 0.1805
    assert gate.last_threshold == pytest.approx(0.1805)
    gate.reset()
    assert gate.threshold() == 0.5 and gate.history == ()
    absolute = RelevanceGate(RelevanceGateConfig(mode="absolute"))
    assert absolute.update(0.0015) and not absolute.update(0.0013)
    with pytest.raises(DegenerateInputError, match="score"):
        gate.update(float("nan"))


# ---------------------------------------------------------------- bad input
def test_bad_inputs() -> None:
    k = CameraIntrinsics.from_hfov(8, 4, 90.0)
    obs = Observation(np.zeros((4, 8, 3), np.uint8), np.full((4, 8), 3.0, np.float32), POSE, k)
    rel = RelevanceMap(spec=SPEC)
    with pytest.raises(DegenerateInputError, match="relevance"):
        rel.update(obs, np.array([[np.nan, 1.0]]))
    with pytest.raises(ShapeError, match="relevance"):
        rel.update(obs)
    with pytest.raises(ShapeError, match="relevance"):
        rel.update(obs, np.ones(3))
    with pytest.raises(ShapeError, match="observation"):
        rel.update("obs", np.ones((2, 2)))  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        RelevanceMapConfig(form="cosine")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        gaussian_row_weights(4, 0.0)
    with pytest.raises(ShapeError, match="column_depth_m"):
        project_relevance(np.ones(4), np.ones(3), k, POSE, SPEC)
    # NaN/inf/negative depth in the observation are invalid pixels (Observation zeroes them).
    bad = np.full((4, 8), 3.0, np.float32)
    bad[:, 5] = np.nan
    obs_bad = Observation(np.zeros((4, 8, 3), np.uint8), bad, POSE, k)
    cone = rel.update(obs_bad, np.ones((4, 8)))
    assert np.isfinite(cone.values).all()
    assert rel.last_column_depth is not None and rel.last_column_depth[5] == 0.0


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-math.pi, math.pi), st.floats(0.5, 4.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)
)
def test_projected_cone_stays_inside_the_fov_and_depth(
    yaw: float, depth: float, x: float, y: float
) -> None:
    k = CameraIntrinsics.from_hfov(16, 8, 79.0)
    pose = look_at([x, y, 0.88], [x + math.cos(yaw), y + math.sin(yaw), 0.88])
    cone = project_relevance(np.ones(16), np.full(16, depth), k, pose, SPEC)
    r0, _, c0, _ = cone.window
    cells = np.argwhere(cone.visible) + np.array([r0, c0])
    assert cells.shape[0] > 0
    d = SPEC.cell_to_world(cells) - [x, y]
    fwd = d[:, 0] * math.cos(yaw) + d[:, 1] * math.sin(yaw)
    lat = d[:, 0] * math.sin(yaw) - d[:, 1] * math.cos(yaw)
    assert (fwd > 0).all() and (fwd <= depth + 1e-9).all()
    assert (np.abs(np.degrees(np.arctan2(lat, fwd))) <= 79.0 / 2 + 1e-9).all()
    assert (cone.values >= 0).all() and (cone.values <= 1).all()


def test_calibration_warmup_scales_the_first_frames_confidence() -> None:
    from anyimagenav.geometry import look_at
    from anyimagenav.mapping import RelevanceMap, RelevanceMapConfig
    from anyimagenav.types import CameraIntrinsics, Observation

    intr = CameraIntrinsics.from_hfov(32, 32, 90.0)
    obs = Observation(
        rgb=np.zeros((32, 32, 3), np.uint8),
        depth_m=np.full((32, 32), 2.0, np.float32),
        world_from_cam=look_at([0.0, 0.0, 0.88], [1.0, 0.0, 0.88]),
        intrinsics=intr,
    )
    relevance = np.tile(np.linspace(0.0, 1.0, 8), (8, 1))
    confs = []
    for warmup in (1, 4):
        rel = RelevanceMap(RelevanceMapConfig(calibration_warmup=warmup))
        rel.update(obs, relevance)
        confs.append(rel.confidence.max())
    # Same frame, same cone: with a 4-frame warm-up the first frame's confidence is a quarter.
    assert confs[0] > 0
    assert confs[1] == pytest.approx(confs[0] / 4)
    with pytest.raises(ConfigError, match="calibration_warmup"):
        RelevanceMapConfig(calibration_warmup=0)
