"""VGGTGeometry against a fake that follows VGGT's output conventions exactly.

VGGT cannot be installed from the package index, so ``FakeVGGT`` reproduces
the upstream interface (facebookresearch/vggt @ 44b3afb): ``forward(images)``
with ``(B, S, 3, H, W)`` in [0, 1] returns ``pose_enc (B, S, 9)`` =
``[t, qx, qy, qz, qw, fov_h, fov_w]`` of the camera-from-world ``[R | t]``,
``depth (B, S, H, W, 1)``, ``depth_conf (B, S, H, W)``; its ``aggregator``
returns ``(tokens_list, patch_start_idx=5)`` with ``(B, S, P, 2C)`` tokens and
has ``global_blocks[i].attn.{q_norm, k_norm}`` feeding a fused SDPA.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from scipy.spatial.transform import Rotation  # noqa: E402

from anyimagenav.backends.base import GeometryView  # noqa: E402
from anyimagenav.backends.geometry.vggt import (  # noqa: E402
    VGGTConfig,
    VGGTGeometry,
    decode_pose_encoding,
)
from anyimagenav.errors import BackendError, ConfigError, ShapeError  # noqa: E402
from anyimagenav.types import CameraIntrinsics  # noqa: E402

nn = torch.nn
F = torch.nn.functional


# ------------------------------------------------------------------ fake ---


class FakeAttention(nn.Module):
    """VGGT's Attention layout: qkv -> (3, B, heads, N, d), q_norm/k_norm, fused SDPA."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.num_heads, self.head_dim = heads, dim // heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.q_norm = nn.LayerNorm(self.head_dim)
        self.k_norm = nn.LayerNorm(self.head_dim)
        self.proj = nn.Linear(dim, dim)
        with torch.no_grad():  # tied query/key maps: alike tokens attend to each other
            self.qkv.weight[dim : 2 * dim] = 3.0 * self.qkv.weight[:dim]
            self.qkv.weight[:dim] *= 3.0
            self.qkv.bias[dim : 2 * dim] = self.qkv.bias[:dim]

    def forward(self, x):
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)
        q, k = self.q_norm(q), self.k_norm(k)
        x = F.scaled_dot_product_attention(q, k, v)
        return self.proj(x.transpose(1, 2).reshape(b, n, c))


class FakeBlock(nn.Module):
    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = FakeAttention(dim, heads)

    def forward(self, x, pos=None):
        return x + 0.1 * self.attn(self.norm1(x))


class FakeAggregator(nn.Module):
    def __init__(self, dim: int = 16, depth: int = 2, heads: int = 2) -> None:
        super().__init__()
        self.patch_size, self.patch_start_idx = 14, 5
        self.patch_embed = nn.Conv2d(3, dim, 14, 14)
        self.special = nn.Parameter(torch.randn(2, 5, dim))
        self.frame_blocks = nn.ModuleList(FakeBlock(dim, heads) for _ in range(depth))
        self.global_blocks = nn.ModuleList(FakeBlock(dim, heads) for _ in range(depth))
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 1, 3, 1, 1))

    def forward(self, images):
        b, s, _, h, w = images.shape
        x = ((images - self.mean) / self.std).view(b * s, 3, h, w)
        patches = self.patch_embed(x).flatten(2).transpose(1, 2)  # (BS, hw, C)
        special = torch.cat([self.special[:1], self.special[1:].expand(s - 1, -1, -1)])
        tokens = torch.cat([special.repeat(b, 1, 1), patches], dim=1)
        p, c = tokens.shape[1:]
        out = []
        for fb, gb in zip(self.frame_blocks, self.global_blocks):
            tokens = fb(tokens.view(b * s, p, c))
            frame = tokens.view(b, s, p, c)
            tokens = gb(tokens.view(b, s * p, c))
            out.append(torch.cat([frame, tokens.view(b, s, p, c)], dim=-1))
        return out, self.patch_start_idx


def thumbnail(images01):
    """(S, 3, H, W) in [0, 1] -> (S, 108) signature that survives resampling."""
    return F.adaptive_avg_pool2d(images01.float(), 6).flatten(1)


