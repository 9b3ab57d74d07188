"""Free-space test: which re-rendered pixels cross space the source frame never saw."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import best_view_agreement, view_agreement
from anyimagenav.geometry.visibility import FreeSpaceSource, VisibilityConfig, unobserved_rays
from anyimagenav.types import CameraIntrinsics

# A 101 x 101 source camera at the origin looking along +z (OpenCV axes), fx = 50.
K = CameraIntrinsics(fx=50.0, fy=50.0, cx=50.5, cy=50.5, width=101, height=101)
_X = (np.arange(101) + 0.5 - 50.5) / 50.0  # x / z of each pixel column
# A wall 4 m ahead; a box 1 m ahead covers the columns with |x / z| < 0.2.
DEPTH = np.where(np.abs(_X)[None, :] < 0.2, 1.0, 4.0) * np.ones((101, 1))
SOURCE = FreeSpaceSource(DEPTH, K, np.eye(4))


def _target(x_m: float) -> np.ndarray:
    pose = np.eye(4)
    pose[0, 3] = x_m  # the target camera moved sideways, same orientation
    return pose


def _ray_to(point: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, float]:
    """The z = 1 ray of the target camera at ``pose`` to a world point, and its depth."""
    p = point - pose[:3, 3]
    return p / p[2], float(p[2])


def test_wall_behind_the_box_is_unobserved_and_the_seen_wall_is_not() -> None:
    pose = _target(1.0)
    behind, z1 = _ray_to(np.array([0.0, 0.0, 4.0]), pose)  # hidden by the box from the source
    seen, z2 = _ray_to(np.array([-2.0, 0.0, 4.0]), pose)  # the source saw it (x / z = -0.5)
    box, z3 = _ray_to(np.array([0.1, 0.0, 1.0]), pose)  # the box's own face
    out = unobserved_rays(np.stack([behind, seen, box]), np.array([z1, z2, z3]), pose, [SOURCE])
    assert out.tolist() == [True, False, False]


def test_the_source_camera_itself_sees_nothing_unobserved() -> None:
    rays = np.stack([_X, np.zeros(101), np.ones(101)], axis=1)
    assert not unobserved_rays(rays, DEPTH[50], np.eye(4), [SOURCE]).any()


def test_a_second_frame_that_saw_behind_the_box_clears_it() -> None:
    pose = _target(1.0)
    behind, z1 = _ray_to(np.array([0.0, 0.0, 4.0]), pose)
    other = FreeSpaceSource(np.full((101, 101), 4.0), K, _target(1.0))  # no box in its view
    assert unobserved_rays(behind[None], np.array([z1]), pose, [SOURCE])[0]
    assert not unobserved_rays(behind[None], np.array([z1]), pose, [SOURCE, other])[0]


def test_outside_the_frame_or_invalid_depth_is_neutral() -> None:
    pose = _target(1.0)
    behind, z1 = _ray_to(np.array([0.0, 0.0, 4.0]), pose)
    blind = FreeSpaceSource(np.zeros((101, 101)), K, np.eye(4))  # no valid depth at all
    away = np.diag([-1.0, 1.0, -1.0, 1.0])  # a frame looking the other way
    assert not unobserved_rays(behind[None], np.array([z1]), pose, [blind])[0]
    assert not unobserved_rays(
        behind[None], np.array([z1]), pose, [FreeSpaceSource(DEPTH, K, away)]
    )[0]
    assert not unobserved_rays(
        behind[None], np.array([z1]), pose, [SOURCE], VisibilityConfig(fractions=())
    )[0]
    assert unobserved_rays(np.zeros((0, 3)), np.zeros(0), pose, [SOURCE]).shape == (0,)


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-2.0, 2.0),
    y=st.floats(-2.0, 2.0),
    yaw=st.floats(-np.pi, np.pi),
)
def test_invariant_to_a_common_rigid_motion(x: float, y: float, yaw: float) -> None:
    # Moving the source, the target and the rays' world together changes nothing.
    c, s = np.cos(yaw), np.sin(yaw)
    motion = np.eye(4)
    motion[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]  # about the camera's y axis
    motion[:3, 3] = [x, y, 0.0]
    pose = _target(1.0)
    pts = [np.array([0.0, 0.0, 4.0]), np.array([-2.0, 0.0, 4.0]), np.array([0.6, 0.3, 4.0])]
    rays, depth = zip(*(_ray_to(p, pose) for p in pts), strict=True)
    base = unobserved_rays(np.stack(rays), np.array(depth), pose, [SOURCE])
    moved = unobserved_rays(
        np.stack(rays),
        np.array(depth),
        motion @ pose,
        [FreeSpaceSource(DEPTH, K, motion)],
    )
    assert base.tolist() == moved.tolist() == [True, False, True]


def test_bad_input_names_the_argument() -> None:
    with pytest.raises(ShapeError, match="rays"):
        unobserved_rays(np.zeros((3, 2)), np.ones(3), np.eye(4), [SOURCE])
    with pytest.raises(ShapeError, match="depth"):
        unobserved_rays(np.zeros((3, 3)), np.ones(2), np.eye(4), [SOURCE])
    with pytest.raises(ShapeError, match="intrinsics"):
        FreeSpaceSource(np.ones((10, 12)), K, np.eye(4))
    with pytest.raises(ShapeError, match="depth_m"):
        FreeSpaceSource(np.ones(10), K, np.eye(4))  # type: ignore[arg-type]
    for bad in ({"fractions": (0.5, 1.0)}, {"rel_tol": -0.1}, {"abs_tol_m": -1.0}):
        with pytest.raises(ConfigError, match="VisibilityConfig"):
            VisibilityConfig(**bad)  # type: ignore[arg-type]


def test_view_agreement_leaves_out_what_the_frame_could_not_see() -> None:
    # The frame: a textured wall 4 m ahead with a flat grey box 1 m ahead in the middle.
    # The photo, taken 1 m to the side, shows the wall texture behind the box, which the
    # frame never saw. Re-rendered without the test, those pixels show the wall points
    # the box's edges let through; with it, they are left out as uncovered.
    rng = np.random.default_rng(3)
    tex = (np.kron(rng.random((26, 26)), np.ones((4, 4)))[:101, :101] * 255).astype(np.uint8)
    frame = np.repeat(tex[:, :, None], 3, axis=2)
    frame[:, np.abs(_X) < 0.2] = 128
    photo_pose = _target(1.0)
    # The photo: the wall's texture seen from 1 m to the side (the box moved out of
    # the way, as if the photo were taken at another time), rendered from the wall plane.
    uu = (np.arange(101) + 0.5 - 50.5) / 50.0
    cols = np.clip(np.floor(((uu * 4.0 + 1.0) / 4.0) * 50.0 + 50.5).astype(int), 0, 100)
    photo = np.repeat(tex[:, cols][:, :, None], 3, axis=2)
    on = view_agreement(frame, DEPTH, K, np.eye(4), photo, K, photo_pose, width=101)
    off = view_agreement(
        frame, DEPTH, K, np.eye(4), photo, K, photo_pose, width=101, free_space=False
    )
    assert on.coverage < off.coverage - 0.05  # the wall behind the box is left out
    local = best_view_agreement(
        frame, DEPTH, K, np.eye(4), photo, K, photo_pose, search_m=0.0, search_deg=0.0
    )
    assert local.agreement.coverage == pytest.approx(
        view_agreement(frame, DEPTH, K, np.eye(4), photo, K, photo_pose).coverage
    )
