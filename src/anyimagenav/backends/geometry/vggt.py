"""VGGT (Wang et al., CVPR 2025) as a :class:`~anyimagenav.backends.GeometryBackend`.

VGGT is not on the package index: ``pip install
git+https://github.com/facebookresearch/vggt`` (see ``docs/backends.md``).
Upstream facts this adapter relies on (checked against facebookresearch/vggt
at commit 44b3afb, October 2025):

- ``VGGT.forward(images)`` takes ``(S, 3, H, W)`` or ``(B, S, 3, H, W)`` RGB in
  ``[0, 1]`` (normalised inside), H and W multiples of 14, and returns a dict
  with ``pose_enc (B, S, 9)``, ``depth (B, S, H, W, 1)``, ``depth_conf (B, S, H, W)``.
- ``pose_enc`` is ``[t (3), quaternion x, y, z, w (4), fov_h, fov_w]`` of the
  **camera-from-world** ``[R | t]`` (OpenCV axes); ``fy = (H/2) / tan(fov_h/2)``,
  ``fx = (W/2) / tan(fov_w/2)``, principal point ``(W/2, H/2)``.
  ``vggt.utils.pose_enc.pose_encoding_to_extri_intri`` decodes it; this
  adapter uses it when ``vggt`` is importable, and an equivalent decoder
  otherwise (injected models, tests).
- Upstream's pixel coordinates put pixel ``j`` at ``u = j`` (the unprojection
  in ``vggt/utils/geometry.py`` uses ``u = arange(W)``), so its principal point
  ``W/2`` is ``W/2 + 0.5`` in the library's convention (pixel centres at
  ``j + 0.5``): the adapter adds half a pixel to ``cx`` and ``cy``.
- Upstream's own preprocessing (``load_and_preprocess_images(mode="crop")``)
  fixes the **width** at 518, rounds the height to a multiple of 14 and
  centre-crops it to 518 when taller (portrait images); the adapter does the
  same with ``resolution`` for 518, maps intrinsics through the crop, and
  returns depth/confidence on the camera image with 0 outside the crop.
- ``VGGT.__init__(img_size=518, patch_size=14, embed_dim=1024,
  enable_camera=True, enable_point=True, enable_depth=True, enable_track=True)``:
  ``model_options`` are passed to it when building from ``weights_path``; a
  head switched off there is left out of the checkpoint's keys.
- The camera and depth heads run under ``torch.cuda.amp.autocast(enabled=False)``,
  which does nothing on the CPU; the adapter keeps them in float32 everywhere.
- The world frame is camera 0's (only approximately identity) at an
  arbitrary scale: the adapter re-anchors exactly to view 0.
- ``model.aggregator(images)`` returns ``(aggregated_tokens_list,
  patch_start_idx)``; each entry is ``(B, S, P, 2C)``, frame-attention half
  then global-attention half; patch tokens start at ``patch_start_idx``
  (1 camera + 4 register tokens = 5).
- ``aggregator.global_blocks[i].attn`` uses fused SDPA, so attention weights
  are recomputed from the outputs of its ``q_norm`` / ``k_norm`` as RobustVGGT
  does (its default layer is the last, 23).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import is_available, require
from anyimagenav.backends._adapter import TorchGeometryAdapter, TorchGeometryConfig
from anyimagenav.backends._multiview import InputPlan, RawMultiView
from anyimagenav.backends._scores import (
    QKCapture,
    capture_output,
    reference_attention_scores,
    reference_feature_scores,
)
from anyimagenav.backends._torch import (
    to_numpy,
    world_from_cam_from_extrinsics,
)
from anyimagenav.backends.base import GeometryView
from anyimagenav.errors import BackendError, ConfigError, ShapeError

__all__ = ["VGGTConfig", "VGGTGeometry", "decode_pose_encoding"]


@dataclass(frozen=True, slots=True)
class VGGTConfig(TorchGeometryConfig):
    """Options of :class:`VGGTGeometry` (the shared ones: :class:`TorchGeometryConfig`)."""

    resolution: int | None = 518
    """Model input **width** (a multiple of 14), as upstream's ``mode="crop"``: the height
    follows the aspect, rounded to a multiple of 14, and is centre-cropped to at most
    ``resolution``. None: the images as given."""
    max_frames: int | None = 24
    """Frame budget per forward pass (memory grows with frames); more views run in chunks that all include view 0. None: no budget."""
    attention_layer: int = -1
    """Index into ``aggregator.global_blocks`` whose attention gives the scores (RobustVGGT: the last)."""


def decode_pose_encoding(
    pose_enc: NDArray[np.float64], image_hw: tuple[int, int]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Decode VGGT's ``absT_quaR_FoV`` pose encoding (an equivalent of its own utility).

    The intrinsics are in upstream's pixel convention (principal point
    ``(W/2, H/2)``, pixel ``j`` at ``u = j``), exactly as upstream returns them.

    Args:
        pose_enc: (S, 9) ``[t, qx, qy, qz, qw, fov_h, fov_w]``.
        image_hw: (H, W) of the model input.

    Returns:
        (S, 3, 4) camera-from-world ``[R | t]`` and (S, 3, 3) intrinsics.
    """
    enc = np.asarray(pose_enc, dtype=np.float64)
    if enc.ndim != 2 or enc.shape[1] != 9:
        raise ShapeError("pose_enc", "(S, 9)", enc.shape)
    t, quat, fov_h, fov_w = enc[:, :3], enc[:, 3:7], enc[:, 7], enc[:, 8]
    norm = np.linalg.norm(quat, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise BackendError("VGGT pose encoding has a zero quaternion")
    x, y, z, w = (quat / norm).T  # scalar-last, as vggt.utils.rotation.quat_to_mat
    rot = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )
    ext = np.concatenate([rot, t[:, :, None]], axis=2)
    h, w_px = image_hw
    K = np.zeros((enc.shape[0], 3, 3))
    with np.errstate(divide="ignore"):  # fov = 0 gives fx = inf, as upstream's decoder does
        K[:, 0, 0] = (w_px / 2.0) / np.tan(fov_w / 2.0)
        K[:, 1, 1] = (h / 2.0) / np.tan(fov_h / 2.0)
    K[:, 0, 2] = w_px / 2.0
    K[:, 1, 2] = h / 2.0
    K[:, 2, 2] = 1.0
    return ext, K


