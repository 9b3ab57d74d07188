"""Base classes of the neural adapters (internal).

:class:`TorchGeometryAdapter` owns everything the VGGT, Pi3 and
Depth-Anything-3 adapters share, as LightGlue's ``Extractor`` base does for
its models: the options (:class:`TorchGeometryConfig`), "exactly one of
``model`` / ``weights_path``", building the upstream network at the size the
checkpoint needs (``model_options``) and loading local weights
(:func:`~anyimagenav.backends.weights.load_weights`: safetensors, or
``torch.load(weights_only=True)``), device and dtype, preprocessing (one
resample and crop, :class:`~anyimagenav.backends._multiview.InputPlan`),
chunking over ``max_frames``, float32 prediction heads, and assembling the
:class:`~anyimagenav.backends.base.MultiViewPrediction`. A subclass keeps
only what is its model's: how to build it (:meth:`~TorchGeometryAdapter._build`),
what makes a module usable (:meth:`~TorchGeometryAdapter._check_model`), and
its forward pass with output decoding (:meth:`~TorchGeometryAdapter._run`).

:class:`TorchFeatureAdapter` is the same for the dense feature adapters.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.backends._multiview import (
    InputPlan,
    RawMultiView,
    check_finite_output,
    finish_prediction,
    merge_chunks,
    plan_chunks,
)
from anyimagenav.backends._torch import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    check_dtype_name,
    check_rgb,
    check_views,
    fit_patch_grid,
    fit_to_multiple,
    float32_modules,
    images_to_tensor,
    orthonormalize_poses,
    reanchor_to_view0,
    resolve_device,
    resolve_dtype,
)
from anyimagenav.backends.base import FeatureMap, GeometryView, MultiViewPrediction
from anyimagenav.backends.weights import load_weights
from anyimagenav.errors import BackendError, ConfigError, ShapeError

__all__ = [
    "TorchFeatureAdapter",
    "TorchGeometryAdapter",
    "TorchGeometryConfig",
    "check_common_options",
    "check_feature_options",
    "config_with_options",
]


def config_with_options(default: Any, config: Any, options: dict[str, object]) -> Any:
    """``dataclasses.replace(config or default, **options)``, ConfigError on unknown names."""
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


# ------------------------------------------------------------- geometry ---


@dataclass(frozen=True, slots=True)
class TorchGeometryConfig:
    """Options every neural geometry adapter has (each adapter's config extends it)."""

    device: str = "cpu"
    """Torch device string (``"cpu"``, ``"cuda"``, ``"cuda:1"``)."""
    dtype: str = "float32"
    """Autocast dtype of the network's trunk: ``"float32"`` (off), ``"float16"`` or
    ``"bfloat16"``. The prediction heads always run in float32, on every device,
    as upstream runs them on CUDA."""
    resolution: int | None = None
    """Model input size (a multiple of 14; what it fixes is the adapter's). None: as given."""
    max_frames: int | None = 32
    """Frame budget per forward pass; more views run in chunks that all include view 0. None: no budget."""
    weights_sha256: str | None = None
    """Expected SHA-256 of the weights file, verified before loading."""
    model_options: Mapping[str, Any] = field(default_factory=dict)
    """Options for building the upstream network from ``weights_path`` (the
    adapter says which: constructor keywords or preset overrides), so a
    checkpoint of another size is built at its size directly. Empty: upstream's defaults."""

    def __post_init__(self) -> None:
        check_common_options(
            dtype=self.dtype,
            resolution=self.resolution,
            max_pixels=None,
            max_frames=self.max_frames,
            multiple=14,
        )
        if not isinstance(self.model_options, Mapping) or not all(
            isinstance(k, str) for k in self.model_options
        ):
            raise ConfigError(
                "model_options must be a mapping of option name to value, got "
                f"{type(self.model_options).__name__}"
            )


ConfigT = TypeVar("ConfigT", bound=TorchGeometryConfig)


class TorchGeometryAdapter(Generic[ConfigT]):
    """Shared construction and ``infer`` of the neural geometry adapters (internal).

    Subclasses set the class attributes below and implement
    :meth:`_default_config`, :meth:`_build`, :meth:`_check_model` and
    :meth:`_run`; they may override :meth:`_plan_input` (how images become the
    model input), :meth:`_prepare_state` (checkpoint key names) and
    :meth:`_builds_without_weights`.

    Args:
        model: A built network, or None to build one (from ``weights_path``).
        weights_path: Local weights file or directory (used when ``model`` is None;
            nothing is downloaded).
        config: Options; keyword ``options`` override single fields.

    Raises:
        MissingDependencyError: torch, or (to build the network) the upstream package.
        ConfigError: Neither or both of ``model`` / ``weights_path``; bad options;
            a module that is not the adapter's model.
        BackendError: The weights do not fit the network built from the options.
    """

    name: ClassVar[str] = "neural-geometry"
    """Registry key."""
    model_label: ClassVar[str] = "model"
    """Human name of the upstream model, for messages."""
    extra: ClassVar[str] = "torch"
    """The anyimagenav extra that installs the adapter's dependencies."""
    weights_hint: ClassVar[str] = ""
    """Where a checkpoint comes from, for messages (e.g. ``", e.g. from huggingface.co/..."``)."""
    size_options: ClassVar[str] = "model_options"
    """The options that choose the network's size or variant, for messages."""
    patch_size: ClassVar[int] = 14
    _mean: ClassVar[tuple[float, float, float] | None] = None
    """ImageNet mean/std to normalise with; None when the model normalises inside."""
    _std: ClassVar[tuple[float, float, float] | None] = None
    _float32_heads: ClassVar[tuple[str, ...]] = ()
    """Attribute names of the heads upstream runs with autocast off (on CUDA only)."""

    config: ConfigT
    """The adapter's options."""

    def __init__(
        self,
        model: Any = None,
        *,
        weights_path: str | Path | None = None,
        config: ConfigT | None = None,
        **options: Any,
    ) -> None:
        cfg: ConfigT = config_with_options(self._default_config(), config, options)
        torch = require(
            "torch", extra=self.extra, purpose=f"The {self.model_label} geometry backend"
        )
        if model is not None and weights_path is not None:
            raise ConfigError(self._sources_message())
        if model is None:
            if weights_path is None and not self._builds_without_weights(cfg):
                raise ConfigError(self._sources_message())
            model = self._build(cfg)
            if weights_path is not None:
                self._load_weights(model, weights_path, cfg)
        elif cfg.model_options:
            raise ConfigError(
                "model_options only apply when the network is built from weights_path; "
                "pass them to your model's constructor instead"
            )
        model = self._check_model(model, cfg)
        if not isinstance(model, torch.nn.Module):
            raise ConfigError(f"model must be a torch.nn.Module, got {type(model).__name__}")
        self._torch = torch
        self._device = resolve_device(torch, cfg.device)
        self._dtype = resolve_dtype(torch, cfg.dtype)
        self.config = cfg
        self.model = model.to(self._device).eval()
        self._setup()

    # -- what a subclass provides ---------------------------------------------

    def _default_config(self) -> ConfigT:
        """The adapter's config with its defaults."""
        raise NotImplementedError

    def _build(self, cfg: ConfigT) -> Any:
        """Build the upstream network (random weights) from ``cfg`` (variant, ``model_options``)."""
        raise NotImplementedError

    def _check_model(self, model: Any, cfg: ConfigT) -> Any:
        """Validate (and possibly unwrap) a given or built model; raise ConfigError if unusable."""
        return model

    def _setup(self) -> None:
        """Per-model state computed once ``self.model`` and ``self.config`` are set."""

    def _run(self, images: Any) -> RawMultiView:
        """Run the model on (S, 3, H, W) images (float32, on the device) and decode its output."""
        raise NotImplementedError

    def _builds_without_weights(self, cfg: ConfigT) -> bool:
        """Whether a random-weight network may be built when no ``weights_path`` is given."""
        return False

    def _no_weights_hint(self) -> str:
        """Extra text for the "exactly one of" message (e.g. a random-weights option)."""
        return ""

    def _build_label(self, cfg: ConfigT) -> str:
        """What was built, for messages (e.g. ``"Pi3 (variant='pi3x')"``)."""
        opts = dict(cfg.model_options)
        return self.model_label + (f" with model_options={opts}" if opts else "")

    def _prepare_state(self, state: dict[str, Any], model: Any) -> dict[str, Any]:
        """Map a checkpoint's key names to the built network's (identity by default)."""
        return state

    def _pixel_budget(self) -> int | None:
        """A pixel budget per view for the default :meth:`_plan_input` (None: none)."""
        return None

    # -- shared machinery -------------------------------------------------------

    def _sources_message(self) -> str:
        return (
            f"{type(self).__name__} needs exactly one of `model` (a built {self.model_label}) "
            f"or `weights_path` (a local model.safetensors{self.weights_hint}; nothing is "
            f"downloaded){self._no_weights_hint()}"
        )

    def _construct(self, factory: Any, cfg: ConfigT, **fixed: Any) -> Any:
        """``factory(**fixed, **cfg.model_options)``; a rejected option is a ConfigError."""
        try:
            return factory(**fixed, **dict(cfg.model_options))
        except TypeError as exc:
            raise ConfigError(
                f"model_options {dict(cfg.model_options)} are not accepted by "
                f"{getattr(factory, '__name__', factory)}: {exc}"
            ) from exc

    def _load_weights(self, model: Any, weights_path: str | Path, cfg: ConfigT) -> None:
        state = self._prepare_state(load_weights(weights_path, sha256=cfg.weights_sha256), model)
        try:
            model.load_state_dict(state)
        except RuntimeError as exc:
            raise BackendError(
                f"weights do not fit {self._build_label(cfg)} (a checkpoint of another size "
                f"or variant needs {self.size_options} set to match it): {exc}"
            ) from exc

    def model_input_size(self, views: Sequence[GeometryView]) -> tuple[int, int]:
        """(W', H') of the model input for these views (see :meth:`_plan_input`)."""
        return self._plan_input(check_views(views)).model_wh

    def _plan_input(self, views: Sequence[GeometryView]) -> InputPlan:
        """Resample every view to one size from view 0's: ``resolution`` is the longer side.

        With ``resolution`` None, the pixel budget (if any) sets the scale;
        with neither, the views' own size is kept and must be one size.
        """
        h0, w0 = views[0].rgb.shape[:2]
        budget = self._pixel_budget()
        if self.config.resolution is None and budget is None:
            sizes = {(v.rgb.shape[1], v.rgb.shape[0]) for v in views}
            if len(sizes) > 1:
                raise ShapeError(
                    "views", "one image size for all views when resolution is None", sorted(sizes)
                )
        size = fit_to_multiple(
            w0, h0, multiple=self.patch_size, long_side=self.config.resolution, max_pixels=budget
        )
        return InputPlan(resize_wh=size)

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        """Register ``views`` jointly; view 0 is the reference.

        Raises:
            ShapeError: Not a non-empty sequence of GeometryView, or sizes the
                options cannot feed to the model.
            BackendError: The model returned NaN/inf or outputs of the wrong
                shape, or could not pose view 0.
        """
        torch = self._torch
        checked = check_views(views)
        plan = self._plan_input(checked)
        images = images_to_tensor(
            torch,
            [v.rgb for v in checked],
            plan.resize_wh,
            mean=self._mean,
            std=self._std,
            crop_wh=plan.crop_wh,
            crop_xy=plan.crop_xy,
        )
        chunks = plan_chunks(len(checked), self.config.max_frames)
        heads = [getattr(self.model, n) for n in self._float32_heads if hasattr(self.model, n)]
        heads = [h for h in heads if isinstance(h, torch.nn.Module)]
        autocast = torch.autocast(
            device_type=self._device.type, dtype=self._dtype, enabled=self._dtype != torch.float32
        )
        results = []
        with (
            torch.inference_mode(),
            autocast,
            float32_modules(torch, heads, self._device.type),
        ):
            for idx in chunks:
                raw = self._run(images[idx].to(self._device))
                _invalidate_bad_intrinsics(raw)
                for name in ("world_from_cam", "K", "depth", "confidence", "attention", "feature"):
                    check_finite_output(name, getattr(raw, name))
                if raw.world_from_cam.shape != (len(idx), 4, 4):
                    raise BackendError(
                        f"model returned poses of shape {raw.world_from_cam.shape}, "
                        f"expected ({len(idx)}, 4, 4)"
                    )
                # Each run shares view 0's frame (merge_chunks relies on it).
                raw.world_from_cam = reanchor_to_view0(orthonormalize_poses(raw.world_from_cam)[0])
                results.append(raw)
        merged, _ = merge_chunks(len(checked), chunks, results)
        return finish_prediction(torch, merged, checked, plan, {"backend": self.name})


def _invalidate_bad_intrinsics(raw: RawMultiView) -> None:
    """Mark views whose predicted K is non-finite invalid (e.g. VGGT's fov = 0 gives fx = inf).

    One view the model could not calibrate should not fail the whole call;
    its K becomes a finite placeholder that is never used.
    """
    K = np.asarray(raw.K, dtype=np.float64)
    if K.ndim != 3:
        return
    bad: NDArray[np.bool_] = np.asarray(~np.isfinite(K).all(axis=(1, 2)), dtype=bool)
    if bad.any():
        raw.K = np.where(bad[:, None, None], np.eye(3), K)
        valid = np.ones(len(K), bool) if raw.valid is None else np.asarray(raw.valid, bool)
        raw.valid = valid & ~bad


# -------------------------------------------------------------- features ---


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
