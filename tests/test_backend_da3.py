"""DepthAnything3Geometry on the real ``da3-small`` network (random weights, CPU).

The network is built exactly as upstream builds it, offline:
``create_object(load_config(MODEL_REGISTRY["da3-small"]))``. With random
weights its poses mean nothing, so the frame-convention round trip wraps the
real network and replaces only its camera outputs with known cameras in DA3's
own conventions (``extrinsics (B, N, 3, 4)`` camera-from-world, intrinsics at
the input size), everything else (backbone, hooks, depth head) running for real.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("depth_anything_3")

from scipy.spatial.transform import Rotation  # noqa: E402

from anyimagenav.backends.base import GeometryView  # noqa: E402
from anyimagenav.backends.geometry.da3 import (  # noqa: E402
    DepthAnything3Config,
    DepthAnything3Geometry,
)
from anyimagenav.errors import BackendError, ConfigError, ShapeError  # noqa: E402
from anyimagenav.types import CameraIntrinsics  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

H, W = 42, 56  # 3 x 4 patches of 14 px


@pytest.fixture(scope="module")
def net():
    from depth_anything_3.cfg import create_object, load_config
    from depth_anything_3.registry import MODEL_REGISTRY

    torch.manual_seed(0)
    return create_object(load_config(MODEL_REGISTRY["da3-small"])).eval()


def random_views(n, seed=0, size=(H, W)):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        small = rng.integers(0, 256, (3, 4, 3)).astype(np.float64)
        rgb = np.kron(small, np.ones((size[0] // 3 + 1, size[1] // 4 + 1, 1)))[: size[0], : size[1]]
        out.append(GeometryView(rgb=rgb.astype(np.uint8)))
    return out


def test_real_da3_small_through_the_adapter(net):
    backend = DepthAnything3Geometry(net, resolution=None)
    views = random_views(3)
    pred = backend.infer(views)
    assert pred.n_views == 3 and pred.frame == "view0"
    np.testing.assert_allclose(pred.world_from_cam[0], np.eye(4), atol=1e-12)
    assert pred.depth.shape == (3, H, W) and pred.depth.dtype == np.float32
    assert pred.depth_confidence.shape == (3, H, W)
    assert all((k.width, k.height) == (W, H) for k in pred.intrinsics)
    for scores in (pred.attention_scores, pred.feature_scores):
        assert scores.shape == (3,) and np.all(np.isfinite(scores))
    assert np.all(pred.attention_scores > 0)
    assert pred.feature_scores[0] <= 1.0 + 1e-9
    # Hooks are gone after the call.
    attn = backend._vit.blocks[backend._cross_index].attn
    assert not attn.q_norm._forward_hooks and not net.backbone._forward_hooks
    # The last cross-view block of da3-small (alt_start 4, 12 blocks) is block 11.
    assert backend._cross_index == 11
    again = backend.infer(views)
    np.testing.assert_allclose(again.world_from_cam, pred.world_from_cam, atol=1e-6)
    np.testing.assert_allclose(again.attention_scores, pred.attention_scores, atol=1e-9)


def test_builds_from_preset_with_random_weights_and_resizes():
    torch.manual_seed(1)
    backend = DepthAnything3Geometry(
        model_name="da3-small", allow_random_weights=True, resolution=56
    )
    pred = backend.infer(random_views(2, seed=1, size=(60, 80)))
    assert pred.extras["model_input_size"] == (56, 42)
    assert all((k.width, k.height) == (80, 60) for k in pred.intrinsics)
    assert pred.depth.shape == (2, 60, 80)


def test_conformance_check(net):
    from anyimagenav.testing import check_geometry_backend, make_geometry_case

    case = make_geometry_case(0, n_keyframes=2, image_size=(56, 42))
    # Random weights: no accuracy, but shapes, frames, determinism and bad input.
    check_geometry_backend(
        DepthAnything3Geometry(net, resolution=None),
        metric_world=False,
        pose_tolerance=None,
        case=case,
    )


class KnownCameras(torch.nn.Module):
    """The real network, with its camera outputs replaced by known cameras in DA3's conventions."""

    def __init__(self, net, world_from_cam, intrinsics, rgbs):
        super().__init__()
        self.net = net
        self.backbone, self.cam_dec = net.backbone, net.cam_dec
        self.gt = np.asarray(world_from_cam)
        self.intr = intrinsics
        ref = torch.stack([torch.from_numpy(r).permute(2, 0, 1).float() / 255 for r in rgbs])
        self.sig = torch.nn.functional.adaptive_avg_pool2d(ref, 3).flatten(1)

    def forward(self, x, extrinsics=None, intrinsics=None, **kw):
        out = self.net(x, extrinsics, intrinsics, **kw)
        h, w = x.shape[-2:]
        mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
        std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
        thumbs = torch.nn.functional.adaptive_avg_pool2d(x[0] * std + mean, 3).flatten(1)
        ids = torch.cdist(thumbs, self.sig).argmin(1).tolist()
        world = np.eye(4)  # DA3's frame: the reference view's, here perturbed on purpose
        world[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 0.1]).as_matrix()
        world[:3, 3] = [0.5, -1.0, 2.0]
        ext = np.stack([np.linalg.inv(world @ self.gt[i])[:3] for i in ids])  # camera-from-world
        K = np.stack([self.intr[i].scaled(w, h).K for i in ids])
        if not kw.get("use_ray_pose", False):
            K[:, :2, 2] -= 0.5  # the camera decoder's convention: pixel j at u = j
        out.extrinsics = torch.tensor(ext[None], dtype=torch.float32)
        out.intrinsics = torch.tensor(K[None], dtype=torch.float32)
        return out


