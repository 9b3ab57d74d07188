"""Tests for anyimagenav.geometry.sim3: Sim3, umeyama, Sim3Aligner (paper Eq. 9 and orient_fix)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from anyimagenav.errors import (
    ConfigError,
    ConventionError,
    DegenerateInputError,
    ShapeError,
)
from anyimagenav.geometry import (
    Sim3,
    Sim3Aligner,
    Sim3AlignerConfig,
    Sim3Alignment,
    look_at,
    rot_x,
    rot_y,
    rot_z,
    umeyama,
)

F64 = NDArray[np.float64]


# --- helpers ----------------------------------------------------------------


def random_rotation(rng: np.random.Generator) -> F64:
    """Uniform random rotation (normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def small_rotation(rng: np.random.Generator, sigma_rad: float) -> F64:
    """Rotation about a random axis by a Gaussian angle (Rodrigues)."""
    v = rng.normal(size=3) * sigma_rad
    theta = float(np.linalg.norm(v))
    if theta == 0.0:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


def pose(rot: F64, t: F64) -> F64:
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = t
    return out


def random_sim3(rng: np.random.Generator, log10_scale: float) -> Sim3:
    return Sim3(10.0**log10_scale, random_rotation(rng), rng.normal(size=3) * 5.0)


def angle_deg(r_a: F64, r_b: F64) -> float:
    """Geodesic angle between two rotations, accurate near 0."""
    rel = r_a.T @ r_b
    s = 0.5 * np.linalg.norm([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    c = 0.5 * (np.trace(rel) - 1.0)
    return math.degrees(math.atan2(s, c))


def conditioning(points: F64) -> float:
    sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return float(sv[1] / sv[0])


def ground_camera(x: float, y: float, yaw: float, height: float = 0.88) -> F64:
    """A level OpenCV camera at (x, y, height) looking along yaw (Z-up world)."""
    return look_at([x, y, height], [x + math.cos(yaw), y + math.sin(yaw), height])


def make_problem(
    rng: np.random.Generator,
    n: int,
    world_from_model: Sim3,
    *,
    collinear: bool = False,
    coincident: bool = False,
) -> tuple[F64, F64, F64, F64]:
    """Reference poses (world), their predictions (model frame), a goal and its prediction."""
    ref = np.empty((n, 4, 4))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    origin = rng.normal(size=3)
    steps = np.sort(rng.uniform(-2.0, 2.0, size=n))
    steps[0], steps[-1] = -2.0, 2.0  # keep the line well spread
    for k in range(n):
        if coincident:
            centre = origin
        elif collinear:
            centre = origin + steps[k] * direction
        else:
            centre = rng.normal(size=3) * 2.0
        ref[k] = pose(random_rotation(rng), centre)
    goal = pose(random_rotation(rng), rng.normal(size=3) * 3.0)
    model_from_world = world_from_model.inverse()
    pred = np.stack([model_from_world.apply_pose(t) for t in ref])
    return ref, pred, goal, model_from_world.apply_pose(goal)


# --- Sim3 ---------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), log_s=st.floats(-2.0, 2.0))
def test_sim3_inverse_compose_matrix_round_trip(seed: int, log_s: float) -> None:
    rng = np.random.default_rng(seed)
    a, b = random_sim3(rng, log_s), random_sim3(rng, -log_s / 2)
    pts = rng.normal(size=(7, 3))
    ident = a.compose(a.inverse())
    assert ident.scale == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(ident.matrix, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(a.compose(b).matrix, a.matrix @ b.matrix, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(
        a.compose(b).apply_points(pts), a.apply_points(b.apply_points(pts)), atol=1e-8
    )
    back = Sim3.from_matrix(a.matrix)
    assert back.scale == pytest.approx(a.scale, rel=1e-12)
    np.testing.assert_allclose(back.rotation, a.rotation, atol=1e-12)
    np.testing.assert_allclose(back.translation, a.translation, atol=1e-12)
    np.testing.assert_allclose(
        a.inverse().apply_points(a.apply_points(pts)), pts, atol=1e-9 * max(1.0, a.scale)
    )


def test_sim3_hand_worked() -> None:
    s = Sim3(2.0, rot_z(math.pi / 2), np.array([1.0, 2.0, 3.0]))
    # Rz(90) maps x -> y: (1, 0, 0) -> 2 * (0, 1, 0) + (1, 2, 3).
    np.testing.assert_allclose(s.apply_points([[1.0, 0.0, 0.0]]), [[1.0, 4.0, 3.0]], atol=1e-15)
    np.testing.assert_allclose(
        s.matrix,
        [[0, -2, 0, 1], [2, 0, 0, 2], [0, 0, 2, 3], [0, 0, 0, 1]],
        atol=1e-15,
    )
    inv = s.inverse()
    assert inv.scale == 0.5
    np.testing.assert_allclose(inv.apply_points([[1.0, 4.0, 3.0]]), [[1.0, 0.0, 0.0]], atol=1e-15)
    # A pose keeps its rigidity: scale moves the centre only.
    cam = pose(rot_x(0.3), np.array([0.0, 1.0, 0.0]))
    out = s.apply_pose(cam)
    np.testing.assert_allclose(out[:3, 3], [-1.0, 2.0, 3.0], atol=1e-15)
    np.testing.assert_allclose(out[:3, :3], rot_z(math.pi / 2) @ rot_x(0.3), atol=1e-15)
    np.testing.assert_allclose(out[3], [0, 0, 0, 1])


def test_sim3_bad_input() -> None:
    with pytest.raises(ConventionError, match="scale"):
        Sim3(0.0, np.eye(3), np.zeros(3))
    with pytest.raises(ConventionError, match="scale"):
        Sim3(float("nan"), np.eye(3), np.zeros(3))
    with pytest.raises(ConventionError, match="rotation"):
        Sim3(1.0, 2 * np.eye(3), np.zeros(3))
    with pytest.raises(ShapeError, match="translation"):
        Sim3(1.0, np.eye(3), np.zeros(2))
    with pytest.raises(DegenerateInputError, match="translation"):
        Sim3(1.0, np.eye(3), [0.0, np.inf, 0.0])
    with pytest.raises(ConventionError, match="det"):
        Sim3.from_matrix(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ConventionError, match="scale"):
        Sim3.from_matrix(np.diag([1.0, 2.0, 3.0, 1.0]))  # anisotropic: not a similarity
    with pytest.raises(ShapeError, match="points"):
        Sim3.identity().apply_points(np.zeros((3, 2)))
    with pytest.raises(ConventionError, match="world_from_cam"):
        Sim3.identity().apply_pose(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ShapeError, match="other"):
        Sim3.identity().compose(np.eye(4))  # type: ignore[arg-type]


def test_sim3_arrays_are_read_only() -> None:
    s = Sim3.identity()
    with pytest.raises(ValueError):
        s.rotation[0, 0] = 2.0


# --- umeyama ------------------------------------------------------------------


def test_umeyama_hand_worked() -> None:
    src = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    dst = 2.0 * src @ rot_z(math.pi / 2).T + [1.0, 2.0, 3.0]
    sim = umeyama(src, dst)
    assert sim.scale == pytest.approx(2.0, abs=1e-12)
    np.testing.assert_allclose(sim.rotation, rot_z(math.pi / 2), atol=1e-12)
    np.testing.assert_allclose(sim.translation, [1.0, 2.0, 3.0], atol=1e-12)
    rigid = umeyama(src, dst, with_scale=False)
    assert rigid.scale == 1.0
    np.testing.assert_allclose(rigid.rotation, rot_z(math.pi / 2), atol=1e-12)


def test_umeyama_reflection_safe() -> None:
    # The best orthogonal map is the mirror z -> -z; Umeyama's S (Eq. 39) keeps R in SO(3).
    src = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    dst = src * [1.0, 1.0, -1.0]
    sim = umeyama(src, dst)
    assert np.linalg.det(sim.rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(sim.rotation.T @ sim.rotation, np.eye(3), atol=1e-12)
    assert np.all(np.isfinite(sim.matrix))


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    log_s=st.floats(-2.0, 2.0),
    n=st.integers(3, 500),
    spread=st.floats(0.05, 50.0),
)
def test_umeyama_recovers_random_similarity(seed: int, log_s: float, n: int, spread: float) -> None:
    rng = np.random.default_rng(seed)
    truth = random_sim3(rng, log_s)
    src = rng.normal(size=(n, 3)) * spread + rng.normal(size=3) * spread
    assume(conditioning(src) > 1e-3)  # near-collinear triples lose digits in any estimator
    dst = truth.apply_points(src)
    est = umeyama(src, dst)
    assert abs(est.scale / truth.scale - 1.0) < 1e-9
    assert np.abs(est.rotation - truth.rotation).max() < 1e-9
    # Translation error relative to the size of the destination coordinates.
    mag = float(np.abs(dst).max()) + float(np.abs(truth.translation).max())
    assert np.abs(est.translation - truth.translation).max() < 1e-9 * mag
    assert np.abs(est.apply_points(src) - dst).max() < 1e-9 * mag


@pytest.mark.parametrize(
    ("src", "dst", "message"),
    [
        (np.array([[0.0, 0, 0], [1, 0, 0]]), None, "at least 3"),
        (np.ones((5, 3)), None, "src points are coincident"),
        (np.outer(np.arange(5.0), [1, 2, 3]), None, "src points are collinear"),
        (np.eye(3), np.ones((3, 3)), "dst points are coincident"),
        (np.eye(3), np.outer([0.0, 1, 2], [1, 1, 0]), "dst points are collinear"),
        (np.array([[0.0, 0, 0], [1, 0, 0], [np.nan, 0, 1]]), None, "non-finite"),
    ],
)
def test_umeyama_degenerate(src: F64, dst: F64 | None, message: str) -> None:
    with pytest.raises(DegenerateInputError, match=message):
        umeyama(src, src if dst is None else dst)


def test_umeyama_rank_deficient_cross_covariance() -> None:
    # Neither set is collinear, but dst's z-spread is uncorrelated with src:
    # Sigma_xy = 2 e_x e_x^T has rank 1.
    src = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    dst = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, 1]])
    with pytest.raises(DegenerateInputError, match="rank < 2"):
        umeyama(src, dst)


def test_umeyama_bad_shapes() -> None:
    with pytest.raises(ShapeError, match="src"):
        umeyama(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ShapeError, match="dst"):
        umeyama(np.eye(3), np.zeros((4, 3)))
    with pytest.raises(ShapeError, match="src"):
        umeyama("not points", np.eye(3))


# --- Sim3Aligner: exact data ----------------------------------------------------


def goal_errors(alignment: Sim3Alignment, goal_pred: F64, goal: F64) -> tuple[float, float]:
    out = alignment.apply(goal_pred)
    return float(np.linalg.norm(out[:3, 3] - goal[:3, 3])), angle_deg(out[:3, :3], goal[:3, :3])


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    log_s=st.floats(-2.0, 2.0),
    n=st.integers(3, 60),
    layout=st.sampled_from(["general", "collinear"]),
    known_scale=st.booleans(),
)
def test_aligner_recovers_goal_exactly(
    seed: int, log_s: float, n: int, layout: str, known_scale: bool
) -> None:
    rng = np.random.default_rng(seed)
    world_from_model = random_sim3(rng, log_s)
    ref, pred, goal, goal_pred = make_problem(
        rng, n, world_from_model, collinear=layout == "collinear"
    )
    if layout == "general":
        assume(conditioning(ref[:, :3, 3]) > 0.05)
    alignment = Sim3Aligner().align(
        pred, ref, scale=world_from_model.scale if known_scale else None
    )
    pos_err, rot_err = goal_errors(alignment, goal_pred, goal)
    assert pos_err < 1e-6
    assert rot_err < 1e-6
    assert alignment.collinear == (layout == "collinear")
    assert not alignment.ill_conditioned
    assert alignment.scale_estimated == (not known_scale)
    assert alignment.residuals_m.shape == (n,)
    assert alignment.rotation_residuals_deg.shape == (n,)
    assert alignment.residuals_m.max() < 1e-7
    assert alignment.rotation_residuals_deg.max() < 1e-6
    assert alignment.scale == pytest.approx(world_from_model.scale, rel=1e-9)
    assert alignment.predicted_goal_error_m(alignment.apply(goal_pred)) < 1e-6
    assert alignment.predicted_goal_error_m(goal_pred=goal_pred) == pytest.approx(
        alignment.predicted_goal_error_m(alignment.apply(goal_pred))
    )
    if layout == "collinear":
        assert alignment.conditioning < 1e-9
        assert any("collinear" in r for r in alignment.reasons)
    else:
        # Non-collinear exact data: Umeyama alone is already exact, R_or = I.
        np.testing.assert_allclose(alignment.orientation_correction, np.eye(3), atol=1e-8)
        np.testing.assert_allclose(
            alignment.umeyama.matrix, alignment.transform.matrix, rtol=1e-8, atol=1e-8
        )


def test_aligner_robot_driving_straight() -> None:
    """A level camera driving straight along +x: collinear centres, identical yaw."""
    rng = np.random.default_rng(3)
    ref = np.stack([ground_camera(0.25 * k, 1.0, 0.0) for k in range(8)])
    world_from_model = Sim3(0.37, random_rotation(rng), np.array([3.0, -1.0, 2.0]))
    model_from_world = world_from_model.inverse()
    pred = np.stack([model_from_world.apply_pose(t) for t in ref])
    goal = ground_camera(3.0, 2.5, 2.0)
    alignment = Sim3Aligner().align(pred, ref)
    pos_err, rot_err = goal_errors(alignment, model_from_world.apply_pose(goal), goal)
    assert alignment.collinear
    assert pos_err < 1e-9
    assert rot_err < 1e-7
    # Without the orientation correction, positions alone cannot fix the roll about the line.
    with pytest.raises(DegenerateInputError, match="collinear"):
        Sim3Aligner(Sim3AlignerConfig(orientation_correction=False)).align(pred, ref)


def test_aligner_turning_in_place_needs_known_scale() -> None:
    """Coincident centres (the robot only turned): solvable with a known scale."""
    ref = np.stack([ground_camera(1.0, 2.0, math.radians(30 * k)) for k in range(6)])
    world_from_model = Sim3(2.5, rot_x(0.4) @ rot_z(1.0), np.array([0.5, 0.0, -1.0]))
    model_from_world = world_from_model.inverse()
    pred = np.stack([model_from_world.apply_pose(t) for t in ref])
    goal = ground_camera(2.0, 3.0, -1.0)
    alignment = Sim3Aligner().align(pred, ref, scale=2.5)
    pos_err, rot_err = goal_errors(alignment, model_from_world.apply_pose(goal), goal)
    assert pos_err < 1e-9
    assert rot_err < 1e-7
    assert alignment.spread_m == 0.0
    assert alignment.collinear  # conditioning 0 is reported as collinear
    assert any("coincident" in r for r in alignment.reasons)
    with pytest.raises(DegenerateInputError, match="reference camera centres are coincident"):
        Sim3Aligner().align(pred, ref)


def test_aligner_steps_compose_as_in_the_paper() -> None:
    """transform == R_or about Y_bar after Step 1, on noisy, non-collinear data."""
    rng = np.random.default_rng(11)
    world_from_model = random_sim3(rng, 0.3)
    ref, pred, _, _ = make_problem(rng, 10, world_from_model)
    for k in range(10):  # perturb predictions so that R_or != I
        pred[k, :3, :3] = small_rotation(rng, 0.05) @ pred[k, :3, :3]
        pred[k, :3, 3] += rng.normal(size=3) * 0.05
    alignment = Sim3Aligner().align(pred, ref)
    r_or = alignment.orientation_correction
    assert angle_deg(r_or, np.eye(3)) > 0.1
    y_bar = ref[:, :3, 3].mean(axis=0)
    np.testing.assert_allclose(alignment.reference_centroid, y_bar, atol=1e-12)
    x = pred[:, :3, 3]
    step2 = (alignment.umeyama.apply_points(x) - y_bar) @ r_or.T + y_bar  # Eq. orient_fix
    np.testing.assert_allclose(alignment.transform.apply_points(x), step2, atol=1e-12)
    # Step 1 is Umeyama on the camera centres (Eq. 9).
    direct = umeyama(x, ref[:, :3, 3])
    np.testing.assert_allclose(alignment.umeyama.matrix, direct.matrix, atol=1e-12)

    # R_or minimises the chordal cost sum ||R_ref - R_or R* R_pred||_F^2.
    def cost(r: F64) -> float:
        rr = r @ alignment.umeyama.rotation
        return float(sum(np.sum((ref[k, :3, :3] - rr @ pred[k, :3, :3]) ** 2) for k in range(10)))

    best = cost(r_or)
    for _ in range(20):
        assert cost(small_rotation(rng, 0.01) @ r_or) > best
    # Without the correction the result is Step 1 alone.
    plain = Sim3Aligner(Sim3AlignerConfig(orientation_correction=False)).align(pred, ref)
    np.testing.assert_allclose(plain.transform.matrix, direct.matrix, atol=1e-12)
    np.testing.assert_allclose(plain.orientation_correction, np.eye(3), atol=1e-15)


def test_alignment_apply_is_rigid_and_hand_worked() -> None:
    # Model frame = world scaled by 1/2 (s = 2), rotated by Rz(90), shifted by (1, 0, 0).
    world_from_model = Sim3(2.0, rot_z(math.pi / 2), np.array([1.0, 0.0, 0.0]))
    model_from_world = world_from_model.inverse()
    ref = np.stack(
        [pose(np.eye(3), c) for c in np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [0, 0, 2]])]
    )
    pred = np.stack([model_from_world.apply_pose(t) for t in ref])
    alignment = Sim3Aligner().align(pred, ref)
    goal_pred = pose(rot_y(0.5), np.array([1.0, 1.0, 0.0]))
    out = alignment.apply(goal_pred)
    # (1, 1, 0) -> 2 * Rz(90) (1, 1, 0) + (1, 0, 0) = (-2 + 1, 2, 0).
    np.testing.assert_allclose(out[:3, 3], [-1.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[:3, :3], rot_z(math.pi / 2) @ rot_y(0.5), atol=1e-12)
    np.testing.assert_allclose(out[:3, :3].T @ out[:3, :3], np.eye(3), atol=1e-12)
    # Centroid (0.5, 0.5, 0.5): squared distances 0.75 + 3 * 2.75 = 9 over 4 frames.
    assert alignment.spread_m == pytest.approx(1.5, abs=1e-12)


# --- Sim3Aligner: noise ---------------------------------------------------------


def noisy_problem(
    seed: int, noise: float, n: int = 8, collinear: bool = False
) -> tuple[Sim3Alignment, float, F64]:
    """Alignment, goal error and true goal for predictions with ``noise`` m and ``noise`` rad noise."""
    rng = np.random.default_rng(seed)
    world_from_model = random_sim3(rng, rng.uniform(-1.0, 1.0))
    ref, pred, goal, goal_pred = make_problem(rng, n, world_from_model, collinear=collinear)
    unit = 1.0 / world_from_model.scale  # model units per metre
    # Common random numbers across noise levels: the same directions, scaled.
    dirs = np.random.default_rng(seed + 1).normal(size=(n + 1, 6))
    for k in range(n + 1):
        target = pred[k] if k < n else goal_pred
        target[:3, :3] = small_rotation(np.random.default_rng([seed, k]), noise) @ target[:3, :3]
        target[:3, 3] += dirs[k, :3] * noise * unit
    alignment = Sim3Aligner().align(pred, ref)
    out = alignment.apply(goal_pred)
    return alignment, float(np.linalg.norm(out[:3, 3] - goal[:3, 3])), goal


@pytest.mark.parametrize("collinear", [False, True])
def test_aligner_degrades_gracefully(collinear: bool) -> None:
    levels = [0.0, 0.0025, 0.005, 0.01, 0.02, 0.04, 0.08]
    medians = []
    for noise in levels:
        errors = [noisy_problem(seed, noise, collinear=collinear)[1] for seed in range(40)]
        assert all(math.isfinite(e) for e in errors)
        medians.append(float(np.median(errors)))
    assert medians[0] < 1e-9
    for lo, hi in itertools.pairwise(medians[1:]):
        # Noise doubles per level: the error grows, roughly linearly, never explodes.
        assert 1.2 < hi / lo < 3.5
    # Roughly linear in the noise overall (first-order behaviour).
    assert medians[-1] / medians[1] < 64.0
    # Sub-metre errors for centimetre-level noise on a ~4 m scene.
    assert medians[levels.index(0.01)] < 0.2


def test_predicted_goal_error_tracks_actual_error() -> None:
    actual, predicted = [], []
    for seed in range(60):
        alignment, err, goal = noisy_problem(seed, 0.02)
        actual.append(err)
        predicted.append(alignment.predicted_goal_error_m(goal))
    a, p = np.array(actual), np.array(predicted)
    assert np.all(np.isfinite(p)) and np.all(p > 0)
    ranks = np.corrcoef(np.argsort(np.argsort(a)), np.argsort(np.argsort(p)))[0, 1]
    assert ranks > 0.4  # Spearman correlation
    ratio = np.median(a / p)
    assert 0.2 < ratio < 2.0


def test_predicted_goal_error_formula() -> None:
    """err^2 = r^2 + (r^2 + d^2 rho^2 + d^2 r^2 / L^2) / N, hand-worked."""
    alignment = Sim3Alignment(
        transform=Sim3.identity(),
        umeyama=Sim3.identity(),
        orientation_correction=np.eye(3),
        reference_centroid=np.zeros(3),
        residuals_m=np.array([0.1, 0.1, 0.1, 0.1]),
        rotation_residuals_deg=np.degrees(np.array([0.03, 0.0, 0.0, 0.0])),
        conditioning=0.5,
        spread_m=0.5,
        collinear=False,
        ill_conditioned=False,
        scale_estimated=True,
    )
    r2 = 0.04 / 3
    rho2 = 0.0009 / 3
    d2 = 4.0  # goal at (0, 2, 0)
    expected = math.sqrt(r2 + (r2 + d2 * rho2 + d2 * r2 / 0.25) / 4)
    goal = pose(np.eye(3), np.array([0.0, 2.0, 0.0]))
    assert alignment.predicted_goal_error_m(goal) == pytest.approx(expected, rel=1e-12)
    assert alignment.predicted_goal_error_m([0.0, 2.0, 0.0]) == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ShapeError, match="goal_world_from_cam"):
        alignment.predicted_goal_error_m()
    with pytest.raises(ShapeError, match="goal_pred"):
        alignment.predicted_goal_error_m(goal_pred=np.zeros(2))
    with pytest.raises(DegenerateInputError, match="goal_world_from_cam"):
        alignment.predicted_goal_error_m([0.0, np.nan, 0.0])


