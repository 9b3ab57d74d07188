"""The shared base of the neural geometry adapters: plan, crop mapping, float32 heads, options."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from anyimagenav.backends._adapter import TorchGeometryConfig  # noqa: E402
from anyimagenav.backends._multiview import (  # noqa: E402
    InputPlan,
    RawMultiView,
    _maps_to_camera,
    _resize_maps,
    finish_prediction,
)
from anyimagenav.backends._torch import float32_modules  # noqa: E402
from anyimagenav.backends.base import GeometryView  # noqa: E402
from anyimagenav.errors import BackendError, ConfigError  # noqa: E402
from anyimagenav.types import CameraIntrinsics  # noqa: E402


def test_base_modules_import_nothing_heavy():
    code = (
        "import sys\n"
        "import anyimagenav.backends._adapter, anyimagenav.backends._multiview\n"
        "import anyimagenav.backends._scores, anyimagenav.backends._torch\n"
        "print(','.join(m for m in ('torch', 'safetensors', 'depth_anything_3') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_intrinsics_through_a_crop_hand_worked():
    # Resample 60 x 100 -> 56 x 98, crop rows 21..76: a model-input K (fx 40, cx 28.5, cy 28.5).
    plan = InputPlan(resize_wh=(56, 98), crop_xy=(0, 21), crop_wh=(56, 56))
    assert plan.model_wh == (56, 56) and plan.cropped
    K = np.array([[40.0, 0.0, 28.5], [0.0, 40.0, 28.5], [0.0, 0.0, 1.0]])
    k = plan.intrinsics_to_camera(K, (60, 100))
    np.testing.assert_allclose(
        [k.fx, k.fy, k.cx, k.cy], [40 * 60 / 56, 40 * 100 / 98, 28.5 * 60 / 56, 49.5 * 100 / 98]
    )
    plain = InputPlan(resize_wh=(56, 42))
    assert not plain.cropped and plain.model_wh == (56, 42)
    with pytest.raises(BackendError, match="non-positive"):
        plain.intrinsics_to_camera(np.diag([-1.0, 1.0, 1.0]), (80, 60))


def test_crop_mapping_without_a_crop_equals_plain_resampling():
    maps = np.random.default_rng(0).uniform(1, 2, (2, 42, 56)).astype(np.float32)
    # Force the grid-sample path with a "crop" that is the whole image.
    plan = InputPlan(resize_wh=(56, 42), crop_xy=(0, 0), crop_wh=(56, 42))
    for target in ((80, 60), (28, 21)):
        np.testing.assert_allclose(
            _maps_to_camera(torch, maps, plan, target),
            _resize_maps(torch, maps, target),
            atol=1e-5,
        )


def test_crop_mapping_puts_zeros_outside_the_window():
    plan = InputPlan(resize_wh=(4, 8), crop_xy=(0, 2), crop_wh=(4, 4))
    maps = np.arange(16, dtype=np.float32).reshape(1, 4, 4) + 1.0
    out = _maps_to_camera(torch, maps, plan, (4, 8))  # camera = resampled size: a pure paste
    np.testing.assert_array_equal(out[0, :2], 0.0)
    np.testing.assert_array_equal(out[0, 6:], 0.0)
    np.testing.assert_array_equal(out[0, 2:6], maps[0])


def test_float32_modules_turns_autocast_off_inside_only():
    head = torch.nn.Linear(4, 4)
    trunk = torch.nn.Linear(4, 4)
    seen = []
    head.register_forward_hook(
        lambda _m, inp, out: seen.append(
            (inp[0].dtype, out.dtype, torch.is_autocast_enabled("cpu"))
        )
    )
    x = torch.randn(2, 4)
    with torch.autocast("cpu", dtype=torch.bfloat16), float32_modules(torch, [head], "cpu"):
        y = trunk(x)
        assert y.dtype == torch.bfloat16
        z = head(y)
        assert torch.is_autocast_enabled("cpu")
    assert seen == [(torch.float32, torch.float32, False)] and z.dtype == torch.float32
    assert not head._forward_pre_hooks and len(head._forward_hooks) == 1  # ours removed

    class Boom(torch.nn.Module):
        def forward(self, x):
            raise RuntimeError("boom")

    boom = Boom()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        with pytest.raises(RuntimeError, match="boom"):
            with float32_modules(torch, [boom], "cpu"):
                boom(x)
        assert torch.is_autocast_enabled("cpu")  # restored after the failing head
    assert not torch.is_autocast_enabled("cpu")
    assert not boom._forward_pre_hooks and not boom._forward_hooks


def _raw(n, bad_focal=()):
    K = np.tile(np.array([[30.0, 0.0, 28.0], [0.0, 30.0, 21.0], [0.0, 0.0, 1.0]]), (n, 1, 1))
    for i in bad_focal:
        K[i, 0, 0] = -30.0
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 3] = np.arange(n)[:, None] * [1.0, 0.0, 0.0]
    return RawMultiView(world_from_cam=poses, K=K)


def test_a_view_with_unusable_intrinsics_is_invalid_for_any_adapter():
    rgb = np.zeros((42, 56, 3), np.uint8)
    known = CameraIntrinsics.from_hfov(56, 42, 70.0)
    views = [GeometryView(rgb=rgb), GeometryView(rgb=rgb), GeometryView(rgb=rgb, intrinsics=known)]
    plan = InputPlan(resize_wh=(56, 42))
    pred = finish_prediction(torch, _raw(3, bad_focal=(1, 2)), views, plan, {})
    np.testing.assert_array_equal(pred.pose_valid, [True, False, False])
    np.testing.assert_allclose(pred.world_from_cam[1:], np.tile(np.eye(4), (2, 1, 1)))
    assert pred.intrinsics[1] == pred.intrinsics[0] and pred.intrinsics[2] == known
    assert pred.extras["invalid_views"] == [1, 2]
    assert "non-positive" in str(pred.extras["invalid_reasons"][1])
    with pytest.raises(BackendError, match=r"reference view 0.*non-positive"):
        finish_prediction(torch, _raw(2, bad_focal=(0,)), views[:2], plan, {})


def test_shared_config_fields_and_checks():
    from anyimagenav.backends.geometry.da3 import DepthAnything3Config
    from anyimagenav.backends.geometry.pi3 import Pi3Config
    from anyimagenav.backends.geometry.vggt import VGGTConfig

    shared = {"device", "dtype", "resolution", "max_frames", "weights_sha256", "model_options"}
    for cls in (VGGTConfig, Pi3Config, DepthAnything3Config):
        assert issubclass(cls, TorchGeometryConfig)
        assert shared <= set(cls.__dataclass_fields__)
        with pytest.raises(ConfigError, match="dtype"):
            cls(dtype="float64")
        with pytest.raises(ConfigError, match="model_options must be a mapping"):
            cls(model_options=["embed_dim"])
        with pytest.raises(ConfigError, match="max_frames"):
            cls(max_frames=1)
    # Each adapter keeps its own defaults.
    assert (VGGTConfig().resolution, VGGTConfig().max_frames) == (518, 24)
    assert (Pi3Config().resolution, Pi3Config().max_pixels) == (None, 255_000)
    assert DepthAnything3Config().resolution == 504
    with pytest.raises(ConfigError, match="max_pixels"):
        Pi3Config(max_pixels=100)


def test_every_adapter_needs_exactly_one_model_source():
    from anyimagenav.backends.geometry.da3 import DepthAnything3Geometry
    from anyimagenav.backends.geometry.pi3 import Pi3Geometry
    from anyimagenav.backends.geometry.vggt import VGGTGeometry

    for cls in (VGGTGeometry, Pi3Geometry, DepthAnything3Geometry):
        with pytest.raises(ConfigError, match=r"exactly one of `model`.*nothing is downloaded"):
            cls()
        with pytest.raises(ConfigError, match="exactly one of"):
            cls(torch.nn.Linear(2, 2), weights_path="model.safetensors")
    with pytest.raises(ConfigError, match="allow_random_weights"):
        DepthAnything3Geometry()
