"""Torch plumbing shared by the neural adapters (internal).

Nothing here imports torch at module import: every function that needs it
receives the module (``torch``), obtained by the caller through
:func:`anyimagenav._optional.require`. Pose and intrinsics helpers are pure
numpy so they can be tested without torch.

Conventions (``docs/conventions.md``): poses are ``world_from_cam``
(camera-to-world), OpenCV camera axes; pixel ``(row i, col j)`` has its centre
at ``(u, v) = (j + 0.5, i + 0.5)``, so resampling an image by ``(sx, sy)``
scales ``fx, cx`` by ``sx`` and ``fy, cy`` by ``sy`` exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.backends.base import FeatureMap, GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ConfigError, ShapeError
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "QKCapture",
    "RawMultiView",
    "TorchFeatureAdapter",
    "TorchGeometryAdapter",
    "capture_output",
    "check_common_options",
    "check_dtype_name",
    "check_feature_options",
    "check_rgb",
    "check_views",
    "config_with_options",
    "finish_prediction",
    "fit_patch_grid",
    "fit_to_multiple",
    "images_to_tensor",
    "intrinsics_from_K",
    "merge_chunks",
    "orthonormalize_poses",
    "plan_chunks",
    "reanchor_to_view0",
    "recover_intrinsics_from_points",
    "reference_attention_scores",
    "reference_feature_scores",
    "resolve_device",
    "resolve_dtype",
    "to_numpy",
    "world_from_cam_from_extrinsics",
]

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

_DTYPES = ("float32", "float16", "bfloat16")


# ---------------------------------------------------------------- devices ---


def resolve_device(torch: Any, device: str) -> Any:
    """Return ``torch.device(device)``, or raise ConfigError if it is unusable."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError) as exc:
        raise ConfigError(f"device: not a torch device string: {device!r}") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={device!r} requested but CUDA is not available")
    return dev


def resolve_dtype(torch: Any, dtype: str) -> Any:
    """Map ``"float32" | "float16" | "bfloat16"`` to the torch dtype."""
    if dtype not in _DTYPES:
        raise ConfigError(f"dtype must be one of {_DTYPES}, got {dtype!r}")
    return getattr(torch, dtype)


def check_dtype_name(dtype: str) -> None:
    """Raise ConfigError unless ``dtype`` is a supported name (for config checks)."""
    if dtype not in _DTYPES:
        raise ConfigError(f"dtype must be one of {_DTYPES}, got {dtype!r}")


def to_numpy(tensor: Any) -> NDArray[Any]:
    """Detach a tensor to a float numpy array (float64 for float tensors)."""
    arr = tensor.detach().float().cpu().numpy()
    return np.asarray(arr, dtype=np.float64)


# ------------------------------------------------------------------ sizes ---


def fit_to_multiple(
    width: int,
    height: int,
    *,
    multiple: int,
    long_side: int | None,
    max_pixels: int | None = None,
) -> tuple[int, int]:
    """Model input size (W', H'), both multiples of ``multiple``, close to the input's aspect.

    ``long_side`` sets the longer side; otherwise ``max_pixels`` sets the scale
    to ``sqrt(max_pixels / (W H))`` (Pi3's pixel budget, which also enlarges
    small images); with neither, the input's own size is kept. Sides are then
    rounded to the multiple and shrunk until ``W' * H' <= max_pixels``.

    Raises:
        ShapeError: With neither option, a side that is not a multiple.
    """
    if long_side is not None:
        scale = long_side / max(width, height)
    elif max_pixels is not None:
        scale = math.sqrt(max_pixels / (width * height))
    else:
        if width % multiple or height % multiple:
            raise ShapeError(
                "rgb",
                f"a size that is a multiple of {multiple} (or set a resolution to resize)",
                (height, width),
            )
        return width, height
    w = max(1, round(width * scale / multiple))
    h = max(1, round(height * scale / multiple))
    if max_pixels is not None:
        while (w * multiple) * (h * multiple) > max_pixels and max(w, h) > 1:
            # Shrink the side that keeps the aspect closest to the input's.
            if w / h > width / height:
                w -= 1
            else:
                h -= 1
    return w * multiple, h * multiple


