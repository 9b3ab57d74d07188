"""Tests for the geometry core: SE(3) maths, projection, frame converters, quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from anyimagenav.errors import ConventionError, DegenerateInputError, ShapeError
from anyimagenav.geometry import (
    OPENCV_FROM_OPENGL,
    OURS_FROM_HABITAT,
    camera_yaw_pitch,
    compose,
    habitat_pose_to_ours,
    habitat_to_ours_points,
    invert_se3,
    look_at,
    make_pose,
    matrix_from_quat_wxyz,
    matrix_from_quat_xyzw,
    opencv_from_opengl_pose,
    opengl_from_opencv_pose,
    ours_pose_to_habitat,
    ours_to_habitat_points,
    pixel_rays,
    project_points,
    quat_wxyz_from_matrix,
    quat_xyzw_from_matrix,
    rot_x,
    rot_y,
    rot_z,
    transform_points,
    unproject_depth,
    unproject_pixels,
    wrap_angle,
    yaw_of,
)
from anyimagenav.types import CameraIntrinsics

F64 = NDArray[np.float64]

# --- strategies ------------------------------------------------------------------

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
unit_quat_wxyz = st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(
    lambda q: 0.1 < math.sqrt(sum(c * c for c in q))
)


@st.composite
def rotations(draw: st.DrawFn) -> F64:
    return matrix_from_quat_wxyz(np.array(draw(unit_quat_wxyz)))


@st.composite
def poses(draw: st.DrawFn) -> F64:
    return make_pose(draw(rotations()), np.array(draw(st.tuples(finite, finite, finite))))


# --- SE(3) -------------------------------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(a=poses(), b=poses(), c=poses())
def test_se3_inverse_and_compose_round_trips(a: F64, b: F64, c: F64) -> None:
    np.testing.assert_allclose(compose(a, invert_se3(a)), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(compose(invert_se3(a), a), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(invert_se3(invert_se3(a)), a, atol=1e-9)
    np.testing.assert_allclose(compose(compose(a, b), c), compose(a, compose(b, c)), atol=1e-6)
    np.testing.assert_allclose(compose(a, b, c), a @ b @ c, atol=1e-6)
    # (a b)^-1 = b^-1 a^-1
    np.testing.assert_allclose(
        invert_se3(compose(a, b)), compose(invert_se3(b), invert_se3(a)), atol=1e-6
    )
    pts = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]])
    np.testing.assert_allclose(
        transform_points(compose(a, b), pts),
        transform_points(a, transform_points(b, pts)),
        atol=1e-6,
    )
    np.testing.assert_allclose(
        transform_points(invert_se3(a), transform_points(a, pts)), pts, atol=1e-6
    )


def test_se3_hand_worked() -> None:
    world_from_cam = make_pose(rot_z(math.pi / 2), [1.0, 2.0, 3.0])
    # Camera-frame x maps to world y under Rz(90), then shifts.
    np.testing.assert_allclose(
        transform_points(world_from_cam, [[1.0, 0.0, 0.0]]), [[1.0, 3.0, 3.0]], atol=1e-15
    )
    cam_from_world = invert_se3(world_from_cam)
    np.testing.assert_allclose(cam_from_world[:3, 3], [-2.0, 1.0, -3.0], atol=1e-15)
    np.testing.assert_allclose(rot_x(math.pi / 2) @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(rot_y(math.pi / 2) @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(rot_z(math.pi / 2) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_se3_bad_input() -> None:
    with pytest.raises(ShapeError, match="pose"):
        invert_se3(np.eye(3))
    with pytest.raises(DegenerateInputError, match="pose"):
        invert_se3(np.full((4, 4), np.nan))
    with pytest.raises(ConventionError, match="pose"):
        invert_se3(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_se3_bad_bottom_row_and_shapes() -> None:
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(ConventionError, match="bottom row"):
        invert_se3(bad)
    with pytest.raises(ConventionError, match="rotation"):
        make_pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ConventionError, match="rotation"):
        make_pose(np.ones((3, 3)), np.zeros(3))
    with pytest.raises(ShapeError, match="translation"):
        make_pose(np.eye(3), np.zeros(4))
    with pytest.raises(DegenerateInputError, match="translation"):
        make_pose(np.eye(3), [0.0, np.nan, 0.0])
    with pytest.raises(ShapeError, match=r"poses\[1\]"):
        compose(np.eye(4), np.eye(3))
    with pytest.raises(DegenerateInputError, match="at least one"):
        compose()
    with pytest.raises(ShapeError, match="points_b"):
        transform_points(np.eye(4), np.zeros((2, 4)))
    with pytest.raises(ShapeError, match="a_from_b"):
        transform_points(np.eye(3), np.zeros((2, 3)))


# --- projection -------------------------------------------------------------------------


def test_pixel_centre_convention() -> None:
    k = CameraIntrinsics.from_hfov(4, 2, 90.0)  # fx = fy = 2, cx = 2, cy = 1
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((2.0, 2.0, 2.0, 1.0))
    uv, front = project_points(np.array([[0.0, 0.0, 1.0], [1.0, -0.5, 2.0]]), k)
    np.testing.assert_allclose(uv, [[2.0, 1.0], [3.0, 0.5]])  # optical axis -> (cx, cy)
    assert front.all()
    rays = pixel_rays(k)
    # Pixel (row 0, col 0) has its centre at (u, v) = (0.5, 0.5).
    np.testing.assert_allclose(rays[0, 0], [(0.5 - 2.0) / 2.0, (0.5 - 1.0) / 2.0, 1.0])
    np.testing.assert_allclose(rays[1, 3], [(3.5 - 2.0) / 2.0, (1.5 - 1.0) / 2.0, 1.0])
    depth = np.full((2, 4), 3.0, dtype=np.float32)
    depth[0, 1] = 0.0  # invalid pixel
    pts, pix = unproject_depth(depth, k)
    assert pts.shape == (7, 3)
    assert [0, 1] not in pix.tolist()
    idx = pix.tolist().index([1, 3])
    np.testing.assert_allclose(pts[idx], 3.0 * rays[1, 3])
    world_from_cam = make_pose(rot_z(0.3), [1.0, 2.0, 3.0])
    pts_w, _ = unproject_depth(depth, k, world_from_cam)
    np.testing.assert_allclose(pts_w, transform_points(world_from_cam, pts))


@settings(max_examples=100, deadline=None)
@given(
    xy=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    z=st.floats(0.05, 50.0),
    hfov=st.floats(20.0, 150.0),
    size=st.tuples(st.integers(1, 1024), st.integers(1, 1024)),
)
def test_project_unproject_round_trip(
    xy: tuple[float, float], z: float, hfov: float, size: tuple[int, int]
) -> None:
    k = CameraIntrinsics.from_hfov(size[0], size[1], hfov)
    pts = np.array([[xy[0], xy[1], z]])
    uv, front = project_points(pts, k)
    assert front.all()
    back = unproject_pixels(uv, pts[:, 2], k)
    np.testing.assert_allclose(back, pts, rtol=1e-9, atol=1e-9)
    uv2, _ = project_points(back, k)
    np.testing.assert_allclose(uv2, uv, rtol=1e-9, atol=1e-6)


def test_project_behind_camera_is_flagged_not_nan() -> None:
    k = CameraIntrinsics.from_hfov(10, 10, 90.0)
    uv, front = project_points(np.array([[1.0, 1.0, -1.0], [0.0, 0.0, 0.0]]), k)
    assert not front.any()
    assert np.all(np.isfinite(uv))


def test_projection_bad_input() -> None:
    k = CameraIntrinsics.from_hfov(10, 10, 90.0)
    with pytest.raises(ShapeError, match="points_cam"):
        project_points(np.zeros((3, 2)), k)
    with pytest.raises(DegenerateInputError, match="points_cam"):
        project_points(np.array([[0.0, np.nan, 1.0]]), k)
    with pytest.raises(ShapeError, match="depth_m"):
        unproject_pixels(np.zeros((3, 2)), np.ones(2), k)
    with pytest.raises(ShapeError, match="uv"):
        unproject_pixels(np.zeros((3, 3)), np.ones(3), k)
    with pytest.raises(ShapeError, match="depth_m"):
        unproject_depth(np.ones((5, 5), dtype=np.float32), k)
    with pytest.raises(ConventionError, match="world_from_cam"):
        unproject_depth(np.ones((10, 10), dtype=np.float32), k, np.diag([1.0, 1.0, 2.0, 1.0]))


# --- quaternions ---------------------------------------------------------------------------


def test_quaternion_hand_worked_orders() -> None:
    c = math.cos(math.pi / 4)
    # 90 degrees about +z: w = cos 45, z = sin 45.
    np.testing.assert_allclose(
        matrix_from_quat_wxyz([c, 0.0, 0.0, c]), rot_z(math.pi / 2), atol=1e-15
    )
    np.testing.assert_allclose(
        matrix_from_quat_xyzw([0.0, 0.0, c, c]), rot_z(math.pi / 2), atol=1e-15
    )
    np.testing.assert_allclose(quat_wxyz_from_matrix(rot_x(math.pi / 2)), [c, c, 0.0, 0.0])
    np.testing.assert_allclose(quat_xyzw_from_matrix(rot_x(math.pi / 2)), [c, 0.0, 0.0, c])
    # Reading wxyz as xyzw is a different rotation: the order matters.
    q = np.array([c, 0.0, 0.0, c])
    assert not np.allclose(matrix_from_quat_wxyz(q), matrix_from_quat_xyzw(q))
    # Unnormalised input is normalised.
    np.testing.assert_allclose(matrix_from_quat_wxyz([2.0, 0.0, 0.0, 0.0]), np.eye(3))


@settings(max_examples=150, deadline=None)
@given(q=unit_quat_wxyz)
def test_quaternion_round_trips(q: tuple[float, float, float, float]) -> None:
    qn = np.array(q) / np.linalg.norm(q)
    rot = matrix_from_quat_wxyz(qn)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)
    back = quat_wxyz_from_matrix(rot)
    assert back[0] >= 0
    # q and -q are the same rotation (w = 0 leaves the sign open).
    assert min(np.abs(back - qn).max(), np.abs(back + qn).max()) < 1e-9
    if qn[0] > 1e-6:
        np.testing.assert_allclose(back, qn, atol=1e-9)
    np.testing.assert_allclose(matrix_from_quat_wxyz(back), rot, atol=1e-12)
    xyzw = quat_xyzw_from_matrix(rot)
    np.testing.assert_allclose(xyzw, np.roll(back, -1), atol=1e-12)
    np.testing.assert_allclose(matrix_from_quat_xyzw(xyzw), rot, atol=1e-12)


def test_quaternion_bad_input() -> None:
    with pytest.raises(DegenerateInputError, match="zero-norm"):
        matrix_from_quat_wxyz([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="quat_wxyz"):
        matrix_from_quat_wxyz([1.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="quat_xyzw"):
        matrix_from_quat_xyzw(np.zeros(5))
    with pytest.raises(DegenerateInputError, match="quat_xyzw"):
        matrix_from_quat_xyzw([np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(ConventionError, match="rotation"):
        quat_wxyz_from_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ConventionError, match="rotation"):
        quat_xyzw_from_matrix(2.0 * np.eye(3))


# --- frame converters --------------------------------------------------------------------


def test_habitat_points_hand_worked() -> None:
    # p_ours = (x, -z, y) of Habitat's (x, y, z).
    np.testing.assert_allclose(habitat_to_ours_points([[1.0, 2.0, 3.0]]), [[1.0, -3.0, 2.0]])
    np.testing.assert_allclose(ours_to_habitat_points([[1.0, -3.0, 2.0]]), [[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(OURS_FROM_HABITAT @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])  # up is up
    assert np.linalg.det(OURS_FROM_HABITAT) == pytest.approx(1.0)  # both right-handed


def test_habitat_camera_looking_along_minus_z() -> None:
    """Habitat's identity sensor looks along -Z_hab with +Y_hab up (OpenGL camera)."""
    hab = np.eye(4)
    hab[:3, 3] = [1.0, 0.88, -2.0]  # 0.88 m above the floor
    ours = habitat_pose_to_ours(hab)
    np.testing.assert_allclose(ours[:3, 3], [1.0, 2.0, 0.88])
    # The optical axis (OpenCV +z) is Habitat's -Z, which is our +Y: yaw 90 deg, level.
    np.testing.assert_allclose(ours[:3, 2], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(ours[:3, 1], [0.0, 0.0, -1.0], atol=1e-15)  # image down = world down
    np.testing.assert_allclose(ours[:3, 0], [1.0, 0.0, 0.0], atol=1e-15)  # image right = +X
    yaw, pitch = camera_yaw_pitch(ours)
    assert yaw == pytest.approx(math.pi / 2)
    assert pitch == pytest.approx(0.0, abs=1e-15)
    # A Habitat agent turned left by 90 deg (about +Y_hab) looks along -X: yaw 180 deg.
    turned = make_pose(rot_y(math.pi / 2), hab[:3, 3])
    assert abs(yaw_of(habitat_pose_to_ours(turned))) == pytest.approx(math.pi)


@settings(max_examples=100, deadline=None)
@given(pose=poses())
def test_frame_converters_round_trip(pose: F64) -> None:
    np.testing.assert_allclose(ours_pose_to_habitat(habitat_pose_to_ours(pose)), pose, atol=1e-9)
    np.testing.assert_allclose(habitat_pose_to_ours(ours_pose_to_habitat(pose)), pose, atol=1e-9)
    np.testing.assert_allclose(
        opengl_from_opencv_pose(opencv_from_opengl_pose(pose)), pose, atol=1e-12
    )
    pts = pose[:3, :3] * 3.0
    np.testing.assert_allclose(ours_to_habitat_points(habitat_to_ours_points(pts)), pts, atol=1e-12)
    # A world point seen by the camera is the same point in both conventions.
    p_cam_cv = np.array([[0.3, -0.2, 2.0]])
    p_world = transform_points(opencv_from_opengl_pose(pose), p_cam_cv)
    p_cam_gl = p_cam_cv @ OPENCV_FROM_OPENGL.T  # the same vector in OpenGL axes
    np.testing.assert_allclose(transform_points(pose, p_cam_gl), p_world, atol=1e-9)
    # The Habitat pose, converted, sees the converted world points.
    ours = habitat_pose_to_ours(pose)
    np.testing.assert_allclose(
        transform_points(ours, p_cam_cv),
        habitat_to_ours_points(transform_points(pose, p_cam_gl)),
        atol=1e-9,
    )


def test_opencv_opengl_hand_worked() -> None:
    cv = opencv_from_opengl_pose(np.eye(4))
    # OpenGL looks along -z: the OpenCV optical axis is the OpenGL -z.
    np.testing.assert_allclose(cv[:3, 2], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(cv[:3, 1], [0.0, -1.0, 0.0])
    np.testing.assert_allclose(cv[:3, 0], [1.0, 0.0, 0.0])


def test_frame_converters_bad_input() -> None:
    with pytest.raises(ShapeError, match="habitat_world_from_cam_gl"):
        habitat_pose_to_ours(np.eye(3))
    with pytest.raises(ConventionError, match="world_from_cam"):
        ours_pose_to_habitat(np.diag([1.0, 1.0, 3.0, 1.0]))
    with pytest.raises(DegenerateInputError, match="world_from_cam_gl"):
        opencv_from_opengl_pose(np.full((4, 4), np.inf))
    with pytest.raises(ConventionError, match="world_from_cam_cv"):
        opengl_from_opencv_pose(np.diag([-1.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ShapeError, match="points_habitat"):
        habitat_to_ours_points(np.zeros(3))
    with pytest.raises(DegenerateInputError, match="points_ours"):
        ours_to_habitat_points([[np.nan, 0.0, 0.0]])


# --- look-at, yaw, pitch ------------------------------------------------------------------------


def test_look_at_hand_worked() -> None:
    pose = look_at([0.0, 0.0, 1.0], [1.0, 0.0, 1.0])
    np.testing.assert_allclose(pose[:3, 2], [1.0, 0.0, 0.0])  # forward +X
    np.testing.assert_allclose(pose[:3, 0], [0.0, -1.0, 0.0])  # right is -Y facing +X
    np.testing.assert_allclose(pose[:3, 1], [0.0, 0.0, -1.0])  # image down is world down
    np.testing.assert_allclose(pose[:3, 3], [0.0, 0.0, 1.0])
    assert camera_yaw_pitch(pose) == pytest.approx((0.0, 0.0))
    up = look_at([0.0, 0.0, 0.0], [1.0, 1.0, math.sqrt(2.0)])
    yaw, pitch = camera_yaw_pitch(up)
    assert yaw == pytest.approx(math.pi / 4)
    assert pitch == pytest.approx(math.pi / 4)  # looking up is positive


@settings(max_examples=100, deadline=None)
@given(
    eye=st.tuples(finite, finite, finite),
    yaw=st.floats(-math.pi, math.pi * 0.999),
    pitch=st.floats(-1.4, 1.4),
    dist=st.floats(0.1, 100.0),
)
def test_look_at_yaw_pitch_round_trip(
    eye: tuple[float, float, float], yaw: float, pitch: float, dist: float
) -> None:
    e = np.array(eye)
    d = np.array(
        [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)]
    )
    target = e + dist * d
    assume(np.linalg.norm(target - e) > 1e-3 * max(1.0, float(np.abs(e).max())))
    pose = look_at(e, target)
    np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-9)
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
    got_yaw, got_pitch = camera_yaw_pitch(pose)
    assert wrap_angle(got_yaw - yaw) == pytest.approx(0.0, abs=1e-5)
    assert got_pitch == pytest.approx(pitch, abs=1e-5)
    assert pose[2, 0] == pytest.approx(0.0, abs=1e-9)  # no roll: image x stays horizontal


def test_wrap_angle() -> None:
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-7 * math.pi / 2) == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(wrap_angle(np.array([0.0, 2 * math.pi])), [0.0, 0.0], atol=1e-15)


def test_look_at_and_yaw_degenerate() -> None:
    with pytest.raises(DegenerateInputError, match="coincide"):
        look_at([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(DegenerateInputError, match="parallel"):
        look_at([0.0, 0.0, 0.0], [0.0, 0.0, 5.0])
    down = make_pose(rot_x(math.pi), [0.0, 0.0, 1.0])  # optical axis straight down
    with pytest.raises(DegenerateInputError, match="vertical"):
        camera_yaw_pitch(down)
    with pytest.raises(ShapeError, match="eye"):
        look_at([0.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(DegenerateInputError, match="target"):
        look_at([0.0, 0.0, 0.0], [np.nan, 0.0, 0.0])
    with pytest.raises(ConventionError, match="world_from_cam"):
        yaw_of(np.diag([1.0, 1.0, -1.0, 1.0]))