class FakeVGGT(nn.Module):
    """Outputs known cameras in VGGT's conventions, in a world frame of its own choosing.

    Views are recognised by a thumbnail of their pixels, so any subset (a
    chunk) gets the right cameras. Call ``c`` uses scale ``scales[c]`` and a
    different arbitrary world frame, as separate VGGT runs do.
    """

    def __init__(self, world_from_cam, intrinsics, rgbs, depths, scales=(1.0,)):
        super().__init__()
        self.aggregator = FakeAggregator()
        self.gt = np.asarray(world_from_cam, dtype=np.float64)
        # (fov_h, fov_w) are resolution-free: fov_w = 2 atan((W / 2) / fx).
        self.fov = np.array(
            [
                [2 * math.atan(k.height / 2 / k.fy), 2 * math.atan(k.width / 2 / k.fx)]
                for k in intrinsics
            ]
        )
        ref = torch.stack([torch.from_numpy(r).permute(2, 0, 1).float() / 255 for r in rgbs])
        self.sig = thumbnail(ref)
        self.depths = np.asarray(depths, dtype=np.float64)
        self.scales = list(scales)
        self.calls = 0
        self.nan = False

    def forward(self, images):
        if images.ndim == 4:
            images = images[None]
        b, s, _, h, w = images.shape
        self.aggregator(images)
        ids = torch.cdist(thumbnail(images[0]), self.sig).argmin(dim=1).tolist()
        scale = self.scales[min(self.calls, len(self.scales) - 1)]
        rng = np.random.default_rng(100 + self.calls)
        self.calls += 1
        model_world = np.eye(4)  # an arbitrary model world: model_world_from_world
        model_world[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        model_world[:3, 3] = rng.normal(size=3)
        enc = np.zeros((b, s, 9))
        for j, i in enumerate(ids):
            wfc = model_world @ self.gt[i]
            wfc[:3, 3] *= scale
            cfw = np.linalg.inv(wfc)  # camera-from-world [R | t]
            enc[:, j, :3] = cfw[:3, 3]
            enc[:, j, 3:7] = Rotation.from_matrix(cfw[:3, :3]).as_quat()  # x, y, z, w
            enc[:, j, 7:9] = self.fov[i]
        if self.nan:
            enc[0, -1, 0] = np.nan
        depth = torch.ones(b, s, h, w, 1)
        for j, i in enumerate(ids):
            depth[:, j] *= float(self.depths[i] * scale)
        return {
            "pose_enc": torch.tensor(enc, dtype=torch.float32),
            "depth": depth,
            "depth_conf": torch.full((b, s, h, w), 2.0),
            "world_points": torch.zeros(b, s, h, w, 3),
            "world_points_conf": torch.ones(b, s, h, w),
            "images": images,
        }


def make_scene(n: int, seed: int = 0, size_hw=(60, 80)):
    rng = np.random.default_rng(seed)
    poses, views = [], []
    h, w = size_hw
    intr = [CameraIntrinsics.from_hfov(w, h, float(f)) for f in rng.uniform(60, 100, n)]
    for _ in range(n):
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_euler("zyx", rng.uniform(-0.6, 0.6, 3)).as_matrix()
        pose[:3, 3] = rng.uniform(-2, 2, 3)
        poses.append(pose)
        small = rng.integers(0, 256, (6, 8, 3)).astype(np.float64)
        rgb = np.kron(small, np.ones((10, 10, 1)))[:h, :w]  # blocky: thumbnails stay distinct
        rgb = np.clip(rgb + rng.integers(-8, 8, (h, w, 3)), 0, 255).astype(np.uint8)
        views.append(GeometryView(rgb=rgb))
    depths = 1.0 + 0.25 * np.arange(n)
    return np.array(poses), views, intr, depths


def fake_for(poses, views, intr, depths, **kw):
    return FakeVGGT(poses, intr, [v.rgb for v in views], depths, **kw)


def relative(poses):
    inv0 = np.linalg.inv(poses[0])
    return np.einsum("ij,njk->nik", inv0, poses)


# ----------------------------------------------------------------- tests ---


def test_decode_pose_encoding_hand_worked():
    # 90 deg about z: quaternion (0, 0, sin 45, cos 45); fov_w = 90 deg at W = 100 -> fx = 50.
    s = math.sqrt(0.5)
    enc = np.array([[1.0, 2.0, 3.0, 0.0, 0.0, s, s, math.radians(60), math.radians(90)]])
    ext, K = decode_pose_encoding(enc, (50, 100))
    np.testing.assert_allclose(ext[0, :, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(ext[0, :, 3], [1, 2, 3])
    np.testing.assert_allclose(K[0, 0, 0], 50.0)
    np.testing.assert_allclose(K[0, 1, 1], 25.0 / math.tan(math.radians(30)))
    np.testing.assert_allclose(K[0, :2, 2], [50.0, 25.0])


def test_decode_matches_scipy_quaternion_convention():
    rng = np.random.default_rng(3)
    rot = Rotation.random(5, random_state=rng)
    enc = np.zeros((5, 9))
    enc[:, 3:7] = rot.as_quat() * rng.uniform(0.5, 2.0, (5, 1))  # unnormalised is fine
    enc[:, 7:] = 1.0
    ext, _ = decode_pose_encoding(enc, (28, 28))
    np.testing.assert_allclose(ext[:, :, :3], rot.as_matrix(), atol=1e-12)


@pytest.mark.parametrize("n", [2, 4])
def test_round_trip_recovers_relative_poses_and_intrinsics(n):
    poses, views, intr, depths = make_scene(n)
    fake = fake_for(poses, views, intr, depths)
    backend = VGGTGeometry(fake, resolution=56)
    pred = backend.infer(views)
    np.testing.assert_allclose(pred.world_from_cam, relative(poses), atol=1e-5)
    np.testing.assert_allclose(pred.world_from_cam[0], np.eye(4), atol=1e-12)
    for got, want in zip(pred.intrinsics, intr):
        assert (got.width, got.height) == (80, 60)
        # Upstream's principal point (W'/2, H'/2) = (28, 21) at the 56 x 42 input has pixel j
        # at u = j: (28.5, 21.5) in ours, (28.5 * 80 / 56, 21.5 * 60 / 42) on the camera.
        np.testing.assert_allclose(
            [got.fx, got.fy, got.cx, got.cy],
            [want.fx, want.fy, 28.5 * 80 / 56, 21.5 * 60 / 42],
            rtol=1e-5,
        )
    assert pred.frame == "view0"
    assert pred.depth.shape == (n, 60, 80) and pred.depth.dtype == np.float32
    np.testing.assert_allclose(pred.depth[:, 10, 10], depths, rtol=1e-5)
    assert pred.extras["model_input_size"] == (56, 42)
    assert pred.attention_scores.shape == (n,) and pred.feature_scores.shape == (n,)


def test_translation_scale_is_the_models():
    poses, views, intr, depths = make_scene(3, seed=1)
    fake = fake_for(poses, views, intr, depths, scales=(0.3,))
    pred = VGGTGeometry(fake, resolution=56).infer(views)
    rel = relative(poses)
    np.testing.assert_allclose(pred.world_from_cam[:, :3, :3], rel[:, :3, :3], atol=1e-5)
    np.testing.assert_allclose(pred.world_from_cam[:, :3, 3], 0.3 * rel[:, :3, 3], atol=1e-5)


def test_chunking_keeps_view0_and_one_scale():
    poses, views, intr, depths = make_scene(5, seed=2)
    fake = fake_for(poses, views, intr, depths, scales=(1.0, 2.5))
    pred = VGGTGeometry(fake, resolution=56, max_frames=3).infer(views)
    assert fake.calls == 2
    assert pred.extras["chunks"] == [[0, 1, 2], [0, 3, 4]]
    np.testing.assert_allclose(pred.extras["chunk_scales"], [1.0, 0.4], rtol=1e-5)
    np.testing.assert_allclose(pred.world_from_cam, relative(poses), atol=1e-5)
    np.testing.assert_allclose(pred.depth[:, 5, 5], depths, rtol=1e-5)


def test_scores_follow_robustvggt_and_hooks_are_removed():
    poses, views, intr, depths = make_scene(3, seed=4)
    same = GeometryView(rgb=views[0].rgb.copy())  # a copy of the reference view
    views = [views[0], views[1], same]
    torch.manual_seed(0)
    fake = fake_for(poses, views, intr, depths)
    backend = VGGTGeometry(fake, resolution=56)
    pred = backend.infer(views)
    # A copy of the reference is more similar to it than another image.
    assert pred.feature_scores[2] > pred.feature_scores[1]
    # mean_{i,j} cos(f_0^i, f_0^j) = |mean_i f^_0^i|^2: below 1 unless all patches agree.
    assert pred.feature_scores[2] == pytest.approx(pred.feature_scores[0], rel=0.05)
    assert pred.feature_scores[0] <= 1.0
    assert pred.attention_scores[2] > pred.attention_scores[1]
    # Per-view mean attention over patches; total mass over patches is below 1.
    n_patch = 3 * 4
    assert 0 < (pred.attention_scores * n_patch).sum() <= 1.0 + 1e-9
    attn = fake.aggregator.global_blocks[-1].attn
    assert not attn.q_norm._forward_hooks and not attn.k_norm._forward_hooks
    assert not fake.aggregator._forward_hooks


def test_attention_score_equals_brute_force_softmax():
    from anyimagenav.backends._scores import reference_attention_scores

    g = torch.Generator().manual_seed(0)
    n_views, tpv, start, heads, d = 3, 7, 2, 2, 4
    q = torch.randn(1, heads, n_views * tpv, d, generator=g)
    k = torch.randn(1, heads, n_views * tpv, d, generator=g)
    got = reference_attention_scores(
        torch, q, k, n_views=n_views, tokens_per_view=tpv, patch_start=start
    )
    logits = torch.einsum("hqd,htd->hqt", q[0, :, start:tpv], k[0]) / math.sqrt(d)
    probs = logits.softmax(-1).mean(0).mean(0)  # heads, then queries
    want = [probs[v * tpv + start : (v + 1) * tpv].mean().item() for v in range(n_views)]
    np.testing.assert_allclose(got, want, rtol=1e-5)
    # Zero queries attend uniformly: every token gets 1 / T.
    flat = reference_attention_scores(
        torch, torch.zeros_like(q), k, n_views=n_views, tokens_per_view=tpv, patch_start=start
    )
    np.testing.assert_allclose(flat, 1.0 / (n_views * tpv))


def test_deterministic():
    poses, views, intr, depths = make_scene(2, seed=5)
    fake = fake_for(poses, views, intr, depths)
    backend = VGGTGeometry(fake, resolution=56)
    a, b = backend.infer(views), backend.infer(views)
    np.testing.assert_allclose(a.world_from_cam, b.world_from_cam, atol=1e-5)
    np.testing.assert_array_equal(a.attention_scores, b.attention_scores)


def test_nan_from_model_raises_backend_error():
    poses, views, intr, depths = make_scene(2, seed=6)
    fake = fake_for(poses, views, intr, depths)
    fake.nan = True
    with pytest.raises(BackendError, match="non-finite"):
        VGGTGeometry(fake, resolution=56).infer(views)


def test_bad_input():
    poses, views, intr, depths = make_scene(2, seed=7)
    backend = VGGTGeometry(fake_for(poses, views, intr, depths), resolution=56)
    with pytest.raises(ShapeError, match="at least one"):
        backend.infer([])
    with pytest.raises(ShapeError, match="GeometryView"):
        backend.infer([views[0].rgb])
    with pytest.raises(ShapeError, match="dtype uint8"):
        GeometryView(rgb=np.zeros((28, 28, 3), np.float32))
    native = VGGTGeometry(fake_for(poses, views, intr, depths), resolution=None)
    with pytest.raises(ShapeError, match="multiple of 14"):
        native.infer(views)  # 60 x 80 is not a multiple of 14


def test_config_and_construction_errors():
    with pytest.raises(ConfigError, match="multiple of 14"):
        VGGTConfig(resolution=500)
    with pytest.raises(ConfigError, match="max_frames"):
        VGGTConfig(max_frames=1)
    with pytest.raises(ConfigError, match="dtype"):
        VGGTConfig(dtype="float64")
    with pytest.raises(ConfigError, match="exactly one"):
        VGGTGeometry()
    with pytest.raises(ConfigError, match="unknown option"):
        VGGTGeometry(fake_for(*make_scene(1)), colour="red")
    with pytest.raises(ConfigError, match="aggregator"):
        VGGTGeometry(nn.Linear(2, 2))


def test_building_without_vggt_names_the_extra(tmp_path):
    from anyimagenav._optional import is_available
    from anyimagenav.errors import MissingDependencyError

    if is_available("vggt"):
        pytest.skip("vggt is installed")
    with pytest.raises(MissingDependencyError, match="vggt"):
        VGGTGeometry(weights_path=tmp_path / "model.safetensors")


def test_passes_the_conformance_check():
    from anyimagenav.testing import check_geometry_backend, make_geometry_case

    case = make_geometry_case(0, n_keyframes=3, image_size=(112, 84))
    depths = [1.0] * len(case.views)
    fake = FakeVGGT(case.world_from_cam, case.intrinsics, [v.rgb for v in case.views], depths)
    backend = VGGTGeometry(fake, resolution=112)
    check_geometry_backend(backend, metric_world=False, case=case)


# ------------------------------------------- pose / size plumbing (pure numpy) ---

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from anyimagenav.backends._multiview import plan_chunks  # noqa: E402
from anyimagenav.backends._torch import (  # noqa: E402
    fit_to_multiple,
    orthonormalize_poses,
    reanchor_to_view0,
    world_from_cam_from_extrinsics,
)


def random_poses(seed, n):
    rng = np.random.default_rng(seed)
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    out[:, :3, 3] = rng.normal(scale=3.0, size=(n, 3))
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 6))
def test_extrinsics_inversion_and_reanchoring_properties(seed, n):
    poses = random_poses(seed, n)
    cam_from_world = np.linalg.inv(poses)[:, :3]  # (N, 3, 4), as VGGT / DA3 return them
    np.testing.assert_allclose(world_from_cam_from_extrinsics(cam_from_world), poses, atol=1e-9)
    # Re-anchoring removes any choice of model world frame.
    other = random_poses(seed + 1, 1)[0]
    np.testing.assert_allclose(
        reanchor_to_view0(np.einsum("ij,njk->nik", other, poses)),
        reanchor_to_view0(poses),
        atol=1e-9,
    )
    np.testing.assert_allclose(reanchor_to_view0(poses)[0], np.eye(4))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_orthonormalize_repairs_half_precision_rotations(seed):
    poses = random_poses(seed, 3)
    noisy = poses.copy()
    noisy[:, :3, :3] += np.random.default_rng(seed).normal(scale=1e-3, size=(3, 3, 3))
    fixed, change = orthonormalize_poses(noisy)
    rot = fixed[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", rot, rot), np.tile(np.eye(3), (3, 1, 1)), atol=1e-12
    )
    assert np.all(np.linalg.det(rot) > 0) and 0 < change < 1e-2
    np.testing.assert_allclose(rot, poses[:, :3, :3], atol=5e-3)


@given(st.integers(1, 40), st.integers(2, 12))
def test_plan_chunks_covers_every_view_once_with_view0_first(n, budget):
    chunks = plan_chunks(n, budget)
    assert all(c[0] == 0 and len(c) <= budget for c in chunks)
    others = sorted(v for c in chunks for v in c[1:])
    assert others == list(range(1, n)) or (n == 1 and chunks == [[0]])
    sizes = [len(c) for c in chunks]
    assert max(sizes) - min(sizes) <= 1 or len(chunks) == 1


def test_fit_to_multiple_hand_worked():
    assert fit_to_multiple(640, 480, multiple=14, long_side=518, max_pixels=None) == (518, 392)
    assert fit_to_multiple(56, 42, multiple=14, long_side=None, max_pixels=None) == (56, 42)
    # Pi3's budget: sqrt(255000 / (640 * 480)) = 0.911 -> 583 x 437 -> 42 x 31 patches
    # = 588 x 434 = 255192 px > 255000, and 42/31 is wider than 4:3, so 41 x 31 (as upstream).
    w, h = fit_to_multiple(640, 480, multiple=14, long_side=None, max_pixels=255_000)
    assert (w, h) == (574, 434) and w * h <= 255_000


# ------------------------------------- upstream conventions, hand-made outputs ---


class FixedVGGT(nn.Module):
    """Hand-made upstream-format output: identity cameras, known FoVs, depth = 1 + 0.01 v'.

    ``v'`` is the model-input row coordinate of each pixel centre (``i' + 0.5``),
    so any bilinear resampling of the depth map is exact. Records the images it saw.
    """

    def __init__(self, fov_h: float, fov_w: float) -> None:
        super().__init__()
        self.aggregator = FakeAggregator()
        self.fov = (fov_h, fov_w)
        self.seen = []

    def forward(self, images):
        b, s, _, h, w = images.shape
        self.seen.append(images.detach().clone())
        self.aggregator(images)
        enc = torch.zeros(b, s, 9)
        enc[..., 6] = 1.0  # quaternion (0, 0, 0, 1): R = I, t = 0
        enc[..., 7], enc[..., 8] = self.fov
        rows = 1.0 + 0.01 * (torch.arange(h, dtype=torch.float32) + 0.5)
        depth = rows.view(1, 1, h, 1, 1).expand(b, s, h, w, 1).clone()
        return {"pose_enc": enc, "depth": depth, "depth_conf": depth[..., 0] + 1.0}


def flat_views(n, h, w, seed=0):
    rng = np.random.default_rng(seed)
    return [GeometryView(rgb=rng.integers(0, 256, (h, w, 3)).astype(np.uint8)) for _ in range(n)]


def test_principal_point_moves_half_a_pixel_from_upstream_convention():
    fov_h, fov_w = math.radians(60), math.radians(75)
    # 56 x 42 images at resolution 56: the model sees them unresampled.
    pred = VGGTGeometry(FixedVGGT(fov_h, fov_w), resolution=56).infer(flat_views(2, 42, 56))
    for k in pred.intrinsics:
        # Upstream: fx = (W/2) / tan(fov_w/2), cx = W/2 with pixel j at u = j -> ours W/2 + 0.5.
        np.testing.assert_allclose(
            [k.fx, k.fy, k.cx, k.cy],
            [28 / math.tan(fov_w / 2), 21 / math.tan(fov_h / 2), 28.5, 21.5],
            rtol=1e-6,
        )


def test_portrait_images_follow_upstream_crop_mode():
    from anyimagenav.backends._torch import images_to_tensor

    fov_h, fov_w = math.radians(70), math.radians(70)
    fake = FixedVGGT(fov_h, fov_w)
    views = flat_views(2, 100, 60, seed=1)  # portrait: 60 wide, 100 tall
    pred = VGGTGeometry(fake, resolution=56).infer(views)
    # Width 56; height round(100 * 56 / 60 / 14) * 14 = 98 > 56 -> rows 21..76 (upstream's crop).
    assert pred.extras["model_input_size"] == (56, 56)
    assert pred.extras["model_resize"] == (56, 98)
    assert pred.extras["model_crop_xy"] == (0, 21)
    resized = images_to_tensor(torch, [v.rgb for v in views], (56, 98))
    torch.testing.assert_close(fake.seen[0][0], resized[:, :, 21:77, :], rtol=0, atol=0)
    # Intrinsics through the crop: ours at the crop (28.5, 28.5), + 21 rows, then x 60/56, 100/98.
    f = 28 / math.tan(math.radians(35))
    for k in pred.intrinsics:
        assert (k.width, k.height) == (60, 100)
        np.testing.assert_allclose(
            [k.fx, k.fy, k.cx, k.cy],
            [f * 60 / 56, f * 100 / 98, 28.5 * 60 / 56, (28.5 + 21) * 100 / 98],
            rtol=1e-6,
        )
    # Depth back on the camera image: row i's centre is at v' = (i + 0.5) * 0.98 - 21 in the crop.
    assert pred.depth.shape == (2, 100, 60) and pred.extras["depth_image_size"] == (60, 100)
    v = (np.arange(100) + 0.5) * 0.98 - 21
    inside = (v >= 0) & (v < 56)
    assert not pred.depth[:, ~inside].any() and not pred.depth_confidence[:, ~inside].any()
    interior = (v >= 0.5) & (v <= 55.5)
    want = np.broadcast_to((1.0 + 0.01 * v[interior])[:, None], (interior.sum(), 60))
    np.testing.assert_allclose(pred.depth[0][interior], want, rtol=1e-6)
    np.testing.assert_allclose(pred.depth_confidence[1][interior], want + 1.0, rtol=1e-6)
    # A ray through a camera pixel is the ray through the same point of the model input.
    i, j = 50, 13
    u_m, v_m = (j + 0.5) * 56 / 60, (i + 0.5) * 0.98 - 21
    k = pred.intrinsics[0]
    np.testing.assert_allclose(
        [(j + 0.5 - k.cx) / k.fx, (i + 0.5 - k.cy) / k.fy],
        [(u_m - 28.5) / f, (v_m - 28.5) / f],
        atol=1e-12,
    )


def test_landscape_images_are_not_cropped():
    pred = VGGTGeometry(FixedVGGT(1.0, 1.2), resolution=56).infer(flat_views(1, 60, 80))
    assert pred.extras["model_input_size"] == (56, 42)
    assert "model_crop_xy" not in pred.extras
    assert np.all(pred.depth > 0)


class HeadedVGGT(FixedVGGT):
    """FixedVGGT whose pose goes through a ``camera_head`` module, as upstream's does."""

    def __init__(self) -> None:
        super().__init__(1.0, 1.2)
        self.camera_head = nn.Linear(16, 9)
        self.trunk_autocast, self.head_log = [], []
        self.aggregator.register_forward_hook(
            lambda *_: self.trunk_autocast.append(torch.is_autocast_enabled("cpu"))
        )
        self.camera_head.register_forward_hook(
            lambda _m, inp, out: self.head_log.append(
                (inp[0].dtype, out.dtype, torch.is_autocast_enabled("cpu"))
            )
        )

    def forward(self, images):
        out = super().forward(images)
        tokens, _ = self.aggregator(images)
        with torch.cuda.amp.autocast(enabled=False):  # upstream's guard: a no-op on the CPU
            head = self.camera_head(tokens[-1][:, :, 0, :16])  # (B, S, 9)
        out["pose_enc"] = out["pose_enc"] + 0.0 * head.float()
        return out


@pytest.mark.filterwarnings("ignore::FutureWarning")
def test_bfloat16_on_cpu_keeps_the_heads_in_float32():
    fake = HeadedVGGT()
    pred = VGGTGeometry(fake, resolution=56, dtype="bfloat16").infer(flat_views(2, 42, 56))
    assert fake.trunk_autocast and all(fake.trunk_autocast)  # the trunk ran under bf16 autocast
    assert fake.head_log == [(torch.float32, torch.float32, False)]
    np.testing.assert_allclose(pred.intrinsics[0].cx, 28.5)
    # Outside infer, no hook is left on the head.
    assert not fake.camera_head._forward_pre_hooks


# ------------------------------------------------------- building from weights ---

FAKE_VGGT_PACKAGE = '''
import torch.nn as nn

BUILT = []


class VGGT(nn.Module):
    """Stands in for vggt.models.vggt.VGGT: sizes from the constructor, as upstream's."""

    def __init__(self, img_size=518, patch_size=14, embed_dim=1024, enable_track=True):
        super().__init__()
        BUILT.append(embed_dim)
        self.aggregator = nn.Module()
        self.aggregator.patch_embed = nn.Linear(3 * patch_size * patch_size, embed_dim)
        self.aggregator.global_blocks = nn.ModuleList(nn.Linear(embed_dim, embed_dim) for _ in range(2))
        self.camera_head = nn.Linear(2 * embed_dim, 9)
        self.track_head = nn.Linear(embed_dim, 2) if enable_track else None
'''


@pytest.fixture
def fake_vggt_package(tmp_path, monkeypatch):
    import sys

    pkg = tmp_path / "pkgs" / "vggt"
    (pkg / "models").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "models" / "__init__.py").write_text("")
    (pkg / "models" / "vggt.py").write_text(FAKE_VGGT_PACKAGE)
    monkeypatch.syspath_prepend(str(tmp_path / "pkgs"))
    for name in [m for m in sys.modules if m == "vggt" or m.startswith("vggt.")]:
        monkeypatch.delitem(sys.modules, name)
    import vggt.models.vggt as module

    yield module
    for name in [m for m in sys.modules if m == "vggt" or m.startswith("vggt.")]:
        del sys.modules[name]


