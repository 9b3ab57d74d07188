"""DINOv2 dense patch features through ``transformers`` (local weights only).

Install with ``pip install 'anyimagenav[dinov2]'``. DINOv2 code and weights
are Apache-2.0 (facebookresearch/dinov2). Weights load only from a local
directory saved by ``save_pretrained`` (``config.json`` + ``model.safetensors``),
with ``local_files_only=True``: nothing is downloaded. ViT-S/B/L/G (patch 14),
with or without register tokens (``Dinov2WithRegistersModel``).

The dense map is ``last_hidden_state[:, 1 + registers:]`` (the CLS token and
any register tokens dropped) reshaped to ``floor(H'/14) x floor(W'/14)``; the
model interpolates its position embeddings to any input size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from anyimagenav._optional import require
from anyimagenav.backends._adapter import (
    TorchFeatureAdapter,
    check_feature_options,
    config_with_options,
)
from anyimagenav.errors import BackendError, ConfigError

__all__ = ["DINOv2Config", "DINOv2Features", "load_local_transformers_model"]


@dataclass(frozen=True, slots=True)
class DINOv2Config:
    """Options of :class:`DINOv2Features`."""

    device: str = "cpu"
    """Torch device string."""
    dtype: str = "float32"
    """Autocast dtype: ``"float32"`` (off), ``"float16"`` or ``"bfloat16"``."""
    resolution: int | None = 518
    """Longer image side fed to the model (518 gives the paper's 37 x 37 grid on a square image); None keeps the input size."""

    def __post_init__(self) -> None:
        check_feature_options(dtype=self.dtype, resolution=self.resolution)


def load_local_transformers_model(path: str | Path, *, extra: str, what: str) -> Any:
    """``AutoModel.from_pretrained(path, local_files_only=True)`` for a local directory.

    Raises:
        ConfigError: ``path`` is not a directory holding ``config.json``.
        BackendError: transformers could not load it.
    """
    transformers = require("transformers", extra=extra, purpose=what)
    p = Path(path).expanduser()
    if not (p.is_dir() and (p / "config.json").is_file()):
        raise ConfigError(
            f"{what}: weights_path must be a local directory with config.json and the "
            f"weights (as written by save_pretrained); got {str(p)!r}. Nothing is downloaded."
        )
    try:
        return transformers.AutoModel.from_pretrained(str(p), local_files_only=True)
    except (OSError, ValueError) as exc:
        raise BackendError(f"{what}: could not load {str(p)!r}: {exc}") from exc


class DINOv2Features(TorchFeatureAdapter):
    """Dense DINOv2 patch tokens (ImageNet normalisation, patch 14).

    Args:
        model: A built ``transformers`` ``Dinov2Model`` / ``Dinov2WithRegistersModel``,
            or None to load ``weights_path``.
        weights_path: Local directory written by ``save_pretrained``.
        config: Options; keyword ``options`` override single fields.

    Raises:
        MissingDependencyError: torch or transformers is missing (extra ``dinov2``).
        ConfigError: Neither or both of ``model`` / ``weights_path``, or not a DINOv2 model.
    """

    name = "dinov2"

    def __init__(
        self,
        model: Any = None,
        *,
        weights_path: str | Path | None = None,
        config: DINOv2Config | None = None,
        **options: Any,
    ) -> None:
        cfg: DINOv2Config = config_with_options(DINOv2Config(), config, options)
        torch = require("torch", extra="dinov2", purpose="The DINOv2 feature backend")
        if (model is None) == (weights_path is None):
            raise ConfigError(
                "DINOv2Features needs exactly one of `model` or `weights_path` (a local "
                "save_pretrained directory, e.g. of facebook/dinov2-small; nothing is downloaded)"
            )
        if model is None:
            model = load_local_transformers_model(weights_path, extra="dinov2", what="DINOv2")  # type: ignore[arg-type]
        mcfg = getattr(model, "config", None)
        if mcfg is None or not str(getattr(mcfg, "model_type", "")).startswith("dinov2"):
            raise ConfigError(
                f"model is not a transformers DINOv2 model (model_type "
                f"{getattr(mcfg, 'model_type', None)!r})"
            )
        self.patch_size = int(mcfg.patch_size)
        self._n_special = 1 + int(getattr(mcfg, "num_register_tokens", 0) or 0)
        super().__init__(
            torch, model, device=cfg.device, dtype=cfg.dtype, resolution=cfg.resolution
        )
        self.config = cfg

    def _features(self, x: Any, gh: int, gw: int) -> Any:
        tokens = self.model(pixel_values=x).last_hidden_state[0, self._n_special :]
        if tokens.shape[0] != gh * gw:
            raise BackendError(
                f"DINOv2 returned {tokens.shape[0]} patch tokens, expected {gh} x {gw}"
            )
        return tokens.reshape(gh, gw, -1)
