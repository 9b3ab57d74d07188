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
  ``fx = (W/2) / tan(fov_w/2)``, principal point at the image centre.
  ``vggt.utils.pose_enc.pose_encoding_to_extri_intri`` decodes it; this
  adapter uses it when ``vggt`` is importable, and an equivalent decoder
  otherwise (injected models, tests).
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

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import is_available, require
from anyimagenav.backends._torch import (
    QKCapture,
    RawMultiView,
    TorchGeometryAdapter,
    capture_output,
    check_common_options,
    config_with_options,
    reference_attention_scores,
    reference_feature_scores,
    to_numpy,
    world_from_cam_from_extrinsics,
)
from anyimagenav.backends.weights import load_weights
from anyimagenav.errors import BackendError, ConfigError, ShapeError

__all__ = ["VGGTConfig", "VGGTGeometry", "decode_pose_encoding"]


@dataclass(frozen=True, slots=True)
class VGGTConfig:
    """Options of :class:`VGGTGeometry`."""

    device: str = "cpu"
    """Torch device string (``"cpu"``, ``"cuda"``, ``"cuda:1"``)."""
    dtype: str = "float32"
    """Autocast dtype: ``"float32"`` (off), ``"float16"`` or ``"bfloat16"`` (upstream uses bf16 on Ampere+)."""
    resolution: int | None = 518
    """Longer image side fed to the model (a multiple of 14; upstream uses width 518). None: as given."""
    max_frames: int | None = 24
    """Frame budget per forward pass (memory grows with frames); more views run in chunks that all include view 0. None: no budget."""
    attention_layer: int = -1
    """Index into ``aggregator.global_blocks`` whose attention gives the scores (RobustVGGT: the last)."""
    weights_sha256: str | None = None
    """Expected SHA-256 of the weights file, verified before loading."""

    def __post_init__(self) -> None:
        check_common_options(
            dtype=self.dtype,
            resolution=self.resolution,
            max_pixels=None,
            max_frames=self.max_frames,
            multiple=14,
        )


def decode_pose_encoding(
    pose_enc: NDArray[np.float64], image_hw: tuple[int, int]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Decode VGGT's ``absT_quaR_FoV`` pose encoding (an equivalent of its own utility).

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
    K[:, 0, 0] = (w_px / 2.0) / np.tan(fov_w / 2.0)
    K[:, 1, 1] = (h / 2.0) / np.tan(fov_h / 2.0)
    K[:, 0, 2] = w_px / 2.0
    K[:, 1, 2] = h / 2.0
    K[:, 2, 2] = 1.0
    return ext, K


class VGGTGeometry(TorchGeometryAdapter):
    """VGGT multi-view registration with RobustVGGT's cross-view scores.

    Give either a built ``model`` (any module with VGGT's interface, e.g.
    ``vggt.models.vggt.VGGT`` with weights loaded) or ``weights_path`` (a local
    ``model.safetensors`` or directory; nothing is downloaded).

    ``attention_scores[k]`` is the mean attention of view 0's patch queries on
    view k's patches at the chosen global layer; ``feature_scores[k]`` the mean
    cosine between view k's and view 0's global-half final patch tokens
    (paper Eq. 7 inputs). ``depth`` is VGGT's depth at the model scale,
    ``depth_confidence`` its ``depth_conf``.

    Args:
        model: A built VGGT-like module, or None to build one from ``weights_path``.
        weights_path: Local weights file or directory (used when ``model`` is None).
        config: Options; keyword ``options`` override single fields.

    Raises:
        MissingDependencyError: torch (or, to build the model, ``vggt``) is missing.
        ConfigError: Neither or both of ``model`` / ``weights_path``; bad options.
    """

    name = "vggt"

    def __init__(
        self,
        model: Any = None,
        *,
        weights_path: str | Path | None = None,
        config: VGGTConfig | None = None,
        **options: Any,
    ) -> None:
        cfg: VGGTConfig = config_with_options(VGGTConfig(), config, options)
        torch = require("torch", extra="vggt", purpose="The VGGT geometry backend")
        if (model is None) == (weights_path is None):
            raise ConfigError(
                "VGGTGeometry needs exactly one of `model` (a built VGGT) or `weights_path` "
                "(a local model.safetensors, e.g. from huggingface.co/facebook/VGGT-1B; "
                "nothing is downloaded)"
            )
        if model is None:
            vggt_mod = require("vggt.models.vggt", extra="vggt", purpose="Building VGGT")
            model = vggt_mod.VGGT()
            state = load_weights(weights_path, sha256=cfg.weights_sha256)  # type: ignore[arg-type]
            try:
                model.load_state_dict(state)
            except RuntimeError as exc:
                raise BackendError(f"weights do not fit VGGT: {exc}") from exc
        for attr in ("aggregator",):
            if not hasattr(model, attr):
                raise ConfigError(f"model has no '{attr}' (not a VGGT-like module)")
        blocks = getattr(model.aggregator, "global_blocks", None)
        if blocks is None or len(blocks) == 0:
            raise ConfigError("model.aggregator has no global_blocks")
        if not -len(blocks) <= cfg.attention_layer < len(blocks):
            raise ConfigError(
                f"attention_layer {cfg.attention_layer} out of range for {len(blocks)} global blocks"
            )
        super().__init__(
            torch,
            model,
            device=cfg.device,
            dtype=cfg.dtype,
            resolution=cfg.resolution,
            max_pixels=None,
            max_frames=cfg.max_frames,
        )
        self.config = cfg
        self._decode: Any = None
        if is_available("vggt.utils.pose_enc"):
            self._decode = require(
                "vggt.utils.pose_enc", extra="vggt", purpose="VGGT pose decoding"
            ).pose_encoding_to_extri_intri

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
