"""CLIP vision-tower dense patch features through ``transformers`` (local weights only).

The paper's ablation encoder. Install with ``pip install 'anyimagenav[clip]'``.
OpenAI CLIP code is MIT-licensed and so are its released weights (other CLIP
checkpoints carry their own licences). Weights load only from a local
``save_pretrained`` directory of a ``CLIPVisionModel`` or a full ``CLIPModel``
(its vision tower is used), with ``local_files_only=True``.

The dense map is the vision transformer's ``last_hidden_state[:, 1:]`` (CLS
dropped) reshaped to the patch grid; position embeddings are interpolated
(``interpolate_pos_encoding=True``) for sizes other than the native one.
Normalisation uses the directory's ``preprocessor_config.json`` when present,
else OpenAI CLIP's mean and std.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from anyimagenav._optional import require
from anyimagenav.backends._adapter import (
    TorchFeatureAdapter,
    check_feature_options,
    config_with_options,
)
from anyimagenav.backends.features.dinov2 import load_local_transformers_model
from anyimagenav.errors import BackendError, ConfigError

__all__ = ["CLIP_MEAN", "CLIP_STD", "CLIPConfig", "CLIPFeatures"]

CLIP_MEAN: tuple[float, float, float] = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD: tuple[float, float, float] = (0.26862954, 0.26130258, 0.27577711)


@dataclass(frozen=True, slots=True)
class CLIPConfig:
    """Options of :class:`CLIPFeatures`."""

    device: str = "cpu"
    """Torch device string."""
    dtype: str = "float32"
    """Autocast dtype: ``"float32"`` (off), ``"float16"`` or ``"bfloat16"``."""
    resolution: int | None = 224
    """Longer image side fed to the model (CLIP's native 224 by default); None keeps the input size."""

    def __post_init__(self) -> None:
        check_feature_options(dtype=self.dtype, resolution=self.resolution)


class CLIPFeatures(TorchFeatureAdapter):
    """Dense CLIP vision patch tokens.

    Args:
        model: A built ``transformers`` ``CLIPVisionModel`` or ``CLIPModel``, or None.
        weights_path: Local ``save_pretrained`` directory (used when ``model`` is None).
        config: Options; keyword ``options`` override single fields.

    Raises:
        MissingDependencyError: torch or transformers is missing (extra ``clip``).
        ConfigError: Neither or both of ``model`` / ``weights_path``, or not a CLIP model.
    """

    name = "clip"

    def __init__(
        self,
        model: Any = None,
        *,
        weights_path: str | Path | None = None,
        config: CLIPConfig | None = None,
        **options: Any,
    ) -> None:
        cfg: CLIPConfig = config_with_options(CLIPConfig(), config, options)
        torch = require("torch", extra="clip", purpose="The CLIP feature backend")
        if (model is None) == (weights_path is None):
            raise ConfigError(
                "CLIPFeatures needs exactly one of `model` or `weights_path` (a local "
                "save_pretrained directory; nothing is downloaded)"
            )
        mean, std = CLIP_MEAN, CLIP_STD
        if model is None:
            model = load_local_transformers_model(weights_path, extra="clip", what="CLIP")  # type: ignore[arg-type]
            mean, std = _preprocessor_stats(Path(weights_path), mean, std)  # type: ignore[arg-type]
        vision = getattr(model, "vision_model", model)
        vcfg = getattr(vision, "config", None)
        if (
            vcfg is None
            or not hasattr(vcfg, "patch_size")
            or "clip" not in str(getattr(vcfg, "model_type", ""))
        ):
            raise ConfigError(
                f"model is not a transformers CLIP vision model ({type(model).__name__})"
            )
        self.patch_size = int(vcfg.patch_size)
        self._mean, self._std = mean, std
        super().__init__(
            torch, vision, device=cfg.device, dtype=cfg.dtype, resolution=cfg.resolution
        )
        self.config = cfg

    def _features(self, x: Any, gh: int, gw: int) -> Any:
        out = self.model(pixel_values=x, interpolate_pos_encoding=True)
        tokens = out.last_hidden_state[0, 1:]
        if tokens.shape[0] != gh * gw:
            raise BackendError(
                f"CLIP returned {tokens.shape[0]} patch tokens, expected {gh} x {gw}"
            )
        return tokens.reshape(gh, gw, -1)


def _preprocessor_stats(
    path: Path, mean: tuple[float, float, float], std: tuple[float, float, float]
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Mean/std from a ``preprocessor_config.json`` beside the weights, if any."""
    file = path / "preprocessor_config.json"
    if not file.is_file():
        return mean, std
    try:
        data = json.loads(file.read_text())
        m, s = data.get("image_mean", mean), data.get("image_std", std)
        if len(m) == 3 and len(s) == 3:
            return (float(m[0]), float(m[1]), float(m[2])), (float(s[0]), float(s[1]), float(s[2]))
    except (OSError, ValueError, TypeError) as exc:
        raise ConfigError(f"could not read {str(file)!r}: {exc}") from exc
    return mean, std
