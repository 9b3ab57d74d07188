"""Multi-view runs of the neural geometry adapters: input plan, chunks, result (internal).

:class:`InputPlan` says how the camera images become the model input (one
resample, then a crop window); :func:`plan_chunks` / :func:`merge_chunks` split
views over several forward passes that all carry view 0 and put them back at
one scale; :func:`finish_prediction` turns the merged run into a validated
:class:`~anyimagenav.backends.base.MultiViewPrediction` in the camera images'
pixels. Conventions as in ``docs/conventions.md``: pixel ``(row i, col j)`` has
its centre at ``(u, v) = (j + 0.5, i + 0.5)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.backends._torch import intrinsics_from_K, orthonormalize_poses, reanchor_to_view0
from anyimagenav.backends.base import GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ConfigError
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "InputPlan",
    "RawMultiView",
    "check_finite_output",
    "finish_prediction",
    "merge_chunks",
    "plan_chunks",
]


@dataclass(frozen=True, slots=True)
class InputPlan:
    """How every view becomes the model input: resample to ``resize_wh``, then crop.

    The crop window is ``crop_wh`` pixels whose top-left pixel is ``crop_xy``,
    both in resampled pixels; without a crop it is the whole resampled image.
    A model-input pixel centre ``(u', v')`` is the resampled pixel centre
    ``(u' + x0, v' + y0)``, which is the camera pixel centre
    ``((u' + x0) W / W_r, (v' + y0) H / H_r)``.
    """

    resize_wh: tuple[int, int]
    """(W_r, H_r) every view is resampled to."""
    crop_xy: tuple[int, int] = (0, 0)
    """(x0, y0): top-left pixel of the crop window in the resampled image."""
    crop_wh: tuple[int, int] | None = None
    """(W', H') of the crop window (the model input); None: no crop."""

    @property
    def model_wh(self) -> tuple[int, int]:
        """(W', H') of the model input."""
        return self.resize_wh if self.crop_wh is None else self.crop_wh

    @property
    def cropped(self) -> bool:
        """Whether the model sees less than the whole resampled image."""
        return self.model_wh != self.resize_wh

    def intrinsics_to_camera(
        self, K: NDArray[np.float64], camera_wh: tuple[int, int]
    ) -> CameraIntrinsics:
        """3x3 intrinsics at the model input -> intrinsics of a ``camera_wh`` camera image.

        Raises:
            BackendError: Non-finite or non-positive focal lengths.
        """
        k = np.array(K, dtype=np.float64, copy=True)
        if k.shape == (3, 3):
            k[0, 2] += self.crop_xy[0]
            k[1, 2] += self.crop_xy[1]
        return intrinsics_from_K(k, self.resize_wh, camera_wh)


@dataclass
class RawMultiView:
    """One model run over a set of views, already in our conventions (internal).

    Poses are ``world_from_cam`` re-anchored to the run's first view (which is
    always the global view 0), intrinsics are 3x3 at the model input size in
    the library's pixel-centre convention.
    """

    world_from_cam: NDArray[np.float64]
    K: NDArray[np.float64]
    depth: NDArray[np.float32] | None = None
    confidence: NDArray[np.float32] | None = None
    attention: NDArray[np.float64] | None = None
    feature: NDArray[np.float64] | None = None
    valid: NDArray[np.bool_] | None = None
    """(S,) False where the model could not pose a view (its pose and K are then unused)."""
    extras: dict[str, object] = field(default_factory=dict)


def check_finite_output(name: str, arr: NDArray[Any] | None) -> None:
    """Raise BackendError if a model output holds NaN or inf."""
    if arr is not None and not np.all(np.isfinite(arr)):
        raise BackendError(f"model returned non-finite values (NaN or inf) in {name}")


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
    valid = np.ones(n_views, bool)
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
            if res.valid is not None:
                valid[view] = bool(res.valid[local])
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
        valid=valid,
        extras={"chunks": [list(c) for c in chunks], "chunk_scales": scales},
    )
    return merged, scales


def finish_prediction(
    torch: Any,
    raw: RawMultiView,
    views: Sequence[GeometryView],
    plan: InputPlan,
    extras: dict[str, object],
) -> MultiViewPrediction:
    """Turn a merged raw run into a validated :class:`MultiViewPrediction`.

    Checks finiteness (NaN from the model -> BackendError), re-anchors to
    view 0, projects rotations onto SO(3) (fp16 output is slightly non-rigid),
    maps intrinsics from the model input through the plan's crop and resample
    to each view's size, and maps depth/confidence back to the camera image
    when all views share one size (0 outside a crop window).

    A view the model could not pose (``raw.valid`` False, or intrinsics with
    a non-positive focal length) gets ``pose_valid`` False, the identity pose
    and, for intrinsics, its own when the view has them, else view 0's
    (rescaled); its index is listed in ``extras["invalid_views"]``.

    Raises:
        BackendError: Non-finite output, wrong shapes, or view 0 (the
            reference) could not be posed.
    """
    n = len(views)
    for name in ("world_from_cam", "K", "depth", "confidence", "attention", "feature"):
        check_finite_output(name, getattr(raw, name))
    if raw.world_from_cam.shape != (n, 4, 4):
        raise BackendError(
            f"model returned poses of shape {raw.world_from_cam.shape}, expected ({n}, 4, 4)"
        )
    valid = np.ones(n, bool) if raw.valid is None else np.array(raw.valid, bool)
    intr: list[CameraIntrinsics | None] = []
    reasons: dict[int, str] = {}
    for i, v in enumerate(views):
        camera_wh = (v.rgb.shape[1], v.rgb.shape[0])
        k: CameraIntrinsics | None = None
        if valid[i]:
            try:
                k = plan.intrinsics_to_camera(raw.K[i], camera_wh)
            except BackendError as exc:
                valid[i] = False
                reasons[i] = str(exc)
        intr.append(k)
    k0 = intr[0]
    if not valid[0] or k0 is None:
        raise BackendError(
            "the model could not pose the reference view 0: "
            + reasons.get(0, "its output gives no pinhole camera (no usable intrinsics fit)")
        )
    intrinsics = tuple(
        k if k is not None else (v.intrinsics or k0.scaled(v.rgb.shape[1], v.rgb.shape[0]))
        for k, v in zip(intr, views)
    )
    poses, change = orthonormalize_poses(raw.world_from_cam)
    poses = reanchor_to_view0(poses)
    poses[~valid] = np.eye(4)
    sizes = {(v.rgb.shape[1], v.rgb.shape[0]) for v in views}
    depth, conf = raw.depth, raw.confidence
    depth_wh = plan.model_wh
    if len(sizes) == 1 and depth is not None:
        target = next(iter(sizes))
        if plan.cropped:
            depth = _maps_to_camera(torch, depth, plan, target)
            conf = None if conf is None else _maps_to_camera(torch, conf, plan, target)
            depth_wh = target
        else:
            if target != (depth.shape[2], depth.shape[1]):
                depth = _resize_maps(torch, depth, target)
                conf = None if conf is None else _resize_maps(torch, conf, target)
            depth_wh = target
    out_extras: dict[str, object] = dict(raw.extras)
    out_extras.update(extras)
    out_extras["model_input_size"] = plan.model_wh
    if plan.cropped:
        out_extras["model_resize"] = plan.resize_wh
        out_extras["model_crop_xy"] = plan.crop_xy
    out_extras["depth_image_size"] = depth_wh
    out_extras["rotation_repair"] = change
    if not valid.all():
        out_extras["invalid_views"] = [int(i) for i in np.flatnonzero(~valid)]
        if reasons:
            out_extras["invalid_reasons"] = reasons
    return MultiViewPrediction(
        world_from_cam=poses,
        intrinsics=intrinsics,
        frame="view0",
        pose_valid=valid,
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


def _maps_to_camera(
    torch: Any, maps: NDArray[Any], plan: InputPlan, target_wh: tuple[int, int]
) -> NDArray[np.float32]:
    """(N, H', W') maps on the crop window -> (N, H, W) camera maps, 0 outside the window.

    Each camera pixel centre is mapped to the model input (see
    :class:`InputPlan`) and sampled bilinearly (clamped at the window's edge
    pixels, as ``interpolate`` does); pixels whose centre falls outside the
    window get 0 (invalid depth, no confidence).
    """
    w, h = target_wh
    rw, rh = plan.resize_wh
    mw, mh = plan.model_wh
    x0, y0 = plan.crop_xy
    u = (np.arange(w) + 0.5) * (rw / w) - x0  # model-input x of each camera column centre
    v = (np.arange(h) + 0.5) * (rh / h) - y0
    inside = ((v >= 0) & (v < mh))[:, None] & ((u >= 0) & (u < mw))[None, :]
    gx = np.broadcast_to((2.0 * u / mw - 1.0)[None, :], (h, w))
    gy = np.broadcast_to((2.0 * v / mh - 1.0)[:, None], (h, w))
    grid = torch.from_numpy(np.stack([gx, gy], -1).astype(np.float32))[None]
    src = torch.from_numpy(np.ascontiguousarray(maps, dtype=np.float32))[:, None]
    out = torch.nn.functional.grid_sample(
        src,
        grid.expand(src.shape[0], -1, -1, -1),
        mode="bilinear",
        padding_mode="border",
        align_corners=False,
    )
    arr = np.asarray(out[:, 0].numpy(), dtype=np.float32)
    arr[:, ~inside] = 0.0
    return arr
