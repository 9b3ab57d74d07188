"""view_agreement: re-rendering an RGB-D frame from a hypothesised camera."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import view_agreement
from anyimagenav.geometry.transforms import make_pose
from anyimagenav.types import CameraIntrinsics

K = CameraIntrinsics.from_hfov(64, 64, 90.0)
RNG = np.random.default_rng(1)
# Smooth texture (blurred noise): a small camera motion changes it little.
_BASE = RNG.random((16, 16))
TEX = (np.kron(_BASE, np.ones((4, 4))) * 255).astype(np.uint8)
IMG = np.repeat(TEX[:, :, None], 3, axis=2)
PLANE = np.full((64, 64), 2.0, np.float32)  # a wall 2 m ahead


def test_identity_reproduces_the_frame() -> None:
    for opts in ({}, {"colour": True}, {"highpass_sigma_px": None}):
        a = view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, np.eye(4), **opts)  # type: ignore[arg-type]
        assert a.coverage == pytest.approx(1.0)
        assert a.ncc == pytest.approx(1.0, abs=1e-9)


def test_band_pass_ignores_shading_that_unrelated_rooms_share() -> None:
    # Two unrelated textures under the same top-to-bottom shading: correlated once the
    # shading is kept, not after the band-pass.
    shade = np.linspace(1.0, 0.2, 64)[:, None, None]
    other = np.repeat((np.kron(RNG.random((16, 16)), np.ones((4, 4))) * 255)[:, :, None], 3, 2)
    a = (shade * (0.5 * IMG + 64)).astype(np.uint8)
    b = (shade * (0.5 * other + 64)).astype(np.uint8)
    low = view_agreement(a, PLANE, K, np.eye(4), b, K, np.eye(4), highpass_sigma_px=None)
    band = view_agreement(a, PLANE, K, np.eye(4), b, K, np.eye(4))
    assert low.ncc > 0.6 and band.ncc < 0.3


def test_wrong_photo_and_wrong_pose_disagree() -> None:
    other = np.ascontiguousarray(IMG[::-1, ::-1])
    assert view_agreement(IMG, PLANE, K, np.eye(4), other, K, np.eye(4)).ncc < 0.5
    side = np.eye(4)
    side[0, 3] = 0.5  # 16 px at 2 m: a different part of the texture
    assert view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, side).ncc < 0.5


def test_nothing_in_view_is_a_defined_result() -> None:
    away = np.diag([-1.0, 1.0, -1.0, 1.0])  # looks backwards
    a = view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, away)
    assert (a.ncc, a.coverage) == (0.0, 0.0)
    empty = np.zeros((64, 64), np.float32)  # no valid depth
    assert view_agreement(IMG, empty, K, np.eye(4), IMG, K, np.eye(4)).coverage == 0.0


def test_other_camera_sees_the_frame_inside_its_field_of_view() -> None:
    # A narrower photo camera at twice the resolution, same pose: it sees the central
    # 32 x 32 pixels of the frame (hfov 2 atan(1/2)) magnified, fully covered.
    k_narrow = CameraIntrinsics.from_hfov(128, 128, float(np.degrees(2 * np.arctan(0.5))))
    centre = IMG[16:48, 16:48]
    photo = np.ascontiguousarray(np.kron(centre, np.ones((4, 4, 1))).astype(np.uint8))
    a = view_agreement(IMG, PLANE, K, np.eye(4), photo, k_narrow, np.eye(4))
    assert a.coverage > 0.9 and a.ncc > 0.9


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-3.0, 3.0),
    st.floats(-3.0, 3.0),
    st.floats(-np.pi, np.pi),
    st.floats(-0.1, 0.1),
)
def test_invariant_to_a_common_rigid_motion(x: float, y: float, yaw: float, dz: float) -> None:
    hyp = np.eye(4)
    hyp[:3, 3] = [0.1, -0.05, 0.2]
    c, s = np.cos(yaw), np.sin(yaw)
    move = make_pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), [x, y, dz])
    a = view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, hyp)
    b = view_agreement(IMG, PLANE, K, move, IMG, K, move @ hyp)
    assert b.coverage == pytest.approx(a.coverage, abs=0.02)
    assert b.ncc == pytest.approx(a.ncc, abs=0.02)


def test_bad_input_names_the_argument() -> None:
    with pytest.raises(ShapeError, match="frame_depth_m"):
        view_agreement(IMG, PLANE[:10], K, np.eye(4), IMG, K, np.eye(4))
    with pytest.raises(ShapeError, match="photo_rgb"):
        view_agreement(IMG, PLANE, K, np.eye(4), IMG[:, :, 0], K, np.eye(4))
    with pytest.raises(ConfigError, match="width"):
        view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, np.eye(4), width=4)


# A camera 1 m above the floor looking along world +x (x right, y down, z forward).
_LEVEL = np.eye(4)
_LEVEL[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_LEVEL[2, 3] = 1.0


def test_local_search_recovers_an_estimate_one_step_off() -> None:
    from anyimagenav.geometry import best_view_agreement

    off = _LEVEL.copy()
    off[:3, 3] += 0.1 * _LEVEL[:3, 0]  # 0.1 m to the camera's right: 3.2 px at 2 m
    plain = view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, off)
    found = best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, off, search_m=0.1, search_deg=3.0)
    assert plain.ncc < 0.8
    assert found.agreement.ncc == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(found.photo_world_from_cam, _LEVEL, atol=1e-12)
    assert found.evaluated == 27
    # Already good enough: only the hypothesis itself is rendered.
    quick = best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, _LEVEL, good_ncc=0.9)
    assert quick.evaluated == 1 and quick.agreement.ncc == pytest.approx(1.0, abs=1e-9)
    # No search: the plain agreement.
    none = best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, off, search_m=0.0, search_deg=0.0)
    assert none.evaluated == 1 and none.agreement.ncc == pytest.approx(plain.ncc)


def test_local_search_does_not_rescue_a_wrong_place() -> None:
    from anyimagenav.geometry import best_view_agreement

    far = _LEVEL.copy()
    far[:3, 3] += 0.5 * _LEVEL[:3, 0]  # 16 px at 2 m: another part of the texture
    found = best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, far, min_coverage=0.25)
    assert found.agreement.ncc < 0.5
    with pytest.raises(ConfigError, match="search_m"):
        best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, far, search_m=-0.1)


@settings(max_examples=20, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.2, 0.2))
def test_local_search_is_never_worse_than_the_hypothesis(dx: float, dy: float, dyaw: float) -> None:
    from anyimagenav.geometry import best_view_agreement

    hyp = _LEVEL.copy()
    c, s = np.cos(dyaw), np.sin(dyaw)
    hyp[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ _LEVEL[:3, :3]
    hyp[:2, 3] += [dx, dy]
    plain = view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, hyp)
    found = best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, hyp)
    assert found.agreement.ncc >= plain.ncc - 1e-12
    assert 1 <= found.evaluated <= 27