def test_round_trip_with_known_cameras(net):
    rng = np.random.default_rng(5)
    views = random_views(3, seed=5)
    poses = []
    for _ in views:
        p = np.eye(4)
        p[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        p[:3, 3] = rng.normal(size=3)
        poses.append(p)
    intr = [CameraIntrinsics.from_hfov(W, H, f) for f in (70.0, 85.0, 100.0)]
    model = KnownCameras(net, poses, intr, [v.rgb for v in views])
    pred = DepthAnything3Geometry(model, resolution=None).infer(views)
    rel = np.einsum("ij,njk->nik", np.linalg.inv(poses[0]), np.array(poses))
    np.testing.assert_allclose(pred.world_from_cam, rel, atol=1e-5)
    for got, want in zip(pred.intrinsics, intr):
        np.testing.assert_allclose(
            [got.fx, got.fy, got.cx, got.cy], [want.fx, want.fy, want.cx, want.cy], rtol=1e-5
        )


def test_nan_output_and_bad_input(net):
    backend = DepthAnything3Geometry(net, resolution=None)
    with pytest.raises(ShapeError):
        backend.infer([])
    with pytest.raises(ShapeError, match="multiple of 14"):
        backend.infer(random_views(2, size=(40, 56)))

    class NaNNet(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.backbone, self.cam_dec = net.backbone, net.cam_dec

        def forward(self, x, *a, **kw):
            out = net(x, *a, **kw)
            out.extrinsics = out.extrinsics * float("nan")
            return out

    with pytest.raises(BackendError, match="non-finite"):
        DepthAnything3Geometry(NaNNet(), resolution=None).infer(random_views(2))


def test_config_errors():
    with pytest.raises(ConfigError, match="allow_random_weights"):
        DepthAnything3Geometry()
    with pytest.raises(ConfigError, match="unknown Depth-Anything-3 preset"):
        DepthAnything3Geometry(model_name="da3-tiny", allow_random_weights=True)
    with pytest.raises(ConfigError, match="DepthAnything3Net"):
        DepthAnything3Geometry(torch.nn.Linear(2, 2))
    with pytest.raises(ConfigError):
        DepthAnything3Config(resolution=100)


def test_bfloat16_autocast_gives_rigid_finite_poses(net):
    pred = DepthAnything3Geometry(net, resolution=None, dtype="bfloat16").infer(
        random_views(2, seed=9)
    )
    rot = pred.world_from_cam[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", rot, rot), np.tile(np.eye(3), (2, 1, 1)), atol=1e-9
    )
    assert np.all(np.isfinite(pred.depth)) and pred.extras["rotation_repair"] >= 0.0


class UpstreamIntrinsics(torch.nn.Module):
    """The real network with its intrinsics replaced by a hand-made upstream-format K."""

    def __init__(self, net, cx, cy):
        super().__init__()
        self.net = net
        self.backbone, self.cam_dec = net.backbone, net.cam_dec
        self.c = (cx, cy)

    def forward(self, x, *a, **kw):
        out = self.net(x, *a, **kw)
        n = x.shape[1]
        K = torch.tensor([[50.0, 0.0, self.c[0]], [0.0, 40.0, self.c[1]], [0.0, 0.0, 1.0]])
        out.intrinsics = K.expand(1, n, 3, 3).clone()
        out.extrinsics = torch.eye(4)[:3].expand(1, n, 3, 4).clone()
        return out


def test_camera_decoder_principal_point_moves_half_a_pixel(net):
    # The camera decoder's K has cx = W/2, cy = H/2 with pixel j at u = j: ours is W/2 + 0.5.
    model = UpstreamIntrinsics(net, W / 2, H / 2)
    pred = DepthAnything3Geometry(model, resolution=None).infer(random_views(2))
    for k in pred.intrinsics:
        np.testing.assert_allclose([k.fx, k.fy, k.cx, k.cy], [50, 40, W / 2 + 0.5, H / 2 + 0.5])


def test_ray_pose_path_is_passed_through(net):
    model = UpstreamIntrinsics(net, 27.3, 20.1)
    pred = DepthAnything3Geometry(model, resolution=None, use_ray_pose=True).infer(random_views(2))
    for k in pred.intrinsics:
        np.testing.assert_allclose([k.cx, k.cy], [27.3, 20.1], rtol=1e-6)


def test_weights_of_a_small_preset_load_at_that_size(net, tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "model.safetensors"
    # As hub checkpoints store it: the API wrapper's state, keys prefixed "model.".
    save_file({f"model.{k}": v.clone() for k, v in net.state_dict().items()}, str(path))
    views = random_views(2, seed=3)
    want = DepthAnything3Geometry(net, resolution=None).infer(views)
    got = DepthAnything3Geometry(weights_path=path, model_name="da3-small", resolution=None)
    n_params = sum(p.numel() for p in got.model.parameters())
    assert n_params == sum(p.numel() for p in net.parameters()) < 50_000_000
    pred = got.infer(views)
    np.testing.assert_allclose(pred.world_from_cam, want.world_from_cam, atol=1e-6)
    np.testing.assert_allclose(pred.depth, want.depth, rtol=1e-5)
    # Preset overrides change the network; a checkpoint that no longer fits says what to set.
    with pytest.raises(BackendError, match="model_name / model_options"):
        DepthAnything3Geometry(
            weights_path=path, model_name="da3-small", model_options={"head": {"features": 32}}
        )


def test_model_options_errors(net):
    with pytest.raises(ConfigError, match="model_options only apply"):
        DepthAnything3Geometry(net, model_options={"head": {"features": 32}})
    with pytest.raises(ConfigError, match="model_options must be a mapping"):
        DepthAnything3Config(model_options=[("head", 1)])


# Import name -> distribution, for the packages the wrapper's import closure needs.
_DISTRIBUTIONS = {
    "PIL": "pillow",
    "huggingface_hub": "huggingface-hub",
    "cv2": "opencv-python",
    "imageio": "imageio",
    "matplotlib": "matplotlib",
    "tqdm": "tqdm",
    "torchvision": "torchvision",
    "trimesh": "trimesh",
    "moviepy": "moviepy==1.0.3",
    "pycolmap": "pycolmap",
    "evo": "evo",
    "plyfile": "plyfile",
}
_DA3_EXTRA = {"torch", "numpy", "omegaconf", "addict", "einops", "safetensors"}


def _module_level_imports(start):
    """Third-party top-level packages imported at module level by ``start``'s closure.

    Reads the installed sources (nothing is imported); imports under ``try`` /
    ``if`` are optional and left out, as are imports inside functions.
    """
    import ast
    import importlib.util
    import sys

    root = Path(next(iter(importlib.util.find_spec("depth_anything_3").submodule_search_locations)))

    def source(mod):
        path = root.joinpath(*mod.split(".")[1:])
        if (path / "__init__.py").is_file():
            return path / "__init__.py", True
        if path.with_suffix(".py").is_file():
            return path.with_suffix(".py"), False
        return None, False

    seen, found, todo = set(), set(), [start]
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        file, is_pkg = source(mod)
        if file is None:
            continue
        for node in ast.parse(file.read_text(encoding="utf-8")).body:
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            for name in names:
                top = name.split(".")[0]
                if top == "depth_anything_3":
                    todo.append(name)
                elif top not in sys.stdlib_module_names and top != "__future__":
                    found.add(top)
    return found


def test_wrapper_requirements_are_exactly_what_its_imports_need():
    from anyimagenav.backends.geometry.da3 import WRAPPER_REQUIREMENTS

    needed = _module_level_imports("depth_anything_3.api") - _DA3_EXTRA
    assert sorted(_DISTRIBUTIONS[m] for m in needed) == sorted(WRAPPER_REQUIREMENTS)
    # The network the adapter builds needs nothing beyond the extra.
    assert _module_level_imports("depth_anything_3.model.da3") <= _DA3_EXTRA
    docs = (Path(__file__).parents[1] / "docs" / "backends.md").read_text()
    for dist in WRAPPER_REQUIREMENTS:
        assert dist in docs, dist
