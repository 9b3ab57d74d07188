"""Pi3 (Wang et al., 2025) as a :class:`~anyimagenav.backends.GeometryBackend`.

Pi3 is not on the package index: ``pip install git+https://github.com/yyfz/Pi3``
(BSD-3 code; CC BY-NC 4.0 weights, non-commercial). Upstream facts this
adapter relies on (checked against yyfz/Pi3 at commit 9fa3ddb, May 2026):

- ``Pi3.forward(imgs)`` takes ``(B, N, 3, H, W)`` RGB in ``[0, 1]`` (ImageNet
  normalisation inside), H and W multiples of 14, and returns a dict with
  ``camera_poses (B, N, 4, 4)`` **camera-to-world** (OpenCV axes),
  ``local_points (B, N, H, W, 3)`` in each camera's frame (z = depth),
  ``points (B, N, H, W, 3)`` in the model world and ``conf (B, N, H, W, 1)``,
  a **logit** (upstream masks with ``sigmoid(conf) > 0.1``).
- Pi3 is permutation-equivariant: it has no reference view and its world
  frame is arbitrary, so the adapter re-anchors to view 0.
- It predicts no intrinsics: they are recovered by least squares from
  ``local_points`` (pixel centres at ``j + 0.5``), as Pi3X's
  ``recover_intrinsic_from_rays_d`` does from rays.
- ``model.decoder`` alternates frame attention (even blocks, tokens
  ``(B N, hw, C)``) and global attention (odd blocks, ``(B, N hw, C)``); each
  view has ``patch_start_idx = 5`` register tokens before its patches.
  The odd blocks are the cross-view layers: attention scores come from the
  last odd block's ``attn.q_norm`` / ``attn.k_norm`` (fused SDPA keeps no
  weights), feature scores from its output tokens.
- Pi3X (``pi3.models.pi3x.Pi3X``) has the same outputs and decoder layout.
- ``Pi3.__init__(pos_type="rope100", decoder_size="large")`` and
  ``Pi3X.__init__(ckpt=None, use_multimodal=True)``: ``variant`` picks the
  class and ``model_options`` are its keywords when building from
  ``weights_path``. (Pi3's ``decoder_size="small"`` / ``"base"`` build but do
  not run: the 1024-wide encoder tokens are concatenated with narrower
  register tokens without a projection; checked here with the real class.)
- The point, confidence and camera heads run under
  ``torch.amp.autocast(device_type="cuda", enabled=False)``, which does
  nothing on the CPU (the camera head's ``torch.det`` then fails in
  ``lu_cpu`` for bfloat16); the adapter keeps them in float32 everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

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
    recover_intrinsics_from_points,
    to_numpy,
)
from anyimagenav.errors import BackendError, ConfigError

__all__ = ["Pi3Config", "Pi3Geometry"]


@dataclass(frozen=True, slots=True)
class Pi3Config(TorchGeometryConfig):
    """Options of :class:`Pi3Geometry` (the shared ones: :class:`TorchGeometryConfig`)."""

    resolution: int | None = None
    """Longer image side fed to the model (a multiple of 14); None: use ``max_pixels``."""
    max_pixels: int | None = 255_000
    """Pixel budget per view when ``resolution`` is None (upstream's ``PIXEL_LIMIT``)."""
    variant: Literal["pi3", "pi3x"] = "pi3"
    """Which upstream class to build when loading ``weights_path`` (``model_options`` are its keywords)."""
    min_confidence: float = 0.1
    """Pixels with ``sigmoid(conf)`` below this are left out of the intrinsics fit (upstream's mask)."""

    def __post_init__(self) -> None:
        TorchGeometryConfig.__post_init__(self)
        if self.max_pixels is not None and self.max_pixels < 14 * 14:
            raise ConfigError(f"max_pixels must be >= {14 * 14}, got {self.max_pixels}")
        if self.variant not in ("pi3", "pi3x"):
            raise ConfigError(f"variant must be 'pi3' or 'pi3x', got {self.variant!r}")
        if not 0.0 <= self.min_confidence < 1.0:
            raise ConfigError(f"min_confidence must be in [0, 1), got {self.min_confidence}")


class Pi3Geometry(TorchGeometryAdapter[Pi3Config]):
    """Pi3 multi-view registration, re-anchored to view 0, with cross-view scores.

    Give either a built ``model`` (a ``pi3.models.pi3.Pi3`` / ``Pi3X`` with
    weights, or any module with the same interface) or ``weights_path`` (a
    local ``model.safetensors``; nothing is downloaded), with ``variant`` and
    ``model_options`` saying which network the checkpoint is (e.g.
    ``variant="pi3x", model_options={"use_multimodal": False}`` for a Pi3X
    checkpoint without the multimodal branch).

    ``depth`` is the z of ``local_points`` (model scale), ``depth_confidence``
    is ``sigmoid(conf)``; ``attention_scores`` / ``feature_scores`` follow
    RobustVGGT's recipe on the last global (odd) decoder block. A view whose
    point map gives no usable intrinsics (a non-positive focal length, or no
    spread) gets ``pose_valid`` False and the identity pose, and the other
    views are kept (see ``extras["invalid_views"]``); view 0 failing is a
    BackendError, as it defines the frame.

    Args:
        model: A built Pi3-like module, or None to build one from ``weights_path``.
        weights_path: Local weights file or directory (used when ``model`` is None).
        config: Options; keyword ``options`` override single fields.

    Raises:
        MissingDependencyError: torch (or, to build the model, ``pi3``) is missing.
        ConfigError: Neither or both of ``model`` / ``weights_path``; bad options.
        BackendError: The weights do not fit the ``variant`` / ``model_options`` network.
    """

    name = "pi3"
    model_label = "Pi3"
    extra = "pi3"
    weights_hint = ", e.g. from huggingface.co/yyfz233/Pi3"
    size_options = "variant / model_options"
    _float32_heads = ("point_head", "conf_head", "camera_head")

    def _default_config(self) -> Pi3Config:
        return Pi3Config()

    def _build(self, cfg: Pi3Config) -> Any:
        if cfg.variant == "pi3":
            cls = require("pi3.models.pi3", extra="pi3", purpose="Building Pi3").Pi3
        else:
            cls = require("pi3.models.pi3x", extra="pi3", purpose="Building Pi3X").Pi3X
        return self._construct(cls, cfg)

    def _build_label(self, cfg: Pi3Config) -> str:
        return f"Pi3 (variant={cfg.variant!r}, model_options={dict(cfg.model_options)})"

    def _check_model(self, model: Any, cfg: Pi3Config) -> Any:
        decoder = getattr(model, "decoder", None)
        if decoder is None or len(decoder) < 2:
            raise ConfigError("model has no `decoder` with >= 2 blocks (not a Pi3-like module)")
        if not hasattr(model, "patch_start_idx"):
            raise ConfigError("model has no `patch_start_idx` (not a Pi3-like module)")
        return model

    def _setup(self) -> None:
        n = len(self.model.decoder)
        # Odd decoder blocks attend across views; the last of them is the final cross-view layer.
        self._global_index = n - 1 if (n - 1) % 2 == 1 else n - 2

    def _pixel_budget(self) -> int | None:
        return self.config.max_pixels

    def _run(self, images: Any) -> RawMultiView:
        torch = self._torch
        s = int(images.shape[0])
        block = self.model.decoder[self._global_index]
        with QKCapture(block.attn) as qk, capture_output(block) as out:
            res = self.model(images[None])
        for key in ("camera_poses", "local_points", "conf"):
            if not isinstance(res, dict) or key not in res:
                raise BackendError(f"Pi3 returned no '{key}'")
        poses = res["camera_poses"]
        if tuple(poses.shape) != (1, s, 4, 4):
            raise BackendError(
                f"Pi3 camera_poses has shape {tuple(poses.shape)}, expected (1, {s}, 4, 4)"
            )
        world_from_cam = to_numpy(poses[0])  # camera-to-world already
        local = to_numpy(res["local_points"][0])  # (S, H, W, 3)
        conf = 1.0 / (1.0 + np.exp(-to_numpy(res["conf"][0, ..., 0])))  # logit -> (0, 1)
        for name, arr in (
            ("camera_poses", world_from_cam),
            ("local_points", local),
            ("conf", conf),
        ):
            if not np.all(np.isfinite(arr)):
                raise BackendError(f"model returned non-finite values (NaN or inf) in {name}")
        fits = [self._intrinsics(local[i], conf[i]) for i in range(s)]
        valid = np.array([k is not None for k in fits])
        K = np.stack([np.eye(3) if k is None else k for k in fits])
        if "output" not in out:
            raise BackendError("the last global decoder block did not run")
        tokens = out["output"]  # (B, N hw, C) in the global block
        tpv = tokens.shape[1] // s
        start = int(self.model.patch_start_idx)
        patches = tokens[0].reshape(s, tpv, -1)[:, start:]
        feature = reference_feature_scores(torch, patches)
        attention = reference_attention_scores(
            torch, qk.q, qk.k, n_views=s, tokens_per_view=tpv, patch_start=start
        )
        return RawMultiView(
            world_from_cam=world_from_cam,
            K=K,
            depth=local[..., 2].astype(np.float32),
            confidence=conf.astype(np.float32),
            attention=attention,
            feature=feature,
            valid=valid,
        )

    def _intrinsics(self, local: np.ndarray, conf: np.ndarray) -> np.ndarray | None:
        """Least-squares K of one view from its point map (confident pixels when enough).

        None when the point map gives no pinhole: too few pixels in front of
        the camera, no spread, or a non-positive focal length.
        """
        mask = conf >= self.config.min_confidence
        weights = mask.astype(np.float64) if mask.sum() >= 16 else None
        try:
            K = recover_intrinsics_from_points(local, weights=weights)
        except BackendError:
            return None
        return K if K[0, 0] > 0 and K[1, 1] > 0 else None