def test_predicted_goal_error_single_view_is_inf() -> None:
    ref = ground_camera(0.0, 0.0, 0.0)[None]
    cfg = Sim3AlignerConfig(allow_ill_conditioned=True)
    alignment = Sim3Aligner(cfg).align(ref, ref, scale=1.0)
    assert alignment.ill_conditioned
    assert alignment.predicted_goal_error_m(ground_camera(1.0, 0.0, 0.0)) == math.inf


# --- Sim3Aligner: degenerate and bad input -------------------------------------------


def _line_problem(n: int) -> tuple[F64, F64]:
    ref = np.stack([ground_camera(0.5 * k, 0.0, 0.1 * k) for k in range(n)])
    return ref, ref.copy()


def test_aligner_too_few_views() -> None:
    ref, pred = _line_problem(2)
    with pytest.raises(DegenerateInputError, match=r"ill-conditioned.*only 2 frames"):
        Sim3Aligner().align(pred, ref)
    flagged = Sim3Aligner(Sim3AlignerConfig(allow_ill_conditioned=True)).align(pred, ref)
    assert flagged.ill_conditioned
    assert any("only 2 frames" in r for r in flagged.reasons)
    assert np.all(np.isfinite(flagged.transform.matrix))
    assert np.abs(flagged.transform.matrix - np.eye(4)).max() < 1e-12
    with pytest.raises(DegenerateInputError, match="at least 2 frames to estimate the scale"):
        Sim3Aligner(Sim3AlignerConfig(allow_ill_conditioned=True)).align(pred[:1], ref[:1])
    with pytest.raises(DegenerateInputError, match="no frames"):
        Sim3Aligner().align(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)))
    with pytest.raises(DegenerateInputError, match="at least 3 frames without orientation"):
        Sim3Aligner(
            Sim3AlignerConfig(orientation_correction=False, allow_ill_conditioned=True)
        ).align(pred, ref)


