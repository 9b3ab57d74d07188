"""Noise settings for the simulator: depth, RGB, actuation and odometry models, and presets.

Everything is off by default (:class:`NoiseConfig` with every model ``None``), so a
plain :class:`~anyimagenav.sim.base.SimConfig` renders exactly what it always did.
Each model's config carries the *standard* magnitudes as its defaults (habitat-like
values, sources in each docstring); that is the one place the numbers live. The named
levels of :data:`NOISE_LEVELS` are built from them:

- ``"clean"``: every model off.
- ``"standard"``: every model on with its defaults (Habitat Challenge 2020's
  PointNav settings where habitat has a model: Redwood depth noise at multiplier 1,
  Gaussian RGB noise of intensity 0.1, LoCoBot ``Proportional`` actuation noise at
  multiplier 0.5).
- ``"2x"``: the standard magnitudes doubled (:meth:`NoiseConfig.scaled`).

The models themselves are pure functions and small per-episode state classes in
:mod:`anyimagenav.sim.sensor_noise` (depth, RGB) and
:mod:`anyimagenav.sim.motion_noise` (actuation, odometry). Every random draw comes
from :func:`noise_rng`, seeded by ``(SimConfig.seed, episode id, model)``: the same
episode gets the same noise in any worker and in any order, and turning one model
on does not change another's draws.

Example:
    >>> from anyimagenav.sim import NoiseConfig, SimConfig
    >>> cfg = SimConfig(noise=NoiseConfig.preset("standard"))
    >>> cfg.noise.depth.disparity_noise_std
    0.027778
    >>> NoiseConfig.preset("2x").rgb.gaussian_std
    0.2
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from anyimagenav.errors import ConfigError

__all__ = [
    "LOCOBOT_NOISE_MODELS",
    "NOISE_LEVELS",
    "ActuationNoiseConfig",
    "DepthNoiseConfig",
    "MotionNoiseParams",
    "NoiseConfig",
    "OdometryNoiseConfig",
    "RgbNoiseConfig",
    "noise_config_from",
    "noise_rng",
]

NOISE_LEVELS: tuple[str, ...] = ("clean", "standard", "2x")
"""The named noise levels of :meth:`NoiseConfig.preset`."""

# Stream ids of noise_rng: one independent generator per model.
STREAM_DEPTH = 1
STREAM_RGB = 2
STREAM_ACTUATION = 3
STREAM_ODOMETRY = 4


def noise_rng(seed: int, episode_id: str, stream: int) -> np.random.Generator:
    """The random generator of one noise model for one episode.

    Args:
        seed: ``SimConfig.seed``.
        episode_id: The episode's id (its CRC-32 enters the seed, so string ids give
            the same numbers in every process, whatever ``PYTHONHASHSEED`` is).
        stream: Which model (depth 1, RGB 2, actuation 3, odometry 4).

    Returns:
        A fresh ``numpy.random.Generator``.
    """
    return np.random.default_rng([int(seed), zlib.crc32(str(episode_id).encode()), int(stream)])


def _finite_ge(owner: str, name: str, value: float, lo: float = 0.0) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= lo):
        raise ConfigError(f"{owner}.{name} must be a finite number >= {lo}, got {value!r}")


def _check_all_nonneg(obj: Any, skip: tuple[str, ...] = ()) -> None:
    for f in dataclasses.fields(obj):
        if f.name in skip:
            continue
        value = getattr(obj, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _finite_ge(type(obj).__name__, f.name, float(value))


@dataclass(frozen=True, slots=True)
class DepthNoiseConfig:
    """A Redwood/Kinect-like structured-light depth model (the default numbers are Redwood's).

    It follows the structure of habitat-sim's ``RedwoodDepthNoiseModel`` (itself from
    the Redwood indoor dataset's ``simdepth.py``, after Teichman et al., "Unsupervised
    intrinsic calibration of depth sensors via SLAM", RSS 2013): a small pixel jitter,
    a per-pixel distortion of depth, Gaussian noise added in *disparity* (so the depth
    sigma grows with depth squared), quantisation of disparity to 1/8 pixel, and no
    return beyond 10 m. Habitat's distortion term is a measured 80 x 60 x 5 lookup table
    (``redwood-depth-dist-model.npy``) that is not reproduced here; this model replaces
    it with a documented parametric approximation, a radial multiplicative bias that
    grows with depth (``distortion_at_corner``). Missing returns at depth edges (the
    shadow a structured-light sensor casts at a discontinuity) are an addition of ours.

    With disparity ``d = disparity_scale / z``, noise ``sigma_d`` gives (to first order)
    ``sigma_z = z**2 * sigma_d / disparity_scale``: 0.79 mm at 1 m, 12.7 mm at 4 m with the
    defaults; the quantisation step in depth is ``z**2 / (disparity_scale * subpixel)``:
    3.6 mm at 1 m, 57 mm at 4 m.
    """

    disparity_scale: float = 35.130
    """Focal length times baseline in the model's disparity units times metres
    (Redwood's 35.130): ``disparity = disparity_scale / z``."""
    disparity_noise_std: float = 0.027778
    """Std of the Gaussian noise added to the disparity (Redwood: 0.027778 = 1/36)."""
    quantization_subpixel: int = 8
    """Disparity is rounded to ``1 / quantization_subpixel`` (Redwood: 8); 0 disables it.
    A property of the sensor, not scaled by :meth:`scaled`."""
    pixel_jitter_px: float = 0.25
    """Std of the Gaussian shift (pixels) of where each pixel reads its depth, rounded to
    the nearest pixel (Redwood: 0.25); blurs depth edges."""
    distortion_at_corner: float = 0.01
    """Relative depth bias ``z * (1 + k * r**2 * z / distortion_ref_depth_m)`` at the image
    corner (``r = 1``); our parametric stand-in for Redwood's measured distortion table."""
    distortion_ref_depth_m: float = 5.0
    """Depth at which the corner bias equals ``distortion_at_corner``."""
    max_range_m: float = 10.0
    """No return (depth 0) at or beyond this depth (Redwood: 10 m). Not scaled."""
    edge_threshold_rel: float = 0.1
    """A pixel is on a depth edge when a 4-neighbour's depth differs by more than this
    fraction of the nearer of the two. Not scaled."""
    edge_dropout_prob: float = 0.25
    """Probability that an edge pixel returns nothing (depth 0); ours, not Redwood's."""

    def __post_init__(self) -> None:
        _check_all_nonneg(self)
        if self.disparity_scale <= 0:
            raise ConfigError("DepthNoiseConfig.disparity_scale must be > 0")
        if not isinstance(self.quantization_subpixel, int):
            raise ConfigError("DepthNoiseConfig.quantization_subpixel must be an integer")
        if self.distortion_ref_depth_m <= 0 or self.max_range_m <= 0:
            raise ConfigError(
                "DepthNoiseConfig: distortion_ref_depth_m and max_range_m must be > 0"
            )
        if self.edge_dropout_prob > 1:
            raise ConfigError(
                f"DepthNoiseConfig.edge_dropout_prob must be in [0, 1], got {self.edge_dropout_prob}"
            )

    def scaled(self, factor: float) -> DepthNoiseConfig:
        """The same sensor with its random magnitudes times ``factor`` (disparity noise,
        pixel jitter, distortion, edge dropout capped at 1); quantisation, range and the
        edge threshold are properties of the sensor and stay."""
        _finite_ge("DepthNoiseConfig.scaled", "factor", factor)
        return dataclasses.replace(
            self,
            disparity_noise_std=self.disparity_noise_std * factor,
            pixel_jitter_px=self.pixel_jitter_px * factor,
            distortion_at_corner=self.distortion_at_corner * factor,
            edge_dropout_prob=min(1.0, self.edge_dropout_prob * factor),
        )


@dataclass(frozen=True, slots=True)
class RgbNoiseConfig:
    """Camera effects on the agent's RGB: exposure, white balance, motion blur, noise.

    Applied in that order to the rendered image, with values in [0, 1]:
    ``rgb * 2**ev * gains``, a blur along the image motion of the step, additive
    Gaussian noise, then clipped and rounded to uint8. The Gaussian term is
    habitat-sim's ``GaussianNoiseModel`` (noise ``N(0, 1) * intensity_constant`` added to
    the image in [0, 1]) at the Habitat Challenge 2020 PointNav setting
    ``intensity_constant = 0.1``. Habitat has no exposure, white-balance or blur model;
    those defaults are ours (a camera with auto exposure and auto white balance that
    settle once per episode, and a short exposure).
    """

    gaussian_std: float = 0.1
    """Std of the additive noise, as a fraction of the full range (Habitat Challenge 2020:
    0.1, i.e. 25.5 grey levels)."""
    exposure_std_ev: float = 0.2
    """Std (photographic stops) of the exposure offset drawn once per episode."""
    exposure_jitter_ev: float = 0.05
    """Std (stops) of the exposure change drawn every frame on top of it."""
    white_balance_std: float = 0.05
    """Std of the per-channel log gain drawn once per episode (green is the reference:
    red and blue gains are ``exp(N(0, std))``, green 1)."""
    blur_exposure_fraction: float = 0.03
    """Fraction of a step's motion that happens while the shutter is open (a 30 ms
    exposure in a 1 s motion). A turn of ``dyaw`` smears the image by
    ``fraction * fx * |dyaw|`` pixels sideways, a look by ``fraction * fy * |dpitch|``
    vertically, a forward move of ``d`` zooms it by ``fraction * d / blur_ref_depth_m``."""
    blur_ref_depth_m: float = 2.0
    """The scene depth the forward-motion (zoom) blur assumes. Not scaled."""

    def __post_init__(self) -> None:
        _check_all_nonneg(self)
        if self.blur_ref_depth_m <= 0:
            raise ConfigError("RgbNoiseConfig.blur_ref_depth_m must be > 0")
        if self.blur_exposure_fraction > 1:
            raise ConfigError("RgbNoiseConfig.blur_exposure_fraction must be <= 1")

    def scaled(self, factor: float) -> RgbNoiseConfig:
        """Every magnitude times ``factor`` (the blur fraction capped at 1)."""
        _finite_ge("RgbNoiseConfig.scaled", "factor", factor)
        return dataclasses.replace(
            self,
            gaussian_std=self.gaussian_std * factor,
            exposure_std_ev=self.exposure_std_ev * factor,
            exposure_jitter_ev=self.exposure_jitter_ev * factor,
            white_balance_std=self.white_balance_std * factor,
            blur_exposure_fraction=min(1.0, self.blur_exposure_fraction * factor),
        )


@dataclass(frozen=True, slots=True)
class MotionNoiseParams:
    """One row of the LoCoBot table: means and *variances* of a motion's noise.

    habitat-sim's ``_TruncatedMultivariateGaussian(mean, cov)`` takes a diagonal
    covariance; its numbers are variances (the sampler uses ``sqrt(cov)``).
    """

    translation_mean_m: tuple[float, float]
    """Mean (along the heading, to the side) translation error in metres."""
    translation_var_m2: tuple[float, float]
    """Their variances in square metres."""
    rotation_mean_rad: float
    """Mean rotation error in radians."""
    rotation_var_rad2: float
    """Its variance."""


def _row(
    tm: tuple[float, float], tv: tuple[float, float], rm: float, rv: float
) -> MotionNoiseParams:
    return MotionNoiseParams(tm, tv, rm, rv)


LOCOBOT_NOISE_MODELS: dict[str, dict[str, dict[str, MotionNoiseParams]]] = {
    # PyRobot's measured LoCoBot noise, as habitat-sim ships it in
    # habitat_sim/agent/controls/pyrobot_noisy_controls.py (parameters contributed by
    # PyRobot, https://pyrobot.org; please cite PyRobot, Murali et al. 2019, when you
    # use them). For each controller: the noise of a forward move ("linear") and of a
    # turn ("rotational").
    "LoCoBot": {
        "ILQR": {
            "linear": _row((0.014, 0.009), (0.006, 0.005), 0.008, 0.004),
            "rotational": _row((0.003, 0.003), (0.002, 0.003), 0.023, 0.012),
        },
        "Proportional": {
            "linear": _row((0.017, 0.042), (0.007, 0.023), 0.031, 0.026),
            "rotational": _row((0.001, 0.005), (0.001, 0.004), 0.043, 0.017),
        },
        "Movebase": {
            "linear": _row((0.074, 0.036), (0.019, 0.033), 0.189, 0.038),
            "rotational": _row((0.002, 0.003), (0.0, 0.002), 0.219, 0.019),
        },
    },
    "LoCoBot-Lite": {
        "ILQR": {
            "linear": _row((0.142, 0.023), (0.008, 0.008), 0.031, 0.028),
            "rotational": _row((0.002, 0.002), (0.001, 0.002), 0.122, 0.03),
        },
        "Proportional": {
            "linear": _row((0.135, 0.043), (0.007, 0.009), 0.049, 0.009),
            "rotational": _row((0.002, 0.002), (0.002, 0.001), 0.054, 0.061),
        },
        "Movebase": {
            "linear": _row((0.192, 0.117), (0.055, 0.144), 0.128, 0.143),
            "rotational": _row((0.002, 0.001), (0.001, 0.001), 0.173, 0.025),
        },
    },
}
"""PyRobot's LoCoBot actuation noise (robot -> controller -> motion), from habitat-sim."""


@dataclass(frozen=True, slots=True)
class ActuationNoiseConfig:
    """Actuation noise: the body does not move exactly as commanded.

    Discrete actions follow habitat-sim's ``PyRobotNoisyActuationSpec`` (source and
    structure: ``habitat_sim/agent/controls/pyrobot_noisy_controls.py``; the numbers
    are PyRobot's LoCoBot measurements, :data:`LOCOBOT_NOISE_MODELS`). A forward move
    of ``a`` metres becomes ``a + e_along`` along the heading and ``e_side`` to the right
    (both times the sign of ``a``), then a rotation by ``e_rot``; a turn by ``theta``
    first translates by ``(e_along, e_side)`` and then turns by ``theta + sign(theta) *
    e_rot``. Every error is ``noise_multiplier`` times a Gaussian of the table's mean and
    variance truncated at 3 standard deviations (the error opposing the command also at
    ``-0.95 |a|`` before the multiplier, as habitat does). The defaults are the Habitat
    Challenge 2020 PointNav setting: LoCoBot, ``Proportional`` controller, multiplier 0.5.
    ``LOOK_UP`` / ``LOOK_DOWN`` and ``STOP`` are exact.

    :class:`~anyimagenav.actions.MoveBy` gets zero-mean proportional noise (3-sigma
    truncated): forward ``f * (1 + N(0, forward_std_frac))``, sideways
    ``|f| * N(0, lateral_std_frac)``, turn ``t * (1 + N(0, turn_std_frac))`` and a heading
    change ``|f| * N(0, yaw_std_per_m)`` after the move. The defaults are the LoCoBot
    ``ILQR`` standard deviations at multiplier 0.5 per unit of motion (per 0.25 m forward
    and per 30 degree turn, habitat's step sizes): sqrt(0.006) / 2 / 0.25 = 0.155,
    sqrt(0.005) / 2 / 0.25 = 0.141, sqrt(0.012) / 2 / (pi / 6) = 0.105 and
    sqrt(0.004) / 2 / 0.25 = 0.126 rad/m.
    """

    robot: str = "LoCoBot"
    """Row of :data:`LOCOBOT_NOISE_MODELS`: ``"LoCoBot"`` or ``"LoCoBot-Lite"``."""
    controller: str = "Proportional"
    """``"ILQR"``, ``"Proportional"`` or ``"Movebase"`` (habitat-sim's default is ILQR;
    the Habitat Challenge 2020 used Proportional)."""
    noise_multiplier: float = 0.5
    """habitat-sim's ``noise_multiplier`` on the discrete actions' errors (challenge: 0.5)."""
    forward_std_frac: float = 0.155
    """:class:`MoveBy`: std of the forward error per metre commanded."""
    lateral_std_frac: float = 0.141
    """:class:`MoveBy`: std of the sideways error per metre commanded."""
    turn_std_frac: float = 0.105
    """:class:`MoveBy`: std of the turn error per radian commanded."""
    yaw_std_per_m: float = 0.126
    """:class:`MoveBy`: std (radians) of the heading change per metre driven."""

    def __post_init__(self) -> None:
        if self.robot not in LOCOBOT_NOISE_MODELS:
            raise ConfigError(
                f"ActuationNoiseConfig.robot must be one of {sorted(LOCOBOT_NOISE_MODELS)}, "
                f"got {self.robot!r}"
            )
        if self.controller not in LOCOBOT_NOISE_MODELS[self.robot]:
            raise ConfigError(
                "ActuationNoiseConfig.controller must be one of "
                f"{sorted(LOCOBOT_NOISE_MODELS[self.robot])}, got {self.controller!r}"
            )
        _check_all_nonneg(self, skip=("robot", "controller"))

    @property
    def model(self) -> dict[str, MotionNoiseParams]:
        """The table rows in use: ``{"linear": ..., "rotational": ...}``."""
        return LOCOBOT_NOISE_MODELS[self.robot][self.controller]

    def scaled(self, factor: float) -> ActuationNoiseConfig:
        """The multiplier and the :class:`MoveBy` fractions times ``factor``."""
        _finite_ge("ActuationNoiseConfig.scaled", "factor", factor)
        return dataclasses.replace(
            self,
            noise_multiplier=self.noise_multiplier * factor,
            forward_std_frac=self.forward_std_frac * factor,
            lateral_std_frac=self.lateral_std_frac * factor,
            turn_std_frac=self.turn_std_frac * factor,
            yaw_std_per_m=self.yaw_std_per_m * factor,
        )


@dataclass(frozen=True, slots=True)
class OdometryNoiseConfig:
    """A noisy pose sensor: odometry that drifts as a random walk in x, y and yaw.

    Each step the sensor integrates the body's *true* motion in its own estimated frame
    plus zero-mean Gaussian errors; the errors accumulate, so the pose error is a random
    walk whose variance grows linearly with the number of steps (and with the distance
    and angle travelled). The agent's ``Observation.world_from_cam`` is this estimate;
    the simulator's ground truth (``agent_world_from_cam``, used for the metrics) stays
    exact. Per-step errors: xy std ``xy_std_per_step_m + xy_std_per_m * |moved|`` (each
    axis of the body frame), yaw std ``yaw_std_per_step_rad + yaw_std_per_m * |moved| +
    yaw_std_per_rad * |turned|``. Habitat has no such model; the defaults are a
    wheel-odometry-like 2 % of distance, 1 degree per metre and 2 % of rotation, with
    a small per-step floor (an IMU-aided estimate that drifts while standing still).
    Height and camera pitch are exact.
    """

    xy_std_per_step_m: float = 0.001
    """Per-step xy error floor (m, each axis)."""
    xy_std_per_m: float = 0.02
    """xy error per metre moved (each axis)."""
    yaw_std_per_step_rad: float = 0.0005
    """Per-step yaw error floor (rad)."""
    yaw_std_per_m: float = 0.01745
    """Yaw error per metre moved (rad; 1 degree)."""
    yaw_std_per_rad: float = 0.02
    """Yaw error per radian turned."""

    def __post_init__(self) -> None:
        _check_all_nonneg(self)

    def scaled(self, factor: float) -> OdometryNoiseConfig:
        """Every magnitude times ``factor``."""
        _finite_ge("OdometryNoiseConfig.scaled", "factor", factor)
        return OdometryNoiseConfig(
            *(getattr(self, f.name) * factor for f in dataclasses.fields(self))
        )


_MODELS: dict[str, type] = {
    "depth": DepthNoiseConfig,
    "rgb": RgbNoiseConfig,
    "actuation": ActuationNoiseConfig,
    "odometry": OdometryNoiseConfig,
}


@dataclass(frozen=True, slots=True)
class NoiseConfig:
    """Which noise models the simulator applies (``None``: that model is off).

    Use :meth:`preset` for the named levels; replace single models to compose your
    own, e.g. ``NoiseConfig(odometry=OdometryNoiseConfig())`` for drifting odometry only.
    """

    depth: DepthNoiseConfig | None = None
    """Depth sensor model (see :class:`DepthNoiseConfig`)."""
    rgb: RgbNoiseConfig | None = None
    """Camera model (see :class:`RgbNoiseConfig`)."""
    actuation: ActuationNoiseConfig | None = None
    """Motion model (see :class:`ActuationNoiseConfig`)."""
    odometry: OdometryNoiseConfig | None = None
    """Pose sensor model (see :class:`OdometryNoiseConfig`)."""

    def __post_init__(self) -> None:
        for name, cls in _MODELS.items():
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                raise ConfigError(
                    f"NoiseConfig.{name} must be a {cls.__name__} or None, got {type(value).__name__}"
                )

    @property
    def is_clean(self) -> bool:
        """True when every model is off."""
        return all(getattr(self, name) is None for name in _MODELS)

    @classmethod
    def preset(cls, level: str) -> NoiseConfig:
        """A named level: ``"clean"``, ``"standard"`` or ``"2x"`` (see the module docstring).

        Raises:
            ConfigError: Unknown level.
        """
        if level == "clean":
            return cls()
        standard = cls(
            depth=DepthNoiseConfig(),
            rgb=RgbNoiseConfig(),
            actuation=ActuationNoiseConfig(),
            odometry=OdometryNoiseConfig(),
        )
        if level == "standard":
            return standard
        if level == "2x":
            return standard.scaled(2.0)
        raise ConfigError(f"noise level must be one of {list(NOISE_LEVELS)}, got {level!r}")

    def scaled(self, factor: float) -> NoiseConfig:
        """Every active model's magnitudes times ``factor`` (off models stay off)."""
        changes = {}
        for name in _MODELS:
            value = getattr(self, name)
            if value is not None:
                changes[name] = value.scaled(factor)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form: ``{model: {field: value} or None}`` (read by :func:`noise_config_from`)."""
        out: dict[str, Any] = {}
        for name in _MODELS:
            value = getattr(self, name)
            out[name] = None if value is None else dataclasses.asdict(value)
        return out


def noise_config_from(value: Any, where: str = "noise") -> NoiseConfig:
    """A :class:`NoiseConfig` from a setting: None, a level name, or a JSON object.

    A JSON object may name a ``"level"`` to start from and then give models: a model
    set to ``null`` is turned off, ``true`` or ``{}`` turns it on with its standard
    values, an object overrides fields (``{"level": "standard", "rgb": null,
    "depth": {"edge_dropout_prob": 0.5}}``).

    Args:
        value: The setting (episode-set settings, a run configuration).
        where: Name of the setting, for error messages.

    Returns:
        The config (``NoiseConfig()`` for None).

    Raises:
        ConfigError: Unknown level, model or field, or an invalid value.
    """
    if value is None:
        return NoiseConfig()
    if isinstance(value, NoiseConfig):
        return value
    if isinstance(value, str):
        try:
            return NoiseConfig.preset(value)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc
    if not isinstance(value, Mapping):
        raise ConfigError(
            f"{where}: expected a level name {list(NOISE_LEVELS)}, a JSON object or null, "
            f"got {value!r}"
        )
    data = dict(value)
    level = data.pop("level", "clean")
    if not isinstance(level, str):
        raise ConfigError(f"{where}.level must be a string, got {level!r}")
    base = noise_config_from(level, f"{where}.level")
    changes: dict[str, Any] = {}
    for name, spec in data.items():
        if name not in _MODELS:
            raise ConfigError(
                f"{where}: unknown noise model {name!r}; valid: level, {', '.join(_MODELS)}"
            )
        cls = _MODELS[name]
        if spec is None or spec is False:
            changes[name] = None
            continue
        current = getattr(base, name) or cls()
        if spec is True:
            changes[name] = current
            continue
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{where}.{name}: expected an object, true or null, got {spec!r}")
        valid = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(spec) - valid)
        if unknown:
            raise ConfigError(
                f"{where}.{name}: unknown keys {unknown}; valid keys: {', '.join(sorted(valid))}"
            )
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in spec.items()}
        try:
            changes[name] = dataclasses.replace(current, **kw)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}.{name}: {exc}") from exc
    return dataclasses.replace(base, **changes)