class VGGTGeometry(TorchGeometryAdapter[VGGTConfig]):
    """VGGT multi-view registration with RobustVGGT's cross-view scores.

    Give either a built ``model`` (any module with VGGT's interface, e.g.
    ``vggt.models.vggt.VGGT`` with weights loaded) or ``weights_path`` (a local
    ``model.safetensors`` or directory; nothing is downloaded). A checkpoint
    of another size is built with ``model_options`` (keywords of
    ``VGGT.__init__``, e.g. ``{"embed_dim": 1024}``); ``{"enable_track": False,
    "enable_point": False}`` builds VGGT-1B without the two heads this adapter
    does not use (the checkpoint's keys for them are skipped).

    ``attention_scores[k]`` is the mean attention of view 0's patch queries on
    view k's patches at the chosen global layer; ``feature_scores[k]`` the mean
    cosine between view k's and view 0's global-half final patch tokens
    (paper Eq. 7 inputs). ``depth`` is VGGT's depth at the model scale,
    ``depth_confidence`` its ``depth_conf``; for portrait images, which are
    centre-cropped as upstream does, both are 0 outside the crop.

    Args:
        model: A built VGGT-like module, or None to build one from ``weights_path``.
        weights_path: Local weights file or directory (used when ``model`` is None).
        config: Options; keyword ``options`` override single fields.

    Raises:
        MissingDependencyError: torch (or, to build the model, ``vggt``) is missing.
        ConfigError: Neither or both of ``model`` / ``weights_path``; bad options.
        BackendError: The weights do not fit the model built from ``model_options``.
    """

    name = "vggt"
    model_label = "VGGT"
    extra = "vggt"
    weights_hint = ", e.g. from huggingface.co/facebook/VGGT-1B"
    _float32_heads = ("camera_head", "depth_head", "point_head")

    def _default_config(self) -> VGGTConfig:
        return VGGTConfig()

    def _build(self, cfg: VGGTConfig) -> Any:
        vggt_mod = require("vggt.models.vggt", extra="vggt", purpose="Building VGGT")
        return self._construct(vggt_mod.VGGT, cfg)

    def _prepare_state(self, state: dict[str, Any], model: Any) -> dict[str, Any]:
        # A head switched off with model_options (enable_track=False, ...) is None on the
        # model: drop its checkpoint keys, so the full VGGT-1B checkpoint still loads strictly.
        off = {k.split(".", 1)[0] for k in state if getattr(model, k.split(".", 1)[0], 0) is None}
        return {k: v for k, v in state.items() if k.split(".", 1)[0] not in off}

    def _check_model(self, model: Any, cfg: VGGTConfig) -> Any:
        if not hasattr(model, "aggregator"):
            raise ConfigError("model has no 'aggregator' (not a VGGT-like module)")
        blocks = getattr(model.aggregator, "global_blocks", None)
        if blocks is None or len(blocks) == 0:
            raise ConfigError("model.aggregator has no global_blocks")
        if not -len(blocks) <= cfg.attention_layer < len(blocks):
            raise ConfigError(
                f"attention_layer {cfg.attention_layer} out of range for {len(blocks)} global blocks"
            )
        return model

    def _setup(self) -> None:
        self._decode: Any = None
        if is_available("vggt.utils.pose_enc"):
            self._decode = require(
                "vggt.utils.pose_enc", extra="vggt", purpose="VGGT pose decoding"
            ).pose_encoding_to_extri_intri

    def _plan_input(self, views: Sequence[GeometryView]) -> InputPlan:
        """Upstream's ``mode="crop"``: width ``resolution``, height centre-cropped to it."""
        width = self.config.resolution
        if width is None:
            return super()._plan_input(views)
        h0, w0 = views[0].rgb.shape[:2]
        height = round(h0 * width / w0 / self.patch_size) * self.patch_size
        if height < self.patch_size:
            raise ShapeError(
                "views[0].rgb",
                f"an aspect ratio giving at least {self.patch_size} rows at width {width}",
                (h0, w0),
            )
        if height <= width:
            return InputPlan(resize_wh=(width, height))
        return InputPlan(
            resize_wh=(width, height), crop_xy=(0, (height - width) // 2), crop_wh=(width, width)
        )

    def _decode_poses(
        self, pose_enc: Any, hw: tuple[int, int]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self._decode is not None:
            ext, K = self._decode(pose_enc.float(), hw)
            return to_numpy(ext[0]), to_numpy(K[0])
        return decode_pose_encoding(to_numpy(pose_enc[0]), hw)

    def _run(self, images: Any) -> RawMultiView:
        torch = self._torch
        s, _, h, w = images.shape
        agg = self.model.aggregator
        attn = agg.global_blocks[self.config.attention_layer].attn
        with QKCapture(attn) as qk, capture_output(agg) as agg_out:
            preds = self.model(images[None])
        if not isinstance(preds, dict) or "pose_enc" not in preds:
            raise BackendError("VGGT returned no 'pose_enc' (is the camera head enabled?)")
        if "output" not in agg_out:
            raise BackendError("model.aggregator did not run during the forward pass")
        tokens_list, patch_start = agg_out["output"]
        final = tokens_list[-1]  # (B, S, P, 2C): frame half, then global half
        if final.ndim != 4 or final.shape[1] != s:
            raise BackendError(f"unexpected aggregated token shape {tuple(final.shape)}")
        c = final.shape[-1] // 2
        feature = reference_feature_scores(torch, final[0, :, patch_start:, c:])
        attention = reference_attention_scores(
            torch,
            qk.q,
            qk.k,
            n_views=s,
            tokens_per_view=int(final.shape[2]),
            patch_start=int(patch_start),
        )
        pose_enc = preds["pose_enc"]
        if tuple(pose_enc.shape) != (1, s, 9):
            raise BackendError(
                f"VGGT pose_enc has shape {tuple(pose_enc.shape)}, expected (1, {s}, 9)"
            )
        if not bool(torch.isfinite(pose_enc).all()):
            raise BackendError("model returned non-finite values (NaN or inf) in pose_enc")
        ext, K = self._decode_poses(pose_enc, (h, w))
        K = K.copy()
        K[:, 0, 2] += 0.5  # upstream's pixel j is at u = j; ours at j + 0.5
        K[:, 1, 2] += 0.5
        depth = conf = None
        if "depth" in preds:
            depth = to_numpy(preds["depth"][0, ..., 0]).astype(np.float32)
        if "depth_conf" in preds:
            conf = to_numpy(preds["depth_conf"][0]).astype(np.float32)
        return RawMultiView(
            world_from_cam=world_from_cam_from_extrinsics(ext),
            K=K,
            depth=depth,
            confidence=conf,
            attention=attention,
            feature=feature,
        )