def test_aligner_coincident_predictions() -> None:
    ref = np.stack([ground_camera(float(k), 0.5 * k * k, 0.0) for k in range(4)])
    pred = ref.copy()
    pred[:, :3, 3] = [1.0, 2.0, 3.0]
    with pytest.raises(DegenerateInputError, match="predicted camera centres are coincident"):
        Sim3Aligner().align(pred, ref)


def test_aligner_small_spread_is_ill_conditioned() -> None:
    ref = np.stack([ground_camera(0.003 * k, 0.002 * k * k, 0.3 * k) for k in range(5)])
    with pytest.raises(DegenerateInputError, match="min_spread_m"):
        Sim3Aligner().align(ref, ref)
    flagged = Sim3Aligner(Sim3AlignerConfig(allow_ill_conditioned=True)).align(ref, ref)
    assert flagged.ill_conditioned
    # With a known scale a tiny spread is fine.
    assert not Sim3Aligner().align(ref, ref, scale=1.0).ill_conditioned


def test_aligner_near_collinear_without_correction() -> None:
    ref = np.stack([ground_camera(float(k), 0.001 * k * k, 0.0) for k in range(5)])
    cfg = Sim3AlignerConfig(orientation_correction=False)
    with pytest.raises(DegenerateInputError, match=r"ill-conditioned.*collinear"):
        Sim3Aligner(cfg).align(ref, ref)
    cfg_ok = Sim3AlignerConfig(orientation_correction=False, allow_ill_conditioned=True)
    assert Sim3Aligner(cfg_ok).align(ref, ref).ill_conditioned
    # With the correction the same input is a normal, flagged-collinear case.
    result = Sim3Aligner().align(ref, ref)
    assert result.collinear and not result.ill_conditioned


