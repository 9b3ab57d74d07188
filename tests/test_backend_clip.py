"""CLIPFeatures on a real transformers CLIP vision tower with a tiny random config."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from anyimagenav.backends.features.clip import CLIP_MEAN, CLIP_STD, CLIPFeatures  # noqa: E402
from anyimagenav.errors import ConfigError, ShapeError  # noqa: E402


def tiny_clip(seed=0):
    torch.manual_seed(seed)
    cfg = transformers.CLIPVisionConfig(
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=2,
        intermediate_size=64,
        patch_size=16,
        image_size=64,
    )
    return transformers.CLIPVisionModel(cfg).eval()


def texture(h, w, seed=0):
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (h // 8 + 1, w // 8 + 1, 3)).astype(np.float64)
    return np.kron(small, np.ones((8, 8, 1)))[:h, :w].astype(np.uint8)


def test_dense_patch_tokens_match_the_vision_tower():
    model = tiny_clip()
    rgb = texture(80, 96)
    fm = CLIPFeatures(model, resolution=None).extract(rgb)
    assert fm.features.shape == (5, 6, 32) and fm.stride_px == 16.0
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255
    x = (x - torch.tensor(CLIP_MEAN).view(1, 3, 1, 1)) / torch.tensor(CLIP_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        ref = model(pixel_values=x, interpolate_pos_encoding=True).last_hidden_state[0, 1:]
    np.testing.assert_allclose(fm.features, ref.reshape(5, 6, 32).numpy(), atol=1e-5)


def test_native_resolution_default():
    fm = CLIPFeatures(tiny_clip(), resolution=64).extract(texture(120, 160))
    # 160 -> 64 (s = 0.4): 64 x 48 px -> 3 x 4 patches of 16 px = 40 input px.
    assert fm.grid_shape == (3, 4) and fm.stride_px == pytest.approx(40.0)


def test_full_clip_model_uses_its_vision_tower(tmp_path):
    torch.manual_seed(1)
    cfg = transformers.CLIPConfig(
        vision_config=dict(
            hidden_size=32,
            num_hidden_layers=1,
            num_attention_heads=2,
            intermediate_size=64,
            patch_size=16,
            image_size=64,
        ),
        text_config=dict(
            hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=64
        ),
        projection_dim=16,
    )
    full = transformers.CLIPModel(cfg).eval()
    fm = CLIPFeatures(full, resolution=None).extract(texture(64, 64))
    assert fm.features.shape == (4, 4, 32)
    full.save_pretrained(tmp_path)
    (tmp_path / "preprocessor_config.json").write_text(
        json.dumps({"image_mean": [0.5] * 3, "image_std": [0.5] * 3})
    )
    loaded = CLIPFeatures(weights_path=tmp_path, resolution=None)
    assert loaded._mean == (0.5, 0.5, 0.5)
    assert loaded.extract(texture(64, 64)).features.shape == (4, 4, 32)


def test_conformance():
    from anyimagenav.testing import check_feature_backend

    check_feature_backend(
        CLIPFeatures(tiny_clip(), resolution=96), image_sizes=((112, 84), (100, 70))
    )


def test_errors(tmp_path):
    with pytest.raises(ConfigError, match="exactly one"):
        CLIPFeatures()
    with pytest.raises(ConfigError, match=r"config\.json"):
        CLIPFeatures(weights_path=tmp_path)
    with pytest.raises(ConfigError, match="CLIP"):
        CLIPFeatures(torch.nn.Linear(2, 2))
    with pytest.raises(ShapeError):
        CLIPFeatures(tiny_clip(), resolution=None).extract(np.zeros((8, 64, 3), np.uint8))