def fit_patch_grid(
    width: int, height: int, *, patch: int, long_side: int | None
) -> tuple[float, int, int]:
    """Uniform rescale then crop to whole patches (feature backends).

    The image is resized by one scale ``s`` (so the patch stride is the same
    along x and y: ``patch / s`` input pixels) to ``round(W s) x round(H s)``,
    then its right/bottom remainder (< ``patch`` pixels) is cropped away.

    Returns:
        ``(s, W_resized, H_resized)``; the grid is
        ``(H_resized // patch, W_resized // patch)``.

    Raises:
        ShapeError: The rescaled image is smaller than one patch.
    """
    s = 1.0 if long_side is None else long_side / max(width, height)
    w, h = round(width * s), round(height * s)
    if w < patch or h < patch:
        raise ShapeError(
            "rgb",
            f"an image of at least {patch} x {patch} pixels after rescaling (scale {s:.3g})",
            (height, width),
        )
    return s, w, h


def images_to_tensor(
    torch: Any,
    rgbs: Sequence[NDArray[np.uint8]],
    size_wh: tuple[int, int],
    *,
    mean: Sequence[float] | None = None,
    std: Sequence[float] | None = None,
    crop_wh: tuple[int, int] | None = None,
) -> Any:
    """Stack uint8 (H, W, 3) images into a float32 (N, 3, H', W') tensor.

    Pixels go to [0, 1], are resampled to ``size_wh`` (antialiased bilinear,
    ``align_corners=False``, which matches the pixel-centre convention), then
    optionally cropped to ``crop_wh`` (top-left anchored) and normalised with
    ``(x - mean) / std``.
    """
    f = torch.nn.functional
    out = []
    w, h = size_wh
    for rgb in rgbs:
        x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0
        if (x.shape[-1], x.shape[-2]) != (w, h):
            x = f.interpolate(x, size=(h, w), mode="bilinear", align_corners=False, antialias=True)
        out.append(x)
    batch = torch.cat(out, dim=0).clamp_(0.0, 1.0)
    if crop_wh is not None:
        batch = batch[..., : crop_wh[1], : crop_wh[0]]
    if mean is not None and std is not None:
        m = torch.tensor(list(mean), dtype=batch.dtype).view(1, 3, 1, 1)
        s = torch.tensor(list(std), dtype=batch.dtype).view(1, 3, 1, 1)
        batch = (batch - m) / s
    return batch.contiguous()


def check_rgb(name: str, rgb: object) -> NDArray[np.uint8]:
    """Validate an (H, W, 3) uint8 image for a feature backend."""
    if not isinstance(rgb, np.ndarray):
        raise ShapeError(name, "a numpy array", type(rgb).__name__)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ShapeError(name, "(H, W, 3)", rgb.shape)
    if rgb.dtype != np.uint8:
        raise ShapeError(name, "dtype uint8", rgb.dtype)
    return rgb


def check_views(views: object) -> list[GeometryView]:
    """Validate the ``views`` argument of ``GeometryBackend.infer``."""
    if isinstance(views, (str, bytes)) or not isinstance(views, Sequence):
        raise ShapeError("views", "a sequence of GeometryView", type(views).__name__)
    out = list(views)
    if not out:
        raise ShapeError("views", "at least one GeometryView", "an empty sequence")
    for i, v in enumerate(out):
        if not isinstance(v, GeometryView):
            raise ShapeError(f"views[{i}]", "a GeometryView", type(v).__name__)
    return out


# ---------------------------------------------------------------- poses ---


def world_from_cam_from_extrinsics(extrinsics: NDArray[np.float64]) -> NDArray[np.float64]:
    """Invert (N, 3, 4) or (N, 4, 4) camera-from-world [R | t] to (N, 4, 4) world_from_cam.

    ``world_from_cam = [R^T | -R^T t]``; the rotation is orthonormalised
    first so the inverse is exact for slightly non-rigid (fp16) input.
    """
    ext = np.asarray(extrinsics, dtype=np.float64)
    if ext.ndim != 3 or ext.shape[1:] not in ((3, 4), (4, 4)):
        raise ShapeError("extrinsics", "(N, 3, 4) or (N, 4, 4)", ext.shape)
    rot = _orthonormalize(ext[:, :3, :3])
    t = ext[:, :3, 3]
    out = np.tile(np.eye(4), (ext.shape[0], 1, 1))
    out[:, :3, :3] = np.transpose(rot, (0, 2, 1))
    out[:, :3, 3] = -np.einsum("nji,nj->ni", rot, t)
    return out


