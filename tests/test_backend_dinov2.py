"""DINOv2Features on real transformers DINOv2 models with tiny random configs (CPU, offline)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from anyimagenav.backends.features.dinov2 import DINOv2Config, DINOv2Features  # noqa: E402
from anyimagenav.errors import (  # noqa: E402
    BackendError,
    ConfigError,
    MissingDependencyError,
    ShapeError,
)

TINY = dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64)


def tiny_dinov2(seed=0, registers=0):
    torch.manual_seed(seed)
    if registers:
        cfg = transformers.Dinov2WithRegistersConfig(
            patch_size=14, image_size=56, num_register_tokens=registers, **TINY
        )
        return transformers.Dinov2WithRegistersModel(cfg).eval()
    return transformers.Dinov2Model(
        transformers.Dinov2Config(patch_size=14, image_size=56, **TINY)
    ).eval()


def texture(h, w, seed=0):
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (h // 7 + 1, w // 7 + 1, 3)).astype(np.float64)
    return np.kron(small, np.ones((7, 7, 1)))[:h, :w].astype(np.uint8)


def test_dense_tokens_grid_hand_worked():
    model = tiny_dinov2()
    backend = DINOv2Features(model, resolution=None)
    rgb = texture(70, 98)
    fm = backend.extract(rgb)
    assert fm.features.shape == (5, 7, 32)  # floor(70/14) x floor(98/14)
    assert fm.stride_px == 14.0 and fm.image_size == (98, 70)
    # Exactly last_hidden_state[:, 1:] of the normalised image, reshaped row-major.
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    with torch.no_grad():
        ref = model(pixel_values=(x - mean) / std).last_hidden_state[0, 1:].reshape(5, 7, 32)
    np.testing.assert_allclose(fm.features, ref.numpy(), atol=1e-5)


def test_register_tokens_are_dropped():
    model = tiny_dinov2(registers=4)
    fm = DINOv2Features(model, resolution=None).extract(texture(56, 84))
    assert fm.features.shape == (4, 6, 32)
    x = (
        torch.from_numpy(texture(56, 84)).permute(2, 0, 1)[None].float() / 255
        - torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    ) / torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    with torch.no_grad():
        ref = model(pixel_values=x).last_hidden_state[0, 5:].reshape(4, 6, 32)
    np.testing.assert_allclose(fm.features, ref.numpy(), atol=1e-5)


def test_any_input_size_with_resolution():
    backend = DINOv2Features(tiny_dinov2(), resolution=112)
    fm = backend.extract(texture(90, 160))
    # Longer side 160 -> 112 (s = 0.7): 63 x 112 px -> 4 x 8 patches; stride 14 / 0.7 = 20 px.
    assert fm.grid_shape == (4, 8)
    assert fm.stride_px == pytest.approx(20.0)


def test_conformance():
    from anyimagenav.testing import check_feature_backend

    check_feature_backend(
        DINOv2Features(tiny_dinov2(), resolution=112), image_sizes=((112, 84), (100, 70))
    )


def test_local_directory_round_trip(tmp_path):
    model = tiny_dinov2(seed=3, registers=2)
    model.save_pretrained(tmp_path)
    loaded = DINOv2Features(weights_path=tmp_path, resolution=None)
    direct = DINOv2Features(model, resolution=None)
    rgb = texture(42, 56)
    np.testing.assert_allclose(
        loaded.extract(rgb).features, direct.extract(rgb).features, atol=1e-6
    )


def test_errors(tmp_path):
    with pytest.raises(ConfigError, match="exactly one"):
        DINOv2Features()
    with pytest.raises(ConfigError, match=r"config\.json"):
        DINOv2Features(weights_path=tmp_path)  # nothing there, and nothing is downloaded
    with pytest.raises(ConfigError, match="DINOv2"):
        DINOv2Features(torch.nn.Linear(2, 2))
    with pytest.raises(ConfigError):
        DINOv2Config(resolution=0)
    backend = DINOv2Features(tiny_dinov2(), resolution=None)
    with pytest.raises(ShapeError, match="uint8"):
        backend.extract(np.zeros((28, 28, 3), np.float64))
    with pytest.raises(ShapeError, match="at least 14"):
        backend.extract(np.zeros((10, 28, 3), np.uint8))
    bad = DINOv2Features(tiny_dinov2(), resolution=None)
    with torch.no_grad():
        bad.model.embeddings.cls_token.fill_(float("nan"))
    with pytest.raises(BackendError, match="non-finite"):
        bad.extract(texture(28, 28))


def test_missing_transformers_names_the_extra(monkeypatch, tmp_path):
    (tmp_path / "config.json").write_text("{}")
    monkeypatch.setitem(sys.modules, "transformers", None)
    with pytest.raises(MissingDependencyError, match=r"anyimagenav\[dinov2\]"):
        DINOv2Features(weights_path=tmp_path)


def test_bfloat16_autocast_returns_float32():
    fm = DINOv2Features(tiny_dinov2(), resolution=None, dtype="bfloat16").extract(texture(28, 42))
    assert fm.features.dtype == np.float32 and fm.grid_shape == (2, 3)
