"""Pi3Geometry against a fake that follows Pi3's output conventions exactly.

Pi3 cannot be installed from the package index, so ``FakePi3`` reproduces the
upstream interface (yyfz/Pi3 @ 9fa3ddb): ``forward(imgs)`` with
``(B, N, 3, H, W)`` in [0, 1] returns ``camera_poses (B, N, 4, 4)``
camera-to-world in an arbitrary world frame (no reference view),
``local_points (B, N, H, W, 3)`` in camera frames, ``points`` in the world and
``conf (B, N, H, W, 1)`` logits; ``decoder`` alternates frame (even) and global
(odd) blocks over ``patch_start_idx = 5`` register tokens plus patches.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from scipy.spatial.transform import Rotation  # noqa: E402

from anyimagenav.backends._torch import recover_intrinsics_from_points  # noqa: E402
from anyimagenav.backends.base import GeometryView  # noqa: E402
from anyimagenav.backends.geometry.pi3 import Pi3Config, Pi3Geometry  # noqa: E402
from anyimagenav.errors import BackendError, ConfigError, ShapeError  # noqa: E402
from anyimagenav.types import CameraIntrinsics  # noqa: E402

nn = torch.nn
F = torch.nn.functional


class FakeAttentionRope(nn.Module):
    """Pi3's FlashAttentionRope layout: qkv -> (B, heads, 3, N, d), q_norm/k_norm, fused SDPA."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.num_heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.q_norm = nn.LayerNorm(dim // heads)
        self.k_norm = nn.LayerNorm(dim // heads)
        self.proj = nn.Linear(dim, dim)
        with torch.no_grad():  # tied query/key maps: alike tokens attend to each other
            self.qkv.weight[dim : 2 * dim] = 3.0 * self.qkv.weight[:dim]
            self.qkv.weight[:dim] *= 3.0
            self.qkv.bias[dim : 2 * dim] = self.qkv.bias[:dim]

    def forward(self, x, xpos=None):
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, c // self.num_heads).transpose(1, 3)
        q, k, v = (qkv[:, :, i] for i in range(3))
        q, k = self.q_norm(q), self.k_norm(k)
        x = F.scaled_dot_product_attention(q, k, v)
        return self.proj(x.transpose(1, 2).reshape(b, n, c))


class FakeBlockRope(nn.Module):
    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = FakeAttentionRope(dim, heads)

    def forward(self, x, xpos=None):
        return x + 0.1 * self.attn(self.norm1(x), xpos=xpos)


def thumbnail(images01):
    return F.adaptive_avg_pool2d(images01.float(), 6).flatten(1)


class FakePi3(nn.Module):
    """Known cameras in Pi3's conventions; views recognised by a pixel thumbnail."""

    def __init__(self, world_from_cam, intrinsics, rgbs, depths, scales=(1.0,), dim=16):
        super().__init__()
        self.patch_size, self.patch_start_idx = 14, 5
        self.patch_embed = nn.Conv2d(3, dim, 14, 14)
        self.register_token = nn.Parameter(torch.randn(1, 1, 5, dim))
        self.decoder = nn.ModuleList(FakeBlockRope(dim, 2) for _ in range(4))
        self.register_buffer("image_mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1))
        self.register_buffer("image_std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1))
        self.gt = np.asarray(world_from_cam, dtype=np.float64)
        self.intr = list(intrinsics)
        ref = torch.stack([torch.from_numpy(r).permute(2, 0, 1).float() / 255 for r in rgbs])
        self.sig = thumbnail(ref)
        self.depths = np.asarray(depths, dtype=np.float64)
        self.scales = list(scales)
        self.calls = 0
        self.nan = False

    def forward(self, imgs):
        b, n, _, h, w = imgs.shape
        ids = torch.cdist(thumbnail(imgs[0]), self.sig).argmin(dim=1).tolist()
        x = (imgs.reshape(b * n, 3, h, w) - self.image_mean) / self.image_std
        hidden = self.patch_embed(x).flatten(2).transpose(1, 2)
        hidden = torch.cat(
            [self.register_token.repeat(b, n, 1, 1).reshape(b * n, 5, -1), hidden], 1
        )
        hw = hidden.shape[1]
        for i, blk in enumerate(self.decoder):
            if i % 2 == 0:
                hidden = hidden.reshape(b * n, hw, -1)
            else:
                hidden = hidden.reshape(b, n * hw, -1)
            hidden = blk(hidden, xpos=None)
        scale = self.scales[min(self.calls, len(self.scales) - 1)]
        rng = np.random.default_rng(200 + self.calls)
        self.calls += 1
        model_world = np.eye(4)  # arbitrary: Pi3 has no reference view
        model_world[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        model_world[:3, 3] = rng.normal(size=3)
        poses = np.zeros((b, n, 4, 4))
        local = np.zeros((b, n, h, w, 3))
        jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        for j, i in enumerate(ids):
            wfc = model_world @ self.gt[i]
            wfc[:3, 3] *= scale
            poses[:, j] = wfc  # camera-to-world
            k = self.intr[i].scaled(w, h)
            z = scale * self.depths[i] * (1.0 + 0.3 * ii / h)  # a slanted plane
            local[:, j] = np.stack([(jj - k.cx) / k.fx * z, (ii - k.cy) / k.fy * z, z], -1)
        if self.nan:
            local[0, 0, 0, 0, 2] = np.nan
        poses_t = torch.tensor(poses, dtype=torch.float32)
        local_t = torch.tensor(local, dtype=torch.float32)
        homog = torch.cat([local_t, torch.ones_like(local_t[..., :1])], -1)
        points = torch.einsum("bnij,bnhwj->bnhwi", poses_t, homog)[..., :3]
        return {
            "points": points,
            "local_points": local_t,
            "conf": torch.full((b, n, h, w, 1), 3.0),
            "camera_poses": poses_t,
        }


def make_scene(n, seed=0, size_hw=(60, 80)):
    rng = np.random.default_rng(seed)
    h, w = size_hw
    intr = [CameraIntrinsics.from_hfov(w, h, float(f)) for f in rng.uniform(60, 100, n)]
    poses, views = [], []
    for _ in range(n):
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_euler("zyx", rng.uniform(-0.6, 0.6, 3)).as_matrix()
        pose[:3, 3] = rng.uniform(-2, 2, 3)
        poses.append(pose)
        small = rng.integers(0, 256, (6, 8, 3)).astype(np.float64)
        rgb = np.kron(small, np.ones((10, 10, 1)))[:h, :w]
        views.append(
            GeometryView(rgb=np.clip(rgb + rng.integers(-8, 8, (h, w, 3)), 0, 255).astype(np.uint8))
        )
    return np.array(poses), views, intr, 1.0 + 0.25 * np.arange(n)


def fake_for(poses, views, intr, depths, **kw):
    return FakePi3(poses, intr, [v.rgb for v in views], depths, **kw)


def relative(poses):
    return np.einsum("ij,njk->nik", np.linalg.inv(poses[0]), poses)


def test_recover_intrinsics_from_points_is_exact():
    k = CameraIntrinsics(fx=50.0, fy=40.0, cx=31.0, cy=22.5, width=64, height=48)
    jj, ii = np.meshgrid(np.arange(64) + 0.5, np.arange(48) + 0.5)
    z = 2.0 + 0.01 * jj
    pts = np.stack([(jj - k.cx) / k.fx * z, (ii - k.cy) / k.fy * z, z], -1)
    np.testing.assert_allclose(recover_intrinsics_from_points(pts), k.K, atol=1e-9)
    with pytest.raises(BackendError, match="positive depth"):
        recover_intrinsics_from_points(-pts)


@pytest.mark.parametrize("n", [2, 4])
def test_round_trip_camera_to_world_reanchored(n):
    poses, views, intr, depths = make_scene(n)
    pred = Pi3Geometry(fake_for(poses, views, intr, depths), resolution=56).infer(views)
    np.testing.assert_allclose(pred.world_from_cam, relative(poses), atol=1e-5)
    np.testing.assert_allclose(pred.world_from_cam[0], np.eye(4), atol=1e-12)
    for got, want in zip(pred.intrinsics, intr):
        assert (got.width, got.height) == (80, 60)
        np.testing.assert_allclose(
            [got.fx, got.fy, got.cx, got.cy], [want.fx, want.fy, want.cx, want.cy], rtol=1e-4
        )
    assert pred.depth.shape == (n, 60, 80)
    # conf is a logit: sigmoid(3) = 0.9526.
    np.testing.assert_allclose(pred.depth_confidence, 1 / (1 + np.exp(-3.0)), rtol=1e-5)
    assert pred.extras["model_input_size"] == (56, 42)


def test_pixel_budget_sets_the_input_size():
    poses, views, intr, depths = make_scene(2, seed=1)
    pred = Pi3Geometry(fake_for(poses, views, intr, depths), max_pixels=60 * 80).infer(views)
    w, h = pred.extras["model_input_size"]
    assert w % 14 == 0 and h % 14 == 0 and w * h <= 60 * 80
    assert (w, h) == (84, 56)  # round(80 / 14) = 6, round(60 / 14) = 4 patches; 4704 <= 4800
    np.testing.assert_allclose(pred.world_from_cam, relative(poses), atol=1e-5)


def test_chunks_share_view0_and_scale():
    poses, views, intr, depths = make_scene(5, seed=2)
    fake = fake_for(poses, views, intr, depths, scales=(2.0, 0.5))
    pred = Pi3Geometry(fake, resolution=56, max_frames=3).infer(views)
    assert pred.extras["chunks"] == [[0, 1, 2], [0, 3, 4]]
    np.testing.assert_allclose(
        pred.world_from_cam[:, :3, :3], relative(poses)[:, :3, :3], atol=1e-5
    )
    np.testing.assert_allclose(
        pred.world_from_cam[:, :3, 3], 2.0 * relative(poses)[:, :3, 3], atol=1e-4
    )


def test_scores_and_hooks():
    poses, views, intr, depths = make_scene(3, seed=3)
    views = [views[0], views[1], GeometryView(rgb=views[0].rgb.copy())]
    torch.manual_seed(0)
    fake = fake_for(poses, views, intr, depths)
    pred = Pi3Geometry(fake, resolution=56).infer(views)
    assert pred.feature_scores[2] > pred.feature_scores[1]
    assert pred.attention_scores[2] > pred.attention_scores[1]
    last = fake.decoder[3]
    assert not last._forward_hooks and not last.attn.q_norm._forward_hooks


def test_nan_and_bad_input():
    poses, views, intr, depths = make_scene(2, seed=4)
    fake = fake_for(poses, views, intr, depths)
    fake.nan = True
    with pytest.raises(BackendError, match="non-finite"):
        Pi3Geometry(fake, resolution=56).infer(views)
    backend = Pi3Geometry(fake_for(poses, views, intr, depths), resolution=56)
    with pytest.raises(ShapeError):
        backend.infer([])
    with pytest.raises(ShapeError):
        backend.infer("not views")
    native = Pi3Geometry(fake_for(poses, views, intr, depths), resolution=None, max_pixels=None)
    with pytest.raises(ShapeError, match="multiple of 14"):
        native.infer(views)


def test_config_errors():
    with pytest.raises(ConfigError):
        Pi3Config(variant="pi4")
    with pytest.raises(ConfigError):
        Pi3Config(min_confidence=1.0)
    with pytest.raises(ConfigError, match="exactly one"):
        Pi3Geometry()
    with pytest.raises(ConfigError, match="decoder"):
        Pi3Geometry(nn.Linear(2, 2))


def test_passes_the_conformance_check():
    from anyimagenav.testing import check_geometry_backend, make_geometry_case

    case = make_geometry_case(1, n_keyframes=3, image_size=(112, 84))
    fake = FakePi3(case.world_from_cam, case.intrinsics, [v.rgb for v in case.views], [1.0] * 4)
    check_geometry_backend(Pi3Geometry(fake, resolution=112), metric_world=False, case=case)


# -------------------------------------------------------------- one bad view ---


class OneBadView(FakePi3):
    """FakePi3 whose point map for the views in ``bad`` is mirrored (x -> -x): fx < 0."""

    def __init__(self, *args, bad=(), **kw):
        super().__init__(*args, **kw)
        self.bad = set(bad)

    def forward(self, imgs):
        out = super().forward(imgs)
        ids = torch.cdist(thumbnail(imgs[0]), self.sig).argmin(dim=1).tolist()
        for j, i in enumerate(ids):
            if i in self.bad:
                out["local_points"][:, j, ..., 0] *= -1.0
        return out


def test_a_view_with_a_non_positive_focal_fit_is_marked_invalid_the_others_kept():
    poses, views, intr, depths = make_scene(4, seed=5)
    known = CameraIntrinsics.from_hfov(80, 60, 55.0)
    views[3] = GeometryView(rgb=views[3].rgb, intrinsics=known)  # view 3 brings its own
    fake = OneBadView(poses, intr, [v.rgb for v in views], depths, bad=(2, 3))
    pred = Pi3Geometry(fake, resolution=56).infer(views)
    np.testing.assert_array_equal(pred.pose_valid, [True, True, False, False])
    assert pred.extras["invalid_views"] == [2, 3]
    rel = relative(poses)
    np.testing.assert_allclose(pred.world_from_cam[:2], rel[:2], atol=1e-5)
    np.testing.assert_allclose(pred.world_from_cam[2:], np.tile(np.eye(4), (2, 1, 1)))
    for got, want in zip(pred.intrinsics[:2], intr[:2]):
        np.testing.assert_allclose([got.fx, got.cx], [want.fx, want.cx], rtol=1e-4)
    # Fallback intrinsics: the view's own when it has them, else view 0's.
    assert pred.intrinsics[3] == known
    np.testing.assert_allclose(pred.intrinsics[2].K, pred.intrinsics[0].K)


def test_invalid_view_survives_chunking():
    poses, views, intr, depths = make_scene(5, seed=6)
    fake = OneBadView(poses, intr, [v.rgb for v in views], depths, bad=(4,))
    pred = Pi3Geometry(fake, resolution=56, max_frames=3).infer(views)
    assert pred.extras["chunks"] == [[0, 1, 2], [0, 3, 4]]
    np.testing.assert_array_equal(pred.pose_valid, [True, True, True, True, False])
    np.testing.assert_allclose(pred.world_from_cam[:4], relative(poses)[:4], atol=1e-5)


def test_a_bad_reference_view_is_an_error():
    poses, views, intr, depths = make_scene(3, seed=7)
    fake = OneBadView(poses, intr, [v.rgb for v in views], depths, bad=(0,))
    with pytest.raises(BackendError, match="reference view 0"):
        Pi3Geometry(fake, resolution=56).infer(views)


# ------------------------------------------------------------ bfloat16 on CPU ---


class CameraHead(nn.Module):
    """Upstream's camera head ends in an SVD orthogonalisation with ``torch.det`` (lu_cpu)."""

    def __init__(self, dim=16):
        super().__init__()
        self.fc = nn.Linear(dim, 9)
        self.log = []

    def forward(self, tokens):
        m = self.fc(tokens.mean(dim=1)).reshape(-1, 3, 3)
        self.log.append((tokens.dtype, torch.is_autocast_enabled("cpu")))
        return torch.det(m)


class HeadedPi3(FakePi3):
    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.camera_head = CameraHead()
        self.trunk_autocast = []
        self.decoder[0].register_forward_hook(
            lambda *_: self.trunk_autocast.append(torch.is_autocast_enabled("cpu"))
        )

    def forward(self, imgs):
        out = super().forward(imgs)
        b, n = imgs.shape[:2]
        hidden = self.patch_embed(imgs.reshape(b * n, *imgs.shape[2:]) - 0.5).flatten(2)
        hidden = hidden.transpose(1, 2)
        # Upstream's guard, which does nothing on the CPU:
        with torch.amp.autocast(device_type="cuda", enabled=False):
            det = self.camera_head(self.decoder[0](hidden).float())
        out["camera_poses"] = out["camera_poses"] + 0.0 * det.float().sum()
        return out


def test_bfloat16_on_cpu_keeps_the_camera_head_in_float32():
    poses, views, intr, depths = make_scene(2, seed=8)
    fake = HeadedPi3(poses, intr, [v.rgb for v in views], depths)
    pred = Pi3Geometry(fake, resolution=56, dtype="bfloat16").infer(views)
    assert fake.trunk_autocast and all(fake.trunk_autocast)
    assert fake.camera_head.log == [(torch.float32, False)]
    np.testing.assert_allclose(pred.world_from_cam, relative(poses), atol=1e-5)


# ------------------------------------------------------- building from weights ---

FAKE_PI3_MODULE = '''
import torch.nn as nn

BUILT = []
WIDTHS = {"small": 8, "base": 12, "large": 32}


class CLS(nn.Module):
    """Stands in for pi3's CLS: the decoder size from the constructor, as upstream's."""

    def __init__(self, ARGS):
        super().__init__()
        BUILT.append(("CLS", SIZE))
        dim = WIDTHS[SIZE]
        self.decoder = nn.ModuleList(nn.Linear(dim, dim) for _ in range(4))
        self.patch_start_idx = 5
        self.camera_head = nn.Linear(dim, 12)
'''


def fake_module(cls, args, size):
    return FAKE_PI3_MODULE.replace("CLS", cls).replace("ARGS", args).replace("SIZE", size)


@pytest.fixture
def fake_pi3_package(tmp_path, monkeypatch):
    import sys

    pkg = tmp_path / "pkgs" / "pi3"
    (pkg / "models").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "models" / "__init__.py").write_text("")
    (pkg / "models" / "pi3.py").write_text(
        fake_module("Pi3", 'pos_type="rope100", decoder_size="large"', "decoder_size")
    )
    (pkg / "models" / "pi3x.py").write_text(
        fake_module("Pi3X", "ckpt=None, use_multimodal=True", '"large"').replace(
            "BUILT = []", "from pi3.models.pi3 import BUILT"
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path / "pkgs"))
    for name in [m for m in sys.modules if m == "pi3" or m.startswith("pi3.")]:
        monkeypatch.delitem(sys.modules, name)
    import pi3.models.pi3 as module

    yield module
    for name in [m for m in sys.modules if m == "pi3" or m.startswith("pi3.")]:
        del sys.modules[name]


def test_weights_build_the_variant_and_size_asked_for(fake_pi3_package, tmp_path):
    safetensors_torch = pytest.importorskip("safetensors.torch")
    import pi3.models.pi3x as pi3x

    small = fake_pi3_package.Pi3(decoder_size="small")
    small_path = tmp_path / "small.safetensors"
    safetensors_torch.save_file(small.state_dict(), str(small_path))
    x_path = tmp_path / "pi3x.safetensors"
    safetensors_torch.save_file(pi3x.Pi3X(use_multimodal=False).state_dict(), str(x_path))
    fake_pi3_package.BUILT.clear()
    backend = Pi3Geometry(weights_path=small_path, model_options={"decoder_size": "small"})
    assert fake_pi3_package.BUILT == [("Pi3", "small")]  # nothing larger was built first
    torch.testing.assert_close(backend.model.decoder[0].weight, small.decoder[0].weight)
    Pi3Geometry(weights_path=x_path, variant="pi3x", model_options={"use_multimodal": False})
    assert fake_pi3_package.BUILT[-1] == ("Pi3X", "large")
    with pytest.raises(BackendError, match=r"variant='pi3'.*needs variant / model_options"):
        Pi3Geometry(weights_path=small_path)
    with pytest.raises(ConfigError, match="model_options"):
        Pi3Geometry(weights_path=small_path, model_options={"decoder_size": "small", "depth": 2})


# ------------------------------------------- the real upstream class, if present ---


@pytest.mark.slow
def test_real_pi3_float32_and_cpu_bfloat16():
    """Upstream Pi3 (random weights): poses as upstream's, and bf16 on CPU runs.

    Upstream alone fails under CPU bf16 autocast (``"lu_cpu" not implemented
    for 'BFloat16'`` in the camera head); through the adapter the heads run in
    float32. Random weights give point maps with no pinhole fit, so the
    intrinsics fit is replaced by a fixed K here.
    """
    pi3_models = pytest.importorskip("pi3.models.pi3")
    torch.manual_seed(0)
    net = pi3_models.Pi3().eval()

    class FixedK(Pi3Geometry):
        def _intrinsics(self, local, conf):
            return np.array([[30.0, 0.0, 21.0], [0.0, 30.0, 14.0], [0.0, 0.0, 1.0]])

    rng = np.random.default_rng(0)
    views = [GeometryView(rgb=rng.integers(0, 256, (28, 42, 3)).astype(np.uint8)) for _ in "ab"]
    x = torch.stack([torch.from_numpy(v.rgb).permute(2, 0, 1).float() / 255 for v in views])
    with torch.no_grad():
        res = net(x[None])
    poses = res["camera_poses"][0].double().numpy()
    want = np.linalg.inv(poses[0]) @ poses
    pred = FixedK(net, resolution=42).infer(views)
    np.testing.assert_allclose(pred.world_from_cam, want, atol=1e-5)
    np.testing.assert_allclose(pred.depth, res["local_points"][0, ..., 2].numpy(), rtol=1e-6)
    with pytest.raises(NotImplementedError, match="lu_cpu"), torch.no_grad():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            net(x[None])
    half = FixedK(net, resolution=42, dtype="bfloat16").infer(views)
    assert np.all(np.isfinite(half.world_from_cam)) and half.pose_valid.all()
