"""Depth-Anything-3 (ByteDance Seed, 2025) as a :class:`~anyimagenav.backends.GeometryBackend`.

Install: ``pip install --no-deps depth-anything-3`` plus ``anyimagenav[da3]``
(a plain install drags xformers and a CUDA torch). Apache-2.0 code; the
weights' licences differ per checkpoint (see ``docs/backends.md``). Facts this
adapter relies on (read in the installed ``depth_anything_3`` 0.1.1):

- The network (``DepthAnything3Net``, built with
  ``create_object(load_config(MODEL_REGISTRY[name]))``) takes ``(B, N, 3, H, W)``
  ImageNet-normalised images, H and W multiples of 14, and returns
  ``depth (B, N, H, W)``, ``depth_conf (B, N, H, W)``, ``extrinsics (B, N, 3, 4)``
  **camera-from-world** (its docstrings say 4x4; they are 3x4) and
  ``intrinsics (B, N, 3, 3)`` at the input size.
- The pose frame is the reference view's, chosen by ``ref_view_strategy``;
  this adapter passes ``"first"`` so view 0 is the reference and views keep
  their order (other strategies reorder views inside the backbone), then
  re-anchors exactly.
- Backbone blocks ``i >= alt_start`` with odd ``i`` attend across views
  (tokens ``(B, N * (1 + registers + patches), C)``); the last of them gives
  the attention scores (from ``attn.q_norm`` / ``attn.k_norm``: fused SDPA
  keeps no weights). The backbone returns, per output layer, ``(B, N, P, 2C)``
  patch tokens (local half, then the normalised global half); the last
  layer's global half gives the feature scores.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from anyimagenav._optional import require
from anyimagenav.backends._torch import (
    IMAGENET_MEAN,
    IMAGENET_STD,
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
from anyimagenav.errors import BackendError, ConfigError, format_choices

__all__ = ["DepthAnything3Config", "DepthAnything3Geometry"]


@dataclass(frozen=True, slots=True)
class DepthAnything3Config:
    """Options of :class:`DepthAnything3Geometry`."""

    device: str = "cpu"
    """Torch device string."""
    dtype: str = "float32"
    """Autocast dtype: ``"float32"`` (off), ``"float16"`` or ``"bfloat16"``."""
    model_name: str = "da3-large"
    """Preset in ``depth_anything_3.registry.MODEL_REGISTRY`` to build (``da3-small/base/large/giant``)."""
    resolution: int | None = 504
    """Longer image side fed to the model (a multiple of 14; upstream's ``process_res``). None: as given."""
    max_frames: int | None = 32
    """Frame budget per forward pass; more views run in chunks that all include view 0. None: no budget."""
    use_ray_pose: bool = False
    """Poses from the ray head instead of the camera decoder (upstream option)."""
    allow_random_weights: bool = False
    """Build ``model_name`` with random weights when no ``weights_path`` is given (tests, benchmarks)."""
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
        if not self.model_name:
            raise ConfigError("model_name must be a non-empty preset name")


def _build_net(name: str) -> Any:
    cfg_mod = require("depth_anything_3.cfg", extra="da3", purpose="Building Depth-Anything-3")
    reg = require("depth_anything_3.registry", extra="da3", purpose="Building Depth-Anything-3")
    if name not in reg.MODEL_REGISTRY:
        raise ConfigError(
            f"unknown Depth-Anything-3 preset {name!r}; available: "
            f"{format_choices(list(reg.MODEL_REGISTRY))}"
        )
    return cfg_mod.create_object(cfg_mod.load_config(reg.MODEL_REGISTRY[name]))


class DepthAnything3Geometry(TorchGeometryAdapter):
    """Depth-Anything-3 multi-view poses and depth, re-anchored to view 0, with scores.

    Give a built ``model`` (a ``DepthAnything3Net``, or the
    ``depth_anything_3.api.DepthAnything3`` wrapper, whose ``.model`` is used),
    or ``weights_path`` (a local ``model.safetensors`` of the ``model_name``
    preset; nothing is downloaded), or neither with
    ``allow_random_weights=True`` (random weights: for tests and timing only).

    Args:
        model: A built network, or None.
        weights_path: Local weights file or directory (used when ``model`` is None).
        config: Options; keyword ``options`` override single fields.

    Raises:
        MissingDependencyError: torch or ``depth_anything_3`` is missing (extra ``da3``).
        ConfigError: Conflicting model sources, an unknown preset, bad options.
        BackendError: The weights do not fit the preset.
    """

    name = "da3"
    _mean = IMAGENET_MEAN
    _std = IMAGENET_STD

    def __init__(
        self,
        model: Any = None,
        *,
        weights_path: str | Path | None = None,
        config: DepthAnything3Config | None = None,
        **options: Any,
    ) -> None:
        cfg: DepthAnything3Config = config_with_options(DepthAnything3Config(), config, options)
        torch = require("torch", extra="da3", purpose="The Depth-Anything-3 geometry backend")
        if model is not None and weights_path is not None:
            raise ConfigError("pass either `model` or `weights_path`, not both")
        if model is None:
            if weights_path is None and not cfg.allow_random_weights:
                raise ConfigError(
                    "DepthAnything3Geometry needs `model` or `weights_path` (a local "
                    "model.safetensors of the preset; nothing is downloaded), or "
                    "allow_random_weights=True for tests"
                )
            model = _build_net(cfg.model_name)
            if weights_path is not None:
                state = load_weights(weights_path, sha256=cfg.weights_sha256)
                # Hub checkpoints hold the API wrapper's state: strip its "model." prefix.
                if state and all(k.startswith("model.") for k in state):
                    state = {k[len("model.") :]: v for k, v in state.items()}
                try:
                    model.load_state_dict(state)
                except RuntimeError as exc:
                    raise BackendError(f"weights do not fit {cfg.model_name!r}: {exc}") from exc
        if not hasattr(model, "backbone") and hasattr(model, "model"):
            model = model.model  # the API wrapper
        vit = getattr(getattr(model, "backbone", None), "pretrained", None)
        if vit is None or not hasattr(vit, "blocks"):
            raise ConfigError("model is not a DepthAnything3Net (no backbone.pretrained.blocks)")
        alt = int(getattr(vit, "alt_start", -1))
        cross = [i for i in range(len(vit.blocks)) if alt != -1 and i >= alt and i % 2 == 1]
        if not cross:
            raise ConfigError(
                "this Depth-Anything-3 model has no cross-view layers (a monocular preset?)"
            )
        if getattr(model, "cam_dec", None) is None and not cfg.use_ray_pose:
            raise ConfigError(
                "this Depth-Anything-3 model has no camera decoder; use a multi-view preset "
                "or use_ray_pose=True"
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
        self._vit = vit
        self._cross_index = cross[-1]

    def _run(self, images: Any) -> RawMultiView:
        torch = self._torch
        s, _, h, w = (int(d) for d in images.shape)
        vit = self._vit
        with (
            QKCapture(vit.blocks[self._cross_index].attn) as qk,
            capture_output(self.model.backbone) as bb,
        ):
            out = self.model(
                images[None],
                None,
                None,
                export_feat_layers=[],
                infer_gs=False,
                use_ray_pose=self.config.use_ray_pose,
                ref_view_strategy="first",
            )
        for key in ("extrinsics", "intrinsics", "depth"):
            if key not in out:
                raise BackendError(f"Depth-Anything-3 returned no '{key}'")
        ext = out["extrinsics"]
        if tuple(ext.shape[:2]) != (1, s) or tuple(ext.shape[2:]) not in ((3, 4), (4, 4)):
            raise BackendError(f"extrinsics have shape {tuple(ext.shape)}, expected (1, {s}, 3, 4)")
        ext_np = to_numpy(ext[0])
        if not np.all(np.isfinite(ext_np)):
            raise BackendError("model returned non-finite values (NaN or inf) in extrinsics")
        feats = bb["output"][0]  # per output layer: (patch tokens, camera token)
        last = feats[-1][0]  # (B, N, patches, C or 2C)
        c = int(vit.embed_dim)
        glob = last[0, ..., c:] if last.shape[-1] == 2 * c else last[0]
        n_special = 1 + int(getattr(vit, "num_register_tokens", 0))
        attention = reference_attention_scores(
            torch,
            qk.q,
            qk.k,
            n_views=s,
            tokens_per_view=n_special + (h // 14) * (w // 14),
            patch_start=n_special,
        )
        depth = to_numpy(out["depth"][0]).astype(np.float32)
        if depth.ndim == 4:  # (N, H, W, 1) in some presets
            depth = depth[..., 0]
        conf = None
        if "depth_conf" in out:
            conf = to_numpy(out["depth_conf"][0]).astype(np.float32)
        return RawMultiView(
            world_from_cam=world_from_cam_from_extrinsics(ext_np),
            K=to_numpy(out["intrinsics"][0]),
            depth=depth,
            confidence=conf,
            attention=attention,
            feature=reference_feature_scores(torch, glob),
        )