def test_weights_of_another_size_build_that_size_only(fake_vggt_package, tmp_path):
    safetensors_torch = pytest.importorskip("safetensors.torch")
    torch.manual_seed(0)
    small = fake_vggt_package.VGGT(embed_dim=16)
    path = tmp_path / "model.safetensors"
    safetensors_torch.save_file(small.state_dict(), str(path))
    fake_vggt_package.BUILT.clear()
    backend = VGGTGeometry(weights_path=path, model_options={"embed_dim": 16})
    assert fake_vggt_package.BUILT == [16]  # no default-size model was built first
    for name, value in small.state_dict().items():
        torch.testing.assert_close(backend.model.state_dict()[name], value)
    # The default size does not fit, and the message says which option to set.
    with pytest.raises(BackendError, match="model_options"):
        VGGTGeometry(weights_path=path)
    with pytest.raises(ConfigError, match="model_options"):
        VGGTGeometry(weights_path=path, model_options={"width": 3})
    with pytest.raises(ConfigError, match="model_options only apply"):
        VGGTGeometry(small, model_options={"embed_dim": 16})
    # A head switched off in model_options: the full checkpoint loads, without its keys.
    lean = VGGTGeometry(weights_path=path, model_options={"embed_dim": 16, "enable_track": False})
    assert lean.model.track_head is None
    torch.testing.assert_close(lean.model.camera_head.weight, small.camera_head.weight)


