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
- The camera-decoder path decodes ``cx = W/2, cy = H/2``
  (``model/utils/transform.py``, as VGGT's, where pixel ``j`` is at ``u = j``):
  the adapter adds half a pixel to put it in the library's convention (pixel
  centres at ``j + 0.5``). The ray-pose path (``use_ray_pose=True``) is already
  in the library's convention and is passed through.
- Its heads run under ``torch.autocast(device_type=x.device.type,
  enabled=False)``: float32 on every device already.
- The ``depth_anything_3.api.DepthAnything3`` wrapper imports its export and
  alignment code at import time and needs more than the ``da3`` extra (see
  ``docs/backends.md``); the adapter never imports it, builds only the
  network (``DepthAnything3Net``), and accepts a wrapper the caller built.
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
from typing import Any

import numpy as np

from anyimagenav._optional import require
from anyimagenav.backends._adapter import TorchGeometryAdapter, TorchGeometryConfig
from anyimagenav.backends._multiview import RawMultiView
from anyimagenav.backends._scores import (
    QKCapture,
    capture_output,
    reference_attention_scores,
    reference_feature_scores,
)
from anyimagenav.backends._torch import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    to_numpy,
    world_from_cam_from_extrinsics,
)
from anyimagenav.errors import BackendError, ConfigError, format_choices

__all__ = ["WRAPPER_REQUIREMENTS", "DepthAnything3Config", "DepthAnything3Geometry"]

WRAPPER_REQUIREMENTS: tuple[str, ...] = (
    "pillow",
    "huggingface-hub",
    "opencv-python",
    "imageio",
    "matplotlib",
    "tqdm",
    "torchvision",
    "trimesh",
    "moviepy==1.0.3",
    "pycolmap",
    "evo",
    "plyfile",
)
"""What importing ``depth_anything_3.api`` needs beyond the ``da3`` extra (read in 0.1.1)."""


@dataclass(frozen=True, slots=True)
class DepthAnything3Config(TorchGeometryConfig):
    """Options of :class:`DepthAnything3Geometry` (the shared ones: :class:`TorchGeometryConfig`)."""

    resolution: int | None = 504
    """Longer image side fed to the model (a multiple of 14; upstream's ``process_res``). None: as given."""
    model_name: str = "da3-large"
    """Preset in ``depth_anything_3.registry.MODEL_REGISTRY`` to build (``da3-small/base/large/giant``);
    ``model_options`` are merged into its config (nested mapping, e.g. ``{"net": {"out_layers": [...]}}``)."""
    use_ray_pose: bool = False
    """Poses from the ray head instead of the camera decoder (upstream option)."""
    allow_random_weights: bool = False
    """Build ``model_name`` with random weights when no ``weights_path`` is given (tests, benchmarks)."""

    def __post_init__(self) -> None:
        TorchGeometryConfig.__post_init__(self)
        if not self.model_name:
            raise ConfigError("model_name must be a non-empty preset name")


def _cross_view_blocks(vit: Any) -> list[int]:
    """Backbone blocks that attend across views: ``i >= alt_start`` with odd ``i``."""
    alt = int(getattr(vit, "alt_start", -1))
    return [i for i in range(len(vit.blocks)) if alt != -1 and i >= alt and i % 2 == 1]


class DepthAnything3Geometry(TorchGeometryAdapter[DepthAnything3Config]):
    """Depth-Anything-3 multi-view poses and depth, re-anchored to view 0, with scores.

    Give a built ``model`` (a ``DepthAnything3Net``, or the
    ``depth_anything_3.api.DepthAnything3`` wrapper, whose ``.model`` is used;
    importing the wrapper needs :data:`WRAPPER_REQUIREMENTS` on top of the
    ``da3`` extra), or ``weights_path`` (a local ``model.safetensors`` of the
    ``model_name`` preset, e.g. ``model_name="da3-small"`` for a small
    checkpoint; nothing is downloaded), or neither with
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
    model_label = "Depth-Anything-3"
    extra = "da3"
    size_options = "model_name / model_options"
    _mean = IMAGENET_MEAN
    _std = IMAGENET_STD

    def _default_config(self) -> DepthAnything3Config:
        return DepthAnything3Config()

    def _builds_without_weights(self, cfg: DepthAnything3Config) -> bool:
        return cfg.allow_random_weights

    def _no_weights_hint(self) -> str:
        return ", or neither with allow_random_weights=True for tests"

    def _build_label(self, cfg: DepthAnything3Config) -> str:
        opts = dict(cfg.model_options)
        return f"Depth-Anything-3 preset {cfg.model_name!r}" + (
            f" with model_options={opts}" if opts else ""
        )

    def _build(self, cfg: DepthAnything3Config) -> Any:
        cfg_mod = require("depth_anything_3.cfg", extra="da3", purpose="Building Depth-Anything-3")
        reg = require("depth_anything_3.registry", extra="da3", purpose="Building Depth-Anything-3")
        if cfg.model_name not in reg.MODEL_REGISTRY:
            raise ConfigError(
                f"unknown Depth-Anything-3 preset {cfg.model_name!r}; available: "
                f"{format_choices(list(reg.MODEL_REGISTRY))}"
            )
        net_cfg = cfg_mod.load_config(reg.MODEL_REGISTRY[cfg.model_name])
        if cfg.model_options:
            omegaconf = require("omegaconf", extra="da3", purpose="Depth-Anything-3 presets")
            net_cfg = omegaconf.OmegaConf.merge(
                net_cfg, omegaconf.OmegaConf.create(dict(cfg.model_options))
            )
        try:
            return cfg_mod.create_object(net_cfg)
        except (TypeError, KeyError, ValueError, AttributeError) as exc:
            if not cfg.model_options:
                raise
            raise ConfigError(
                f"model_options {dict(cfg.model_options)} do not make a valid "
                f"{cfg.model_name!r} network: {exc}"
            ) from exc

    def _prepare_state(self, state: dict[str, Any], model: Any) -> dict[str, Any]:
        # Hub checkpoints hold the API wrapper's state: strip its "model." prefix.
        if state and all(k.startswith("model.") for k in state):
            return {k[len("model.") :]: v for k, v in state.items()}
        return state

    def _check_model(self, model: Any, cfg: DepthAnything3Config) -> Any:
        if not hasattr(model, "backbone") and hasattr(model, "model"):
            model = model.model  # the API wrapper
        vit = getattr(getattr(model, "backbone", None), "pretrained", None)
        if vit is None or not hasattr(vit, "blocks"):
            raise ConfigError("model is not a DepthAnything3Net (no backbone.pretrained.blocks)")
        if not _cross_view_blocks(vit):
            raise ConfigError(
                "this Depth-Anything-3 model has no cross-view layers (a monocular preset?)"
            )
        if getattr(model, "cam_dec", None) is None and not cfg.use_ray_pose:
            raise ConfigError(
                "this Depth-Anything-3 model has no camera decoder; use a multi-view preset "
                "or use_ray_pose=True"
            )
        return model

    def _setup(self) -> None:
        self._vit = self.model.backbone.pretrained
        self._cross_index = _cross_view_blocks(self._vit)[-1]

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
        K = to_numpy(out["intrinsics"][0])
        if not self.config.use_ray_pose:
            K = K.copy()
            K[:, 0, 2] += 0.5  # the camera decoder's pixel j is at u = j; ours at j + 0.5
            K[:, 1, 2] += 0.5
        return RawMultiView(
            world_from_cam=world_from_cam_from_extrinsics(ext_np),
            K=K,
            depth=depth,
            confidence=conf,
            attention=attention,
            feature=reference_feature_scores(torch, glob),
        )
