"""view_agreement: re-rendering an RGB-D frame from a hypothesised camera."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import best_view_agreement, view_agreement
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
    # Rounding moves points lying on a pixel border into the neighbouring pixel, so
    # the two re-renders differ in a few pixels: 0.02 of coverage, 0.05 of NCC (a
    # hypothesis 0.23 m off scores ~0.2, where a pixel matters most).
    assert b.coverage == pytest.approx(a.coverage, abs=0.02)
    assert b.ncc == pytest.approx(a.ncc, abs=0.05)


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

    far = _LEVEL.copy()
    far[:3, 3] += 0.5 * _LEVEL[:3, 0]  # 16 px at 2 m: another part of the texture
    found = best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, far, min_coverage=0.25)
    assert found.agreement.ncc < 0.5
    with pytest.raises(ConfigError, match="search_m"):
        best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, far, search_m=-0.1)


@settings(max_examples=20, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.2, 0.2))
def test_local_search_is_never_worse_than_the_hypothesis(dx: float, dy: float, dyaw: float) -> None:

    hyp = _LEVEL.copy()
    c, s = np.cos(dyaw), np.sin(dyaw)
    hyp[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ _LEVEL[:3, :3]
    hyp[:2, 3] += [dx, dy]
    plain = view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, hyp)
    found = best_view_agreement(IMG, PLANE, K, _LEVEL, IMG, K, hyp)
    assert found.agreement.ncc >= plain.ncc - 1e-12
    assert 1 <= found.evaluated <= 27


def _with_picture(img: np.ndarray) -> np.ndarray:
    """``img`` with a high-contrast picture (2-px blocks) filling one 16 x 16 cell."""
    out = img.copy()
    blocks = np.random.default_rng(7).random((8, 8)) > 0.5
    picture = (np.kron(blocks, np.ones((2, 2))) * 255).astype(np.uint8)
    out[16:32, 16:32] = picture[:, :, None]
    return out


def test_worst_cell_finds_the_part_of_the_photo_the_view_lacks() -> None:
    # The same textured wall, but the photo also shows a picture the view lacks (a
    # repeat of a tiled wall texture elsewhere): the whole image still agrees, the
    # picture's cell does not.
    photo = _with_picture(IMG)
    same = view_agreement(photo, PLANE, K, np.eye(4), photo, K, np.eye(4))
    assert same.worst_cell_ncc == pytest.approx(1.0, abs=1e-9)
    lacks = view_agreement(IMG, PLANE, K, np.eye(4), photo, K, np.eye(4))
    assert lacks.ncc > 0.65
    assert lacks.worst_cell_ncc < 0.2
    # Every cell counts when the structure threshold is 0; a 1 x 1 grid is the image.
    whole = view_agreement(IMG, PLANE, K, np.eye(4), photo, K, np.eye(4), cells=1)
    assert whole.worst_cell_ncc == pytest.approx(whole.ncc, abs=1e-9)


def test_worst_cell_with_nothing_covered_is_defined() -> None:
    away = np.diag([-1.0, 1.0, -1.0, 1.0])
    a = view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, away)
    assert a.worst_cell_ncc == 0.0
    with pytest.raises(ConfigError, match="cells"):
        view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, np.eye(4), cells=0)
    with pytest.raises(ConfigError, match="cell_min_energy"):
        view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, np.eye(4), cell_min_energy=1.5)


def test_search_stops_only_where_both_scores_pass() -> None:
    photo = _with_picture(IMG)
    # Without the cell requirement the unperturbed hypothesis is good enough at once;
    # with it, no hypothesis passes and the search scores all 27.
    quick = best_view_agreement(IMG, PLANE, K, _LEVEL, photo, K, _LEVEL, good_ncc=0.6)
    assert quick.evaluated == 1
    strict = best_view_agreement(
        IMG,
        PLANE,
        K,
        _LEVEL,
        photo,
        K,
        _LEVEL,
        accept=lambda a: a.ncc >= 0.6 and a.worst_cell_ncc >= 0.5,
    )
    assert strict.evaluated == 27 and strict.agreement.worst_cell_ncc < 0.5


def test_chroma_distance_ignores_camera_colour_and_sees_other_colours() -> None:
    grey = IMG[:, :, :1].astype(np.float64)
    tint = np.where(np.arange(64)[:, None, None] < 32, [0.9, 0.9, 1.0], [1.0, 0.7, 0.4])
    view = np.clip(grey * tint, 0, 255).astype(np.uint8)  # blue-grey wall, brown floor

    def chroma(photo: np.ndarray) -> float:
        return view_agreement(view, PLANE, K, np.eye(4), photo, K, np.eye(4)).chroma_distance

    assert chroma(view) == pytest.approx(0.0, abs=1e-12)
    gains = np.clip(view * np.array([1.2, 1.0, 0.8]) * 0.9, 0, 255).astype(np.uint8)
    gamma = (255 * (view / 255.0) ** 2.2).astype(np.uint8)
    assert chroma(gains) < 0.02 and chroma(gamma) < 0.08  # measured 0.005, 0.047
    other_floor = np.where(np.arange(64)[:, None, None] < 32, [0.9, 0.9, 1.0], [0.5, 0.8, 0.9])
    assert chroma(np.clip(grey * other_floor, 0, 255).astype(np.uint8)) > 0.2  # 0.45


def test_chroma_correlation_ignores_camera_colour_and_sees_colours_elsewhere() -> None:
    grey = IMG[:, :, :1].astype(np.float64)
    # A pink left wall beside a purple right one (the photo) ...
    cols = np.arange(64)[None, :, None]
    two_walls = np.where(cols < 28, [1.0, 0.55, 0.65], [0.8, 0.7, 0.95])
    photo = np.clip(grey * two_walls, 0, 255).astype(np.uint8)

    def corr(frame: np.ndarray, target: np.ndarray = photo) -> float:
        return view_agreement(frame, PLANE, K, np.eye(4), target, K, np.eye(4)).chroma_correlation

    assert corr(photo) == pytest.approx(1.0, abs=1e-9)
    # ... seen through another camera's white balance, exposure and tone curve: alike.
    gains = np.clip(photo * np.array([1.2, 1.0, 0.8]) * 0.9, 0, 255).astype(np.uint8)
    gamma = (255 * (photo / 255.0) ** 2.2).astype(np.uint8)
    assert corr(gains) > 0.99 and corr(gamma) > 0.97
    # A frame whose walls are both purple (a look-alike corner): the colours differ.
    purple = np.clip(grey * np.array([0.8, 0.7, 0.95]), 0, 255).astype(np.uint8)
    assert abs(corr(purple)) < 0.5  # measured -0.18: uint8 rounding, no arrangement
    # The colours the other way round: anti-correlated.
    swapped = np.clip(grey * np.where(cols < 28, [0.8, 0.7, 0.95], [1.0, 0.55, 0.65]), 0, 255)
    assert corr(swapped.astype(np.uint8)) < -0.9
    # A grey photo has no colour arrangement to compare: not judged.
    assert corr(purple, IMG) == 1.0


def _strong_left_faint_right() -> np.ndarray:
    """A photo whose structure is all in its left half: the texture at full contrast
    there, at a tenth of it on the right (a bare floor or wall)."""
    grey = TEX.astype(np.float64)
    out = grey.copy()
    out[:, 32:] = 128 + 0.1 * (grey[:, 32:] - 128)
    return np.repeat(out[:, :, None], 3, axis=2).astype(np.uint8)


def test_structure_coverage_weighs_the_covered_pixels_by_what_they_show() -> None:
    photo = _strong_left_faint_right()
    full = view_agreement(photo, PLANE, K, np.eye(4), photo, K, np.eye(4))
    assert full.structure_coverage == 1.0 and full.coverage == 1.0
    # Depth only in the right half: half the area, almost none of the structure, and
    # the faint half still correlates perfectly, so the NCC alone cannot tell.
    right = PLANE.copy()
    right[:, :32] = 0.0
    faint = view_agreement(photo, right, K, np.eye(4), photo, K, np.eye(4))
    assert faint.coverage == pytest.approx(0.5)
    assert faint.ncc > 0.7  # above the arrival check's 0.65
    assert faint.structure_coverage < 0.05
    left = PLANE.copy()
    left[:, 32:] = 0.0
    strong = view_agreement(photo, left, K, np.eye(4), photo, K, np.eye(4))
    assert strong.coverage == pytest.approx(0.5) and strong.structure_coverage > 0.95
    # A flat photo has no structure to weigh by: it is the area coverage.
    flat = np.full((64, 64, 3), 90, np.uint8)
    a = view_agreement(IMG, right, K, np.eye(4), flat, K, np.eye(4))
    assert a.structure_coverage == a.coverage == pytest.approx(0.5)
    # Nothing in view: none of either.
    away = np.diag([-1.0, 1.0, -1.0, 1.0])
    assert view_agreement(photo, PLANE, K, np.eye(4), photo, K, away).structure_coverage == 0.0


# A robot camera narrower than the photo's: 53.13 deg across (tan 0.5) and 4:3, so from
# the photo's viewpoint it sees |x| <= 0.5, |y| <= 0.375 of the 90 deg photo's image
# plane: 32 x 24 of its 64 x 64 pixels.
NARROW = CameraIntrinsics.from_hfov(64, 48, 2.0 * np.degrees(np.arctan(0.5)))


def _narrow_view(photo: np.ndarray) -> np.ndarray:
    """What the narrow camera sees of a wall 2 m ahead that the 90 deg photo shows."""
    return np.ascontiguousarray(photo[20:44, 16:48].repeat(2, axis=0).repeat(2, axis=1))


def test_structure_in_view_is_what_the_frames_camera_can_see() -> None:
    flat = np.full((64, 64, 3), 90, np.uint8)
    wall = np.full((48, 64), 2.0, np.float32)
    a = view_agreement(_narrow_view(IMG), wall, NARROW, np.eye(4), flat, K, np.eye(4))
    assert a.structure_in_view == pytest.approx(32 * 24 / 64**2)  # no structure: the area
    # The textured photo: the frame holds all of what its camera can see of it, a fifth
    # of the photo's structure.
    b = view_agreement(_narrow_view(IMG), wall, NARROW, np.eye(4), IMG, K, np.eye(4))
    assert b.coverage == pytest.approx(0.1875, abs=0.02)
    assert b.structure_coverage < 0.25
    assert b.structure_coverage_in_view > 0.95 and b.ncc > 0.9
    assert 0.1 < b.structure_in_view < 0.3
    # The same camera as the photo's sees all of it; turned away, none.
    c = view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, np.eye(4))
    assert c.structure_in_view == pytest.approx(1.0)
    away = np.diag([-1.0, 1.0, -1.0, 1.0])
    d = view_agreement(IMG, PLANE, K, np.eye(4), IMG, K, away)
    assert d.structure_in_view == 0.0 and d.structure_coverage_in_view == 0.0