def test_a_view_with_zero_fov_is_invalid_not_fatal():
    class ZeroFov(FixedVGGT):
        def forward(self, images):
            out = super().forward(images)
            out["pose_enc"][:, 1, 8] = 0.0  # fov_w = relu(...) = 0 -> fx = inf upstream
            return out

    pred = VGGTGeometry(ZeroFov(1.0, 1.2), resolution=56).infer(flat_views(3, 42, 56))
    np.testing.assert_array_equal(pred.pose_valid, [True, False, True])
    assert pred.extras["invalid_views"] == [1]
    np.testing.assert_allclose(pred.intrinsics[2].cx, 28.5)


# ------------------------------------------- the real upstream class, if present ---


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::FutureWarning")
def test_real_vggt_against_its_own_decoding():
    """Upstream VGGT (random weights; its fov outputs set to 1 rad): decoding, crop, bf16.

    Poses and depth equal upstream's own ``pose_encoding_to_extri_intri`` output,
    the principal point is upstream's + 0.5 px, a portrait image is centre-cropped
    as ``mode="crop"`` does with intrinsics mapped through the crop, and under
    CPU bf16 the heads run in float32 (upstream alone runs them in bf16).
    """
    vggt_models = pytest.importorskip("vggt.models.vggt")
    from vggt.utils.pose_enc import pose_encoding_to_extri_intri

    from anyimagenav.backends._torch import images_to_tensor

    torch.manual_seed(0)
    net = vggt_models.VGGT(enable_track=False, enable_point=False).eval()
    with torch.no_grad():  # random fov outputs can be relu(x) = 0; 4 refinement steps x 0.25
        net.camera_head.pose_branch.fc2.weight[7:] = 0.0
        net.camera_head.pose_branch.fc2.bias[7:] = 0.25
    views = flat_views(2, 28, 42, seed=3)
    x = images_to_tensor(torch, [v.rgb for v in views], (42, 28))
    with torch.no_grad():
        res = net(x[None])
    ext, K = pose_encoding_to_extri_intri(res["pose_enc"], (28, 42))
    cam_from_world = np.tile(np.eye(4), (2, 1, 1))
    cam_from_world[:, :3] = ext[0].double().numpy()
    world_from_cam = np.linalg.inv(cam_from_world)
    pred = VGGTGeometry(net, resolution=42).infer(views)
    np.testing.assert_allclose(
        pred.world_from_cam, np.linalg.inv(world_from_cam[0]) @ world_from_cam, atol=1e-5
    )
    for k, up in zip(pred.intrinsics, K[0].double().numpy()):
        np.testing.assert_allclose(
            [k.fx, k.fy, k.cx, k.cy], [up[0, 0], up[1, 1], up[0, 2] + 0.5, up[1, 2] + 0.5]
        )
    np.testing.assert_allclose(pred.depth, res["depth"][0, ..., 0].numpy(), rtol=1e-6)
    # Portrait 42 x 70 at resolution 42: resample to 42 x 70, rows 14..55 go in.
    tall = flat_views(2, 70, 42, seed=4)
    pp = VGGTGeometry(net, resolution=42).infer(tall)
    crop = images_to_tensor(torch, [v.rgb for v in tall], (42, 70))[:, :, 14:56]
    with torch.no_grad():
        res2 = net(crop[None])
    _, K2 = pose_encoding_to_extri_intri(res2["pose_enc"], (42, 42))
    up = K2[0, 0].double().numpy()
    k = pp.intrinsics[0]
    np.testing.assert_allclose([k.cx, k.cy], [up[0, 2] + 0.5, up[1, 2] + 0.5 + 14])
    np.testing.assert_allclose(pp.depth[:, 14:56], res2["depth"][0, ..., 0].numpy(), rtol=1e-5)
    assert not pp.depth[:, :14].any() and not pp.depth[:, 56:].any()
    # bf16 on CPU: the heads compute in float32 through the adapter.
    seen = []
    net.camera_head.register_forward_hook(lambda _m, _i, o: seen.append(o[-1].dtype))
    VGGTGeometry(net, resolution=42, dtype="bfloat16").infer(views)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        net(x[None])
    assert seen == [torch.float32, torch.bfloat16]
