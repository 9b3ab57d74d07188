"""Weight-free hand-crafted patch descriptor: layout, hand-worked cases, invariances."""

from __future__ import annotations

import numpy as np
import pytest

from anyimagenav.backends.base import FeatureBackend
from anyimagenav.backends.features.handcrafted import (
    HandcraftedFeatures,
    HandcraftedFeaturesConfig,
)
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import look_at
from anyimagenav.testing import SyntheticRoom, check_feature_backend
from anyimagenav.types import CameraIntrinsics


@pytest.fixture(scope="module")
def room() -> SyntheticRoom:
    return SyntheticRoom.generate(21, n_blocks=1)


def _view(
    room: SyntheticRoom, eye: tuple[float, float, float], target: tuple[float, ...]
) -> np.ndarray:
    rgb, _ = room.render(look_at(eye, target), CameraIntrinsics.from_hfov(256, 192, 80.0))
    return rgb


def _mutual_nn_fraction(a: np.ndarray, b: np.ndarray) -> float:
    """View-level relevance score of DESIGN.md section 3: share of mutual best matches."""
    fa, fb = a.reshape(-1, a.shape[-1]), b.reshape(-1, b.shape[-1])
    sim = fa @ fb.T
    ab, ba = sim.argmax(axis=1), sim.argmax(axis=0)
    return float(np.mean(ba[ab] == np.arange(fa.shape[0])))


def test_layout_dtype_and_norm() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (192, 256, 3), dtype=np.uint8)
    fm = HandcraftedFeatures().extract(rgb)
    cfg = HandcraftedFeaturesConfig()
    assert fm.features.shape == (12, 16, cfg.dim) == (12, 16, 56)
    assert fm.features.dtype == np.float32
    assert fm.stride_px == 16.0 and fm.image_size == (256, 192)
    np.testing.assert_allclose(np.linalg.norm(fm.features, axis=-1), 1.0, atol=1e-5)


def test_partial_patches_are_dropped() -> None:
    rgb = np.full((70, 100, 3), 128, np.uint8)
    fm = HandcraftedFeatures().extract(rgb)
    assert fm.grid_shape == (4, 6)  # floor(70/16), floor(100/16)
    assert fm.image_size == (100, 70)
    assert np.all(np.isfinite(fm.features))  # a flat image is a normal case


def test_vertical_edge_puts_orientation_mass_at_zero_degrees() -> None:
    # Intensity steps along x: gradient angle 0 deg, halfway between bin 8 (170 deg)
    # and bin 0 (10 deg) under soft assignment, so bins 0 and 8 carry it equally.
    img = np.zeros((32, 32, 3), np.uint8)
    img[:, 4:] = 200
    only_hog = HandcraftedFeatures(colour_weight=0.0, lightness_weight=0.0, blur_sigma_px=0.0)
    hog = only_hog.extract(img).features[0, 0].reshape(4, 9)  # 2x2 sub-cells x 9 bins
    cell = hog[0]  # top-left sub-cell holds the edge (Sobel responds at columns 3-4)
    assert cell[0] == pytest.approx(cell[8], rel=1e-5)
    assert cell[0] + cell[8] > 0.99 * cell.sum()
    assert np.all(hog[1] == 0)  # top-right sub-cell is flat


def test_horizontal_edge_puts_orientation_mass_in_the_90_degree_bin() -> None:
    img = np.zeros((32, 32, 3), np.uint8)
    img[8:] = 200
    only_hog = HandcraftedFeatures(colour_weight=0.0, lightness_weight=0.0, blur_sigma_px=0.0)
    cell = only_hog.extract(img).features[0, 0].reshape(4, 9)[0]
    # Angle 90 deg: position 90/20 - 0.5 = 4.0, exactly bin 4's centre.
    assert int(np.argmax(cell)) == 4
    assert cell[4] > 0.99 * cell.sum()