def test_aligner_inconsistent_orientations() -> None:
    # Relative rotations I, Rx(pi), Ry(pi), Rz(pi) sum to zero: no mean rotation.
    ref = np.stack(
        [pose(r, c) for r, c in zip([np.eye(3)] * 4, np.eye(4)[:, :3] + [[0, 0, 0]] * 4)]
    )
    pred = ref.copy()
    for k, r in enumerate([np.eye(3), rot_x(math.pi), rot_y(math.pi), rot_z(math.pi)]):
        pred[k, :3, :3] = r.T
    with pytest.raises(DegenerateInputError, match="orientations are inconsistent"):
        Sim3Aligner().align(pred, ref)


def test_aligner_non_finite_and_non_rigid() -> None:
    ref, pred = _line_problem(4)
    bad = pred.copy()
    bad[1, 0, 3] = np.nan
    with pytest.raises(DegenerateInputError, match=r"pred_world_from_cam.*non-finite"):
        Sim3Aligner().align(bad, ref)
    bad = ref.copy()
    bad[2, 1, 3] = np.inf
    with pytest.raises(DegenerateInputError, match=r"ref_world_from_cam.*non-finite"):
        Sim3Aligner().align(pred, bad)
    bad = pred.copy()
    bad[0, :3, :3] *= 1.1  # scaled rotation block
    with pytest.raises(ConventionError, match="pred_world_from_cam"):
        Sim3Aligner().align(bad, ref)
    bad = ref.copy()
    bad[0, :3, :3] = np.diag([1.0, 1.0, -1.0])  # reflection
    with pytest.raises(ConventionError, match=r"ref_world_from_cam.*det"):
        Sim3Aligner().align(pred, bad)
    with pytest.raises(ShapeError, match="ref_world_from_cam"):
        Sim3Aligner().align(pred, ref[:3])
    with pytest.raises(ShapeError, match="pred_world_from_cam"):
        Sim3Aligner().align(pred[:, :3, :], ref)
    for bad_scale in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(DegenerateInputError, match="scale"):
            Sim3Aligner().align(pred, ref, scale=bad_scale)
    with pytest.raises(ShapeError, match="scale"):
        Sim3Aligner().align(pred, ref, scale="2")  # type: ignore[arg-type]
    alignment = Sim3Aligner().align(pred, ref)
    with pytest.raises(ConventionError, match="world_from_cam"):
        alignment.apply(np.diag([1.0, 2.0, 1.0, 1.0]))
    with pytest.raises(ShapeError, match="world_from_cam"):
        alignment.apply(np.eye(3))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"min_views": 0}, "min_views"),
        ({"min_views": 2.5}, "min_views"),
        ({"collinear_ratio": 1.0}, "collinear_ratio"),
        ({"collinear_ratio": -0.1}, "collinear_ratio"),
        ({"min_spread_m": -1.0}, "min_spread_m"),
        ({"min_spread_m": float("nan")}, "min_spread_m"),
        ({"rotation_atol": 0.0}, "rotation_atol"),
    ],
)
def test_aligner_config_validation(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        Sim3AlignerConfig(**kwargs)  # type: ignore[arg-type]


def test_aligner_rejects_wrong_config_type() -> None:
    with pytest.raises(ConfigError, match="Sim3AlignerConfig"):
        Sim3Aligner({"min_views": 3})  # type: ignore[arg-type]


def test_aligner_continuous_across_the_collinear_threshold() -> None:
    """Bending a straight path a little must not change the goal error abruptly."""
    rng = np.random.default_rng(5)
    world_from_model = random_sim3(rng, 0.5)
    model_from_world = world_from_model.inverse()
    goal = ground_camera(2.0, 1.5, 1.0)
    noise = [(small_rotation(rng, 0.02), rng.normal(size=3) * 0.02) for _ in range(9)]
    errors = []
    for bend in [0.0, 1e-12, 1e-6, 1e-3, 0.02, 0.05, 0.1]:
        ref = np.stack([ground_camera(0.3 * k, bend * k * k, 0.05 * k) for k in range(8)])
        pred = np.stack([model_from_world.apply_pose(t) for t in np.concatenate([ref, [goal]])])
        for k, (dr, dt) in enumerate(noise):
            pred[k, :3, :3] = dr @ pred[k, :3, :3]
            pred[k, :3, 3] += dt / world_from_model.scale
        alignment = Sim3Aligner().align(pred[:8], ref)
        errors.append(float(np.linalg.norm(alignment.apply(pred[8])[:3, 3] - goal[:3, 3])))
    assert max(errors) / min(errors) < 1.5


def test_aligner_accepts_float32_model_poses() -> None:
    """Model output in float32 is orthonormal to ~1e-7 only; the result is still rigid."""
    rng = np.random.default_rng(8)
    world_from_model = random_sim3(rng, 0.0)
    ref, pred, goal, goal_pred = make_problem(rng, 6, world_from_model)
    pred32 = pred.astype(np.float32).astype(np.float64)
    goal32 = goal_pred.astype(np.float32).astype(np.float64)
    alignment = Sim3Aligner().align(pred32, ref)
    out = alignment.apply(goal32)
    np.testing.assert_allclose(out[:3, :3].T @ out[:3, :3], np.eye(3), atol=1e-12)
    pos_err, rot_err = goal_errors(alignment, goal32, goal)
    assert pos_err < 1e-5
    assert rot_err < 1e-3
    with pytest.raises(ConventionError, match="world_from_cam"):
        alignment.apply(goal_pred @ np.diag([1.001, 1.0, 1.0, 1.0]))