def _orthonormalize(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """Nearest proper rotation of each (3, 3) block (SVD, det fixed to +1)."""
    u, _, vt = np.linalg.svd(rot)
    d = np.sign(np.linalg.det(u @ vt))
    d[d == 0] = 1.0
    u = u.copy()
    u[:, :, 2] *= d[:, None]
    result: NDArray[np.float64] = u @ vt
    return result


def orthonormalize_poses(poses: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Project each rotation block of (N, 4, 4) poses onto SO(3).

    Returns:
        The repaired poses and the largest entry change (a diagnostic: large
        values mean the model returned a badly non-rigid matrix).
    """
    p = np.array(poses, dtype=np.float64, copy=True)
    rot = _orthonormalize(p[:, :3, :3])
    change = float(np.abs(rot - p[:, :3, :3]).max(initial=0.0))
    p[:, :3, :3] = rot
    p[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return p, change


def reanchor_to_view0(world_from_cam: NDArray[np.float64]) -> NDArray[np.float64]:
    """Express (N, 4, 4) poses in view 0's camera frame: ``view0_from_cam_i = inv(T_0) T_i``."""
    poses = np.asarray(world_from_cam, dtype=np.float64)
    t0 = poses[0]
    inv = np.eye(4)
    inv[:3, :3] = t0[:3, :3].T
    inv[:3, 3] = -t0[:3, :3].T @ t0[:3, 3]
    out: NDArray[np.float64] = np.einsum("ij,njk->nik", inv, poses)
    out[0] = np.eye(4)
    return out


def intrinsics_from_K(
    K: NDArray[np.float64], model_wh: tuple[int, int], target_wh: tuple[int, int]
) -> CameraIntrinsics:
    """Intrinsics predicted at the model's input size, rescaled to the camera's size.

    Raises:
        BackendError: Non-finite or non-positive focal lengths.
    """
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise BackendError(
            f"model returned unusable intrinsics (shape {k.shape}, finite={np.all(np.isfinite(k))})"
        )
    fx, fy, cx, cy = float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    if not (fx > 0 and fy > 0):
        raise BackendError(f"model returned non-positive focal lengths fx={fx}, fy={fy}")
    at_model = CameraIntrinsics(fx=fx, fy=fy, cx=cx, cy=cy, width=model_wh[0], height=model_wh[1])
    return at_model.scaled(target_wh[0], target_wh[1])


def recover_intrinsics_from_points(
    local_points: NDArray[np.float64], *, weights: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Least-squares pinhole K from per-pixel camera-frame points (H, W, 3).

    Solves ``u = fx * X/Z + cx`` and ``v = fy * Y/Z + cy`` over pixels with
    ``Z > 0``, where ``(u, v) = (j + 0.5, i + 0.5)`` are pixel centres. Used for
    models that predict camera-frame point maps but no intrinsics (Pi3).

    Raises:
        BackendError: Fewer than 2 usable pixels or no spread in X/Z or Y/Z.
    """
    pts = np.asarray(local_points, dtype=np.float64)
    h, w = pts.shape[:2]
    z = pts[..., 2]
    ok = np.isfinite(pts).all(axis=-1) & (z > 1e-9)
    if weights is not None:
        ok &= np.asarray(weights) > 0
    if ok.sum() < 2:
        raise BackendError("cannot recover intrinsics: fewer than 2 pixels with positive depth")
    jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    wts = np.ones_like(z) if weights is None else np.asarray(weights, dtype=np.float64)
    wts = wts[ok]
    xs, ys = pts[..., 0][ok] / z[ok], pts[..., 1][ok] / z[ok]
    us, vs = jj[ok], ii[ok]

    def fit(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[float, float]:
        wsum = wts.sum()
        ma, mb = (wts * a).sum() / wsum, (wts * b).sum() / wsum
        var = (wts * (a - ma) ** 2).sum()
        if not var > 1e-18:
            raise BackendError("cannot recover intrinsics: the point map has no angular spread")
        slope = (wts * (a - ma) * (b - mb)).sum() / var
        return float(slope), float(mb - slope * ma)

    fx, cx = fit(xs, us)
    fy, cy = fit(ys, vs)
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


# ------------------------------------------------------ cross-view scores ---


class QKCapture:
    """Capture the normalised queries and keys of one attention layer.

    Registers forward hooks on ``attn.q_norm`` and ``attn.k_norm`` (an
    ``nn.Identity`` when the layer has no QK-norm, which still fires hooks).
    Their outputs are ``(B, heads, tokens, head_dim)`` in VGGT, Pi3 and
    Depth-Anything-3. This is RobustVGGT's recipe: fused SDPA never
    materialises the attention weights, so they are recomputed from q and k
    (before RoPE, as RobustVGGT does).
    """

    def __init__(self, attn: Any) -> None:
        for name in ("q_norm", "k_norm"):
            if not hasattr(attn, name):
                raise BackendError(
                    f"attention layer {type(attn).__name__} has no '{name}' submodule to hook"
                )
        self._attn = attn
        self.q: Any = None
        self.k: Any = None
        self._handles: list[Any] = []

    def __enter__(self) -> QKCapture:
        def store(slot: str) -> Callable[[Any, Any, Any], None]:
            def hook(_module: Any, _inputs: Any, output: Any) -> None:
                setattr(self, slot, output.detach())

            return hook

        self._handles = [
            self._attn.q_norm.register_forward_hook(store("q")),
            self._attn.k_norm.register_forward_hook(store("k")),
        ]
        return self

    def __exit__(self, *exc: object) -> None:
        for h in self._handles:
            h.remove()
        self._handles = []


@contextmanager
def capture_output(module: Any) -> Iterator[dict[str, Any]]:
    """Context manager: ``box["output"]`` holds ``module``'s last forward output."""
    box: dict[str, Any] = {}

    def hook(_module: Any, _inputs: Any, output: Any) -> None:
        box["output"] = output

    handle = module.register_forward_hook(hook)
    try:
        yield box
    finally:
        handle.remove()


def reference_attention_scores(
    torch: Any,
    q: Any,
    k: Any,
    *,
    n_views: int,
    tokens_per_view: int,
    patch_start: int,
    batch_index: int = 0,
) -> NDArray[np.float64]:
    """Raw attention of each view's patches from the reference view's patch queries.

    RobustVGGT (paper Eq. 7 input): the reference view 0's patch queries
    attend over every token of every view (softmax over all keys, scaled by
    ``1/sqrt(d)``); the probabilities are averaged over heads and queries; a
    view's score is the mean attention mass on its patch tokens. (RobustVGGT
    then min-max normalises bilinearly upsampled maps over all views, a
    positive affine map that Eq. 8's min-max normalisation removes.)
    Computed head by head to bound memory.

    Args:
        torch: The torch module.
        q: (B, heads, T, d) queries of the layer, T = n_views * tokens_per_view.
        k: (B, heads, T, d) keys.
        n_views: Number of views in the sequence.
        tokens_per_view: Tokens per view (special tokens + patches).
        patch_start: Index of the first patch token within a view.
        batch_index: Which batch element to score.

    Returns:
        (n_views,) float64 scores (view 0's is its self-attention).
    """
    if q is None or k is None:
        raise BackendError("attention hooks captured nothing (did the layer run?)")
    if q.ndim != 4 or k.shape != q.shape:
        raise BackendError(f"unexpected q/k shapes {tuple(q.shape)} / {tuple(k.shape)}")
    total = n_views * tokens_per_view
    if q.shape[2] != total:
        raise BackendError(
            f"attention layer saw {q.shape[2]} tokens, expected {n_views} views x "
            f"{tokens_per_view} tokens = {total}"
        )
    qb = q[batch_index].float()
    kb = k[batch_index].float()
    q_ref = qb[:, patch_start:tokens_per_view]  # (heads, P, d)
    scale = 1.0 / math.sqrt(float(qb.shape[-1]))
    mass = torch.zeros(total, dtype=torch.float64)
    for h in range(qb.shape[0]):
        probs = torch.softmax((q_ref[h] @ kb[h].T) * scale, dim=-1)  # (P, T)
        mass += probs.mean(dim=0).double().cpu()
    mass /= qb.shape[0]
    per_view = mass.view(n_views, tokens_per_view)[:, patch_start:]
    return np.asarray(per_view.mean(dim=1).numpy(), dtype=np.float64)


def reference_feature_scores(torch: Any, tokens: Any) -> NDArray[np.float64]:
    """Mean cosine similarity between each view's patch tokens and the reference's.

    RobustVGGT's feature score: ``mean_{i,j} cos(f_k^i, f_ref^j)`` over all
    patch pairs, computed exactly as ``<mean_i f^_k^i, mean_j f^_ref^j>`` with
    ``f^`` the L2-normalised tokens (no P x P matrix).

    Args:
        torch: The torch module.
        tokens: (N, P, C) patch tokens of the final (global) layer.
    """
    t = torch.nn.functional.normalize(tokens.float(), p=2, dim=-1).mean(dim=1)  # (N, C)
    scores = (t @ t[0]).double().cpu().numpy()
    return np.asarray(scores, dtype=np.float64)


# -------------------------------------------------------------- chunking ---


@dataclass
class RawMultiView:
    """One model run over a set of views, already in our conventions (internal).

    Poses are ``world_from_cam`` re-anchored to the run's first view (which is
    always the global view 0), intrinsics are 3x3 at the model input size.
    """

    world_from_cam: NDArray[np.float64]
    K: NDArray[np.float64]
    depth: NDArray[np.float32] | None = None
    confidence: NDArray[np.float32] | None = None
    attention: NDArray[np.float64] | None = None
    feature: NDArray[np.float64] | None = None
    extras: dict[str, object] = field(default_factory=dict)


def plan_chunks(n_views: int, max_frames: int | None) -> list[list[int]]:
    """Split views 1..N-1 into runs of at most ``max_frames`` views, each led by view 0.

    Every run carries the reference view 0 so all runs share its frame; runs
    are as equal in size as possible (attention mass depends on how many
    views compete for it).
    """
    if max_frames is None or n_views <= max_frames:
        return [list(range(n_views))]
    if max_frames < 2:
        raise ConfigError(
            f"max_frames must be >= 2 to chunk (view 0 + one other), got {max_frames}"
        )
    others = list(range(1, n_views))
    n_chunks = math.ceil(len(others) / (max_frames - 1))
    base, extra = divmod(len(others), n_chunks)
    chunks, start = [], 0
    for c in range(n_chunks):
        size = base + (1 if c < extra else 0)
        chunks.append([0, *others[start : start + size]])
        start += size
    return chunks


def merge_chunks(
    n_views: int, chunks: Sequence[list[int]], results: Sequence[RawMultiView]
) -> tuple[RawMultiView, list[float]]:
    """Merge per-chunk runs into one, putting every run at the first run's scale.

    Each run is anchored at view 0 but has its own arbitrary scale; the scale
    of run ``c`` is fixed by the median ratio of view 0's predicted depth in
    run 0 and run ``c`` (view 0 is in every run). Without depth, scale 1.

    Returns:
        The merged result and the scale applied to each run.
    """
    if len(results) == 1:
        return results[0], [1.0]
    first = results[0]
    poses = np.tile(np.eye(4), (n_views, 1, 1))
    K = np.tile(np.eye(3), (n_views, 1, 1))
    has_depth = all(r.depth is not None for r in results)
    has_conf = all(r.confidence is not None for r in results)
    depth = (
        np.zeros((n_views, *first.depth.shape[1:]), np.float32)
        if has_depth and first.depth is not None
        else None
    )
    conf = (
        np.zeros((n_views, *first.confidence.shape[1:]), np.float32)
        if has_conf and first.confidence is not None
        else None
    )
    att = np.zeros(n_views) if all(r.attention is not None for r in results) else None
    feat = np.zeros(n_views) if all(r.feature is not None for r in results) else None
    scales: list[float] = []
    for idx, res in zip(chunks, results):
        scale = 1.0
        if depth is not None and res.depth is not None and first.depth is not None:
            d0, dc = first.depth[0], res.depth[0]
            ok = (d0 > 0) & (dc > 0) & np.isfinite(d0) & np.isfinite(dc)
            if ok.any():
                scale = float(np.median(d0[ok] / dc[ok]))
        scales.append(scale)
        for local, view in enumerate(idx):
            if view == 0 and res is not first:
                continue
            p = res.world_from_cam[local].copy()
            p[:3, 3] *= scale
            poses[view] = p
            K[view] = res.K[local]
            if depth is not None and res.depth is not None:
                depth[view] = res.depth[local] * scale
            if conf is not None and res.confidence is not None:
                conf[view] = res.confidence[local]
            if att is not None and res.attention is not None:
                att[view] = res.attention[local]
            if feat is not None and res.feature is not None:
                feat[view] = res.feature[local]
    merged = RawMultiView(
        world_from_cam=poses,
        K=K,
        depth=depth,
        confidence=conf,
        attention=att,
        feature=feat,
        extras={"chunks": [list(c) for c in chunks], "chunk_scales": scales},
    )
    return merged, scales


# ------------------------------------------------------------ assembling ---


def _check_finite_output(name: str, arr: NDArray[Any] | None) -> None:
    if arr is not None and not np.all(np.isfinite(arr)):
        raise BackendError(f"model returned non-finite values (NaN or inf) in {name}")


def finish_prediction(
    torch: Any,
    raw: RawMultiView,
    views: Sequence[GeometryView],
    model_wh: tuple[int, int],
    extras: dict[str, object],
) -> MultiViewPrediction:
    """Turn a merged raw run into a validated :class:`MultiViewPrediction`.

    Checks finiteness (NaN from the model -> BackendError), re-anchors to
    view 0, projects rotations onto SO(3) (fp16 output is slightly non-rigid),
    rescales intrinsics from the model input size to each view's size, and
    resamples depth/confidence to the input size when all views share one.
    """
    n = len(views)
    for name in ("world_from_cam", "K", "depth", "confidence", "attention", "feature"):
        _check_finite_output(name, getattr(raw, name))
    if raw.world_from_cam.shape != (n, 4, 4):
        raise BackendError(
            f"model returned poses of shape {raw.world_from_cam.shape}, expected ({n}, 4, 4)"
        )
    poses, change = orthonormalize_poses(raw.world_from_cam)
    poses = reanchor_to_view0(poses)
    intr = tuple(
        intrinsics_from_K(raw.K[i], model_wh, (v.rgb.shape[1], v.rgb.shape[0]))
        for i, v in enumerate(views)
    )
    sizes = {(v.rgb.shape[1], v.rgb.shape[0]) for v in views}
    depth, conf = raw.depth, raw.confidence
    depth_wh = model_wh
    if len(sizes) == 1 and depth is not None:
        target = next(iter(sizes))
        if target != (depth.shape[2], depth.shape[1]):
            depth = _resize_maps(torch, depth, target)
            conf = None if conf is None else _resize_maps(torch, conf, target)
        depth_wh = target
    out_extras: dict[str, object] = dict(raw.extras)
    out_extras.update(extras)
    out_extras["model_input_size"] = model_wh
    out_extras["depth_image_size"] = depth_wh
    out_extras["rotation_repair"] = change
    return MultiViewPrediction(
        world_from_cam=poses,
        intrinsics=intr,
        frame="view0",
        pose_valid=np.ones(n, bool),
        depth=None if depth is None else np.ascontiguousarray(depth, dtype=np.float32),
        depth_confidence=None if conf is None else np.ascontiguousarray(conf, dtype=np.float32),
        attention_scores=raw.attention,
        feature_scores=raw.feature,
        extras=out_extras,
    )


def _resize_maps(torch: Any, maps: NDArray[Any], target_wh: tuple[int, int]) -> NDArray[np.float32]:
    t = torch.from_numpy(np.ascontiguousarray(maps, dtype=np.float32))[:, None]
    t = torch.nn.functional.interpolate(
        t, size=(target_wh[1], target_wh[0]), mode="bilinear", align_corners=False
    )
    return np.asarray(t[:, 0].numpy(), dtype=np.float32)


# ------------------------------------------------------- adapter skeleton ---


class TorchGeometryAdapter:
    """Shared ``infer`` of the neural geometry adapters (internal).

    Subclasses set ``name``, ``patch_size``, ``_mean``/``_std`` (None when the
    model normalises inside) and implement :meth:`_run` for one chunk.
    """

    name: str = "neural-geometry"
    patch_size: int = 14
    _mean: tuple[float, float, float] | None = None
    _std: tuple[float, float, float] | None = None

    def __init__(
        self,
        torch: Any,
        model: Any,
        *,
        device: str,
        dtype: str,
        resolution: int | None,
        max_pixels: int | None,
        max_frames: int | None,
    ) -> None:
        self._torch = torch
        self._device = resolve_device(torch, device)
        self._dtype = resolve_dtype(torch, dtype)
        self._resolution = resolution
        self._max_pixels = max_pixels
        self._max_frames = max_frames
        if not isinstance(model, torch.nn.Module):
            raise ConfigError(f"model must be a torch.nn.Module, got {type(model).__name__}")
        self.model = model.to(self._device).eval()

    def model_input_size(self, views: Sequence[GeometryView]) -> tuple[int, int]:
        """(W', H') every view is resampled to: from view 0's size and the options."""
        h0, w0 = views[0].rgb.shape[:2]
        if self._resolution is None and self._max_pixels is None:
            sizes = {(v.rgb.shape[1], v.rgb.shape[0]) for v in views}
            if len(sizes) > 1:
                raise ShapeError(
                    "views", "one image size for all views when resolution is None", sorted(sizes)
                )
        return fit_to_multiple(
            w0,
            h0,
            multiple=self.patch_size,
            long_side=self._resolution,
            max_pixels=self._max_pixels,
        )

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        """Register ``views`` jointly; view 0 is the reference (see the class docstring)."""
        torch = self._torch
        checked = check_views(views)
        model_wh = self.model_input_size(checked)
        images = images_to_tensor(
            torch, [v.rgb for v in checked], model_wh, mean=self._mean, std=self._std
        )
        chunks = plan_chunks(len(checked), self._max_frames)
        results = []
        autocast = torch.autocast(
            device_type=self._device.type,
            dtype=self._dtype,
            enabled=self._dtype != torch.float32,
        )
        with torch.inference_mode(), autocast:
            for idx in chunks:
                raw = self._run(images[idx].to(self._device))
                for name in ("world_from_cam", "K", "depth", "confidence", "attention", "feature"):
                    _check_finite_output(name, getattr(raw, name))
                if raw.world_from_cam.shape != (len(idx), 4, 4):
                    raise BackendError(
                        f"model returned poses of shape {raw.world_from_cam.shape}, "
                        f"expected ({len(idx)}, 4, 4)"
                    )
                # Each run shares view 0's frame (merge_chunks relies on it).
                raw.world_from_cam = reanchor_to_view0(orthonormalize_poses(raw.world_from_cam)[0])
                results.append(raw)
        merged, _ = merge_chunks(len(checked), chunks, results)
        return finish_prediction(torch, merged, checked, model_wh, {"backend": self.name})

    def _run(self, images: Any) -> RawMultiView:
        """Run the model on (S, 3, H, W) images (float32, on the device)."""
        raise NotImplementedError


def config_with_options(default: Any, config: Any, options: dict[str, object]) -> Any:
    """``dataclasses.replace(config or default, **options)``, ConfigError on unknown names."""
    import dataclasses

    base = default if config is None else config
    if not isinstance(base, type(default)):
        raise ConfigError(f"config must be a {type(default).__name__}, got {type(base).__name__}")
    if not options:
        return base
    names = {f.name for f in dataclasses.fields(base)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ConfigError(
            f"unknown option(s) {unknown} for {type(default).__name__}; valid: {sorted(names)}"
        )
    return dataclasses.replace(base, **options)


def check_common_options(
    *,
    dtype: str,
    resolution: int | None,
    max_pixels: int | None,
    max_frames: int | None,
    multiple: int,
) -> None:
    """Shared ``__post_init__`` checks of the geometry adapter configs."""
    check_dtype_name(dtype)
    if resolution is not None and (resolution < multiple or resolution % multiple):
        raise ConfigError(
            f"resolution must be a positive multiple of {multiple} (or None), got {resolution}"
        )
    if max_pixels is not None and max_pixels < multiple * multiple:
        raise ConfigError(f"max_pixels must be >= {multiple * multiple}, got {max_pixels}")
    if max_frames is not None and max_frames < 2:
        raise ConfigError(f"max_frames must be >= 2 (or None for no budget), got {max_frames}")


class TorchFeatureAdapter:
    """Shared ``extract`` of the neural feature adapters (internal).

    The image is rescaled by one factor (``resolution`` = longer side, or kept),
    cropped to whole patches at its right/bottom edge, normalised, and passed
    to :meth:`_features`, which returns the ``(h, w, d)`` patch grid.
    ``FeatureMap.stride_px`` is the patch size in *input* pixels.
    """

    name: str = "neural-features"
    patch_size: int = 16
    _mean: tuple[float, float, float] = IMAGENET_MEAN
    _std: tuple[float, float, float] = IMAGENET_STD

    def __init__(
        self, torch: Any, model: Any, *, device: str, dtype: str, resolution: int | None
    ) -> None:
        self._torch = torch
        self._device = resolve_device(torch, device)
        self._dtype = resolve_dtype(torch, dtype)
        self._resolution = resolution
        if not isinstance(model, torch.nn.Module):
            raise ConfigError(f"model must be a torch.nn.Module, got {type(model).__name__}")
        self.model = model.to(self._device).eval()

    def extract(self, rgb: NDArray[np.uint8]) -> FeatureMap:
        """Dense features of an (H, W, 3) uint8 image.

        Raises:
            ShapeError: Not an (H, W, 3) uint8 array, or too small for one patch.
            BackendError: The model returned NaN/inf or an unexpected grid.
        """
        torch = self._torch
        img = check_rgb("rgb", rgb)
        h0, w0 = img.shape[:2]
        p = self.patch_size
        _, w, h = fit_patch_grid(w0, h0, patch=p, long_side=self._resolution)
        gw, gh = w // p, h // p
        x = images_to_tensor(
            torch, [img], (w, h), mean=self._mean, std=self._std, crop_wh=(gw * p, gh * p)
        )
        autocast = torch.autocast(
            device_type=self._device.type, dtype=self._dtype, enabled=self._dtype != torch.float32
        )
        with torch.inference_mode(), autocast:
            feats = self._features(x.to(self._device), gh, gw)
        arr = np.ascontiguousarray(feats.detach().float().cpu().numpy(), dtype=np.float32)
        if arr.ndim != 3 or arr.shape[:2] != (gh, gw):
            raise BackendError(
                f"model returned a feature grid of shape {arr.shape}, expected ({gh}, {gw}, d)"
            )
        if not np.all(np.isfinite(arr)):
            raise BackendError("model returned non-finite features (NaN or inf)")
        return FeatureMap(features=arr, stride_px=p * w0 / w, image_size=(w0, h0))

    def _features(self, x: Any, gh: int, gw: int) -> Any:
        """(1, 3, gh * p, gw * p) normalised image -> (gh, gw, d) tensor."""
        raise NotImplementedError


def check_feature_options(*, dtype: str, resolution: int | None) -> None:
    """Shared ``__post_init__`` checks of the feature adapter configs."""
    check_dtype_name(dtype)
    if resolution is not None and resolution < 1:
        raise ConfigError(
            f"resolution must be a positive longer-side length (or None), got {resolution}"
        )
