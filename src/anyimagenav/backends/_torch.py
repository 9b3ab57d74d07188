"""Torch helpers shared by the neural adapters (internal).

Devices and dtypes, input sizes and image batches, pose and intrinsics
conversions, float32 heads under autocast. The adapter base classes that use
them live in :mod:`anyimagenav.backends._adapter`, the multi-view chunking and
assembling in :mod:`anyimagenav.backends._multiview`, attention capture and
RobustVGGT's cross-view scores in :mod:`anyimagenav.backends._scores`.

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
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.backends.base import GeometryView
from anyimagenav.errors import BackendError, ConfigError, ShapeError
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "DTYPES",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "check_dtype_name",
    "check_rgb",
    "check_views",
    "fit_patch_grid",
    "fit_to_multiple",
    "float32_modules",
    "images_to_tensor",
    "intrinsics_from_K",
    "orthonormalize_poses",
    "reanchor_to_view0",
    "recover_intrinsics_from_points",
    "resolve_device",
    "resolve_dtype",
    "to_numpy",
    "world_from_cam_from_extrinsics",
]

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

DTYPES: tuple[str, ...] = ("float32", "float16", "bfloat16")
"""Names accepted by the adapters' ``dtype`` option (autocast dtypes; float32 = off)."""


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
    if dtype not in DTYPES:
        raise ConfigError(f"dtype must be one of {DTYPES}, got {dtype!r}")
    return getattr(torch, dtype)


def check_dtype_name(dtype: str) -> None:
    """Raise ConfigError unless ``dtype`` is a supported name (for config checks)."""
    if dtype not in DTYPES:
        raise ConfigError(f"dtype must be one of {DTYPES}, got {dtype!r}")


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
    crop_xy: tuple[int, int] = (0, 0),
) -> Any:
    """Stack uint8 (H, W, 3) images into a float32 (N, 3, H', W') tensor.

    Pixels go to [0, 1], are resampled to ``size_wh`` (antialiased bilinear,
    ``align_corners=False``, which matches the pixel-centre convention), then
    optionally cropped to the ``crop_wh`` window whose top-left pixel is
    ``crop_xy`` (in resampled pixels) and normalised with ``(x - mean) / std``.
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
        x0, y0 = crop_xy
        batch = batch[..., y0 : y0 + crop_wh[1], x0 : x0 + crop_wh[0]]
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


# ---------------------------------------------------------- precision ---


@contextmanager
def float32_modules(torch: Any, modules: Sequence[Any], device_type: str) -> Iterator[None]:
    """Run ``modules`` in float32 with autocast off, whatever the surrounding autocast.

    Upstream VGGT and Pi3 turn autocast off around their prediction heads
    with ``torch.cuda.amp.autocast(enabled=False)`` / ``device_type="cuda"``,
    which does nothing on the CPU: under CPU autocast their heads ran in
    bfloat16 (Pi3's camera head then fails in ``lu_cpu``). This does the same
    on every device: a forward pre-hook casts the module's floating-point
    tensor inputs to float32 and enters ``torch.autocast(device_type,
    enabled=False)``; the forward hook leaves it. The hooks are removed on exit.
    """

    def to_float(obj: Any) -> Any:
        if isinstance(obj, torch.Tensor):
            return obj.float() if obj.is_floating_point() else obj
        if isinstance(obj, (list, tuple)):
            return type(obj)(to_float(o) for o in obj)
        if isinstance(obj, dict):
            return {k: to_float(v) for k, v in obj.items()}
        return obj

    contexts: list[Any] = []

    def enter(_module: Any, args: Any, kwargs: Any) -> tuple[Any, Any]:
        ctx = torch.autocast(device_type=device_type, enabled=False)
        ctx.__enter__()
        contexts.append(ctx)
        return to_float(args), to_float(kwargs)

    def leave(_module: Any, _args: Any, _output: Any) -> None:
        if contexts:
            contexts.pop().__exit__(None, None, None)

    handles = []
    for m in modules:
        handles.append(m.register_forward_pre_hook(enter, with_kwargs=True))
        handles.append(m.register_forward_hook(leave))
    try:
        yield
    finally:
        for h in handles:
            h.remove()
        while contexts:  # a head that raised never reached its forward hook
            contexts.pop().__exit__(None, None, None)