def test_colour_block_tells_red_from_green_and_ignores_exposure() -> None:
    only_colour = HandcraftedFeatures(gradient_weight=0.0, lightness_weight=0.0)
    red = np.zeros((16, 16, 3), np.uint8)
    red[..., 0] = 200
    red[..., 1:] = 20
    green = red[..., [1, 0, 2]]
    dim_red = (red * 0.5).astype(np.uint8)
    f_red = only_colour.extract(red).features[0, 0]
    f_green = only_colour.extract(green).features[0, 0]
    f_dim = only_colour.extract(dim_red).features[0, 0]
    assert float(f_red @ f_green) == pytest.approx(0.0, abs=1e-6)
    assert float(f_red @ f_dim) == pytest.approx(1.0, abs=1e-6)


def test_global_exposure_change_barely_moves_descriptors(room: SyntheticRoom) -> None:
    rgb = _view(room, (2.5, 2.0, 1.2), (4.5, 3.0, 1.0))
    darker = (rgb.astype(np.float32) * 0.6).round().astype(np.uint8)
    feats = HandcraftedFeatures()
    a, b = feats.extract(rgb).features, feats.extract(darker).features
    cos = np.sum(a * b, axis=-1)
    assert float(np.median(cos)) > 0.97
    assert float(cos.min()) > 0.85


def test_relevance_is_higher_near_the_same_view_than_in_another_room(
    room: SyntheticRoom,
) -> None:
    feats = HandcraftedFeatures()
    goal = feats.extract(_view(room, (2.5, 2.0, 1.2), (4.9, 2.6, 1.1))).features
    near = feats.extract(_view(room, (2.8, 1.8, 1.25), (4.9, 2.5, 1.1))).features
    away = feats.extract(_view(room, (2.5, 2.0, 1.2), (0.1, 1.0, 1.1))).features
    other_room = SyntheticRoom.generate(22, n_blocks=1)
    other = feats.extract(_view(other_room, (2.5, 2.0, 1.2), (4.9, 2.6, 1.1))).features
    s_near = _mutual_nn_fraction(goal, near)
    assert s_near > _mutual_nn_fraction(goal, away)
    assert s_near > _mutual_nn_fraction(goal, other)


def test_deterministic_and_input_untouched() -> None:
    rgb = np.random.default_rng(1).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    copy = rgb.copy()
    a = HandcraftedFeatures().extract(rgb).features
    b = HandcraftedFeatures().extract(rgb).features
    assert np.array_equal(a, b)
    assert np.array_equal(rgb, copy)


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((32, 32, 3), np.float32), "dtype uint8"),
        (np.zeros((32, 32), np.uint8), r"\(H, W, 3\)"),
        (np.zeros((32, 32, 4), np.uint8), r"\(H, W, 3\)"),
        (np.zeros((8, 64, 3), np.uint8), "at least 16x16"),
        ([[0, 0, 0]], "numpy array"),
    ],
)
def test_bad_images_raise_shape_error(image: object, match: str) -> None:
    with pytest.raises(ShapeError, match=match):
        HandcraftedFeatures().extract(image)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "options",
    [
        {"stride_px": 7},
        {"stride_px": 2},
        {"orientation_bins": 1},
        {"hog_clip": 0.0},
        {"gradient_weight": 0.0, "colour_weight": 0.0, "lightness_weight": 0.0},
        {"colour_weight": -1.0},
        {"blur_sigma_px": -1.0},
    ],
)
def test_config_validation(options: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        HandcraftedFeaturesConfig(**options)  # type: ignore[arg-type]


def test_unknown_option_is_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown option"):
        HandcraftedFeatures(strides=3)


def test_protocol_and_conformance() -> None:
    feats = HandcraftedFeatures()
    assert isinstance(feats, FeatureBackend)
    check_feature_backend(feats, image_sizes=((224, 168), (100, 70)))
    check_feature_backend(HandcraftedFeatures(stride_px=8))
