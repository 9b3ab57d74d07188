"""The BEV relevance map (paper Eq. 1-4) and the proximity gate on ``S_rel(t)``.

Per step (``RelevanceMap.update``):

- Eq. 1: a dense relevance image ``S_t`` (H' x W'), given directly or computed
  from two :class:`~anyimagenav.backends.FeatureMap` (see
  :mod:`anyimagenav.mapping.similarity` for the forms and normalisations).
- Eq. 2: :func:`row_weighted_max`, rows weighted by a Gaussian centred on the
  image midpoint, then the max over rows: one value per column (a "ray").
- Eq. 3: :func:`cone_mask`, ``cos^2(phi / (hfov/2) * pi/2)``.
- Eq. 4: :func:`column_max_depth` truncates each ray at its column's maximum
  observed depth; :func:`project_relevance` paints the per-step cone ``R_t``
  on the grid.
- Fusion into the persistent map ``G`` with VLFM's confidence-weighted
  averaging (:func:`fuse_confidence_weighted`).

Geometry of the projection: the camera is treated as level (its yaw from
:func:`~anyimagenav.geometry.camera_yaw_pitch`); a cell ``p`` at forward
distance ``f`` and lateral offset ``l`` (right positive) from the camera falls
in image column ``u = cx + fx * l / f`` and has ``phi = atan(l / f)``. Eq. 4
writes ``rho(p) <= d_t^(j)`` with ``d`` a z-depth; with ``truncation="forward"``
(default) the cell's forward distance ``f = rho cos(phi)`` is compared with the
z-depth, which is the geometrically consistent reading; ``"radial"`` compares
``rho`` itself, as the equation is printed.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import check_finite
from anyimagenav.backends.base import FeatureMap
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import camera_yaw_pitch
from anyimagenav.mapping.grid import GridSpec, embed
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.mapping.similarity import (
    Normalisation,
    RelevanceForm,
    best_match_and_mutual_nn,
    dense_relevance,
    mutual_nn_fraction,
    normalise_relevance,
)
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = [
    "GateScore",
    "ProjectedCone",
    "RelevanceGate",
    "RelevanceGateConfig",
    "RelevanceMap",
    "RelevanceMapConfig",
    "calibrate_rays",
    "column_max_depth",
    "cone_mask",
    "fuse_confidence_weighted",
    "gaussian_row_weights",
    "project_relevance",
    "row_weighted_max",
]

GateScore = Literal["s_rel", "mutual_nn"]
Calibration = Literal["none", "goal_quantile"]
FusionValue = Literal["cone", "ray"]
Truncation = Literal["forward", "radial"]


# ---------------------------------------------------------------------- Eq. 2
def gaussian_row_weights(height: int, sigma_rows: float) -> NDArray[np.float64]:
    """Row weights ``W_i = exp(-((i + 0.5) - H/2)^2 / (2 sigma^2))`` (Eq. 2).

    Row ``i`` has its centre at ``i + 0.5`` (the pixel convention), so the
    weights are symmetric about the image midpoint ``H/2``. They are not
    normalised (the paper writes ``W ∝ ...``): the largest is <= 1, so a
    weighted relevance never exceeds the raw one.
    """
    if height < 1:
        raise ShapeError("height", ">= 1", height)
    if not (math.isfinite(sigma_rows) and sigma_rows > 0):
        raise ConfigError(f"sigma_rows must be finite and > 0, got {sigma_rows}")
    off = np.arange(height) + 0.5 - height / 2.0
    return np.asarray(np.exp(-(off**2) / (2.0 * sigma_rows**2)), dtype=np.float64)


def row_weighted_max(relevance: NDArray[np.floating], sigma_rows: float) -> NDArray[np.float64]:
    """Eq. 2: ``s^(j) = max_i (W ⊙ S)^(i, j)``.

    Args:
        relevance: (H', W') relevance image ``S_t``.
        sigma_rows: Gaussian sigma in rows of ``relevance``.

    Returns:
        (W',) one relevance value per image column.
    """
    s = _check_relevance(relevance)
    w = gaussian_row_weights(s.shape[0], sigma_rows)
    return np.asarray((w[:, None] * s).max(axis=0))


def calibrate_rays(
    rays: NDArray[np.floating],
    history: NDArray[np.floating],
    quantiles: tuple[float, float] = (0.5, 0.95),
) -> NDArray[np.float64]:
    """Per-goal calibration of ray values: ``clip((s - q_lo) / (q_hi - q_lo), 0, 1)``.

    ``q_lo`` and ``q_hi`` are quantiles of ``history`` (this goal's earlier ray
    values, the current ones included). Why: raw best-match cosines sit high
    for *every* view -- measured on the built-in procedural apartments, the
    per-view max is 0.97 (median, hand-crafted features) and 0.78
    (EfficientNet-Lite0) for views > 4 m from the goal -- so
    ``S_norm = min(S / theta_relev, 1)`` of Eq. 5 saturates at 1 for every
    frontier and the efficiency terms vanish. Calibrated, a typical ray is 0
    and only rays above this goal's 95th percentile reach 1, whatever the
    backend. When ``q_hi == q_lo`` (constant history), rays above it are 1,
    the rest 0.
    """
    s = np.asarray(rays, dtype=np.float64)
    lo_q, hi_q = np.quantile(np.asarray(history, dtype=np.float64), quantiles)
    span = float(hi_q - lo_q)
    if span <= 1e-12:
        return np.asarray((s > hi_q).astype(np.float64))
    return np.asarray(np.clip((s - lo_q) / span, 0.0, 1.0))


# ---------------------------------------------------------------------- Eq. 3
def cone_mask(phi_rad: NDArray[np.floating] | float, hfov_rad: float) -> NDArray[np.float64]:
    """Eq. 3: ``m(phi) = cos^2(phi / (hfov/2) * pi/2)``, and 0 outside the field of view.

    Args:
        phi_rad: Angle(s) between the ray and the optical axis (sign ignored).
        hfov_rad: Horizontal field of view in radians.
    """
    if not (math.isfinite(hfov_rad) and 0 < hfov_rad < 2 * math.pi):
        raise ConfigError(f"hfov_rad must be in (0, 2 pi), got {hfov_rad}")
    phi = np.abs(np.asarray(phi_rad, dtype=np.float64))
    m = np.cos(phi / (hfov_rad / 2.0) * (math.pi / 2.0)) ** 2
    return np.asarray(np.where(phi <= hfov_rad / 2.0, m, 0.0))


# ---------------------------------------------------------------------- Eq. 4
def column_max_depth(
    depth_m: NDArray[np.floating], n_columns: int, max_depth_m: float | None = None
) -> NDArray[np.float64]:
    """Eq. 4's ``d^(j) = max_i D^(i, j)``, per column of a W'-wide relevance image.

    Relevance column ``j`` covers depth columns ``[j W/W', (j+1) W/W')``; its
    depth is the maximum valid depth over that strip and all rows. Invalid
    pixels (0, negative, NaN, inf) are ignored; a strip without any valid pixel
    gets 0 (the ray reaches nowhere).

    Args:
        depth_m: (H, W) z-depth in metres.
        n_columns: W', the relevance image width.
        max_depth_m: Cap on the result (sensor range); None for no cap.

    Returns:
        (W',) float64 metres.
    """
    if not isinstance(depth_m, np.ndarray) or depth_m.ndim != 2 or min(depth_m.shape) == 0:
        raise ShapeError("depth_m", "a non-empty (H, W) array", getattr(depth_m, "shape", depth_m))
    if n_columns < 1:
        raise ShapeError("n_columns", ">= 1", n_columns)
    d = np.asarray(depth_m, dtype=np.float64)
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
    per_col = d.max(axis=0)
    width = per_col.shape[0]
    strip = np.minimum((np.arange(width) * n_columns) // width, n_columns - 1)
    out = np.zeros(n_columns)
    np.maximum.at(out, strip, per_col)
    if max_depth_m is not None:
        out = np.minimum(out, max_depth_m)
    return out


@dataclass(frozen=True, slots=True, eq=False)
class ProjectedCone:
    """One step's projection on a window of the grid (Eq. 3-4)."""

    window: tuple[int, int, int, int]
    """``(r0, r1, c0, c1)``: the grid slice the arrays below cover."""
    values: NDArray[np.float64]
    """(r1-r0, c1-c0) the per-step relevance cone ``R_t = m * s^(j(p)) * 1(...)`` (Eq. 4)."""
    visible: NDArray[np.bool_]
    """(r1-r0, c1-c0) cells inside the field of view and not beyond their ray's depth."""
    mask: NDArray[np.float64]
    """(r1-r0, c1-c0) the cone mask ``m(phi)`` (Eq. 3), 0 outside ``visible``."""
    rays: NDArray[np.float64]
    """(r1-r0, c1-c0) ``s^(j(p))``, the ray value of each visible cell (0 elsewhere)."""


def project_relevance(
    ray_values: NDArray[np.floating],
    column_depth_m: NDArray[np.floating],
    intrinsics: CameraIntrinsics,
    world_from_cam: NDArray[np.float64],
    spec: GridSpec,
    *,
    truncation: Truncation = "forward",
) -> ProjectedCone:
    """Eq. 3-4: paint the per-step relevance cone ``R_t`` on the grid.

    Args:
        ray_values: (W',) ``s^(j)`` from Eq. 2.
        column_depth_m: (W',) ``d^(j)`` from Eq. 4 (0 = ray reaches nowhere).
        intrinsics: Intrinsics of the full-resolution image (for columns and hfov).
        world_from_cam: (4, 4) camera pose (only its position and yaw are used).
        spec: The BEV grid.
        truncation: ``"forward"`` compares the cell's forward distance with the
            z-depth; ``"radial"`` compares the radial distance (see module docstring).

    Returns:
        A :class:`ProjectedCone` on the bounding box of the field-of-view sector.
    """
    s = np.asarray(ray_values, dtype=np.float64)
    d = np.asarray(column_depth_m, dtype=np.float64)
    if s.ndim != 1 or s.shape != d.shape:
        raise ShapeError("column_depth_m", f"shape {s.shape} (same as ray_values)", d.shape)
    check_finite("ray_values", s)
    check_finite("column_depth_m", d)
    if truncation not in ("forward", "radial"):
        raise ConfigError(f"truncation must be 'forward' or 'radial', got {truncation!r}")
    yaw, _ = camera_yaw_pitch(world_from_cam)
    cam = world_from_cam[:2, 3]
    reach = float(d.max(initial=0.0))
    # Window: the bounding box of the field-of-view sector (radius = the farthest
    # reach along a ray, forward * sec(half hfov)), sampled finely along its arc.
    hfov = math.radians(intrinsics.hfov_deg)
    radius = reach / max(math.cos(hfov / 2.0), 1e-6) if truncation == "forward" else reach
    ang = yaw + np.linspace(-hfov / 2.0, hfov / 2.0, 33)
    px = np.concatenate([[cam[0]], cam[0] + radius * np.cos(ang)])
    py = np.concatenate([[cam[1]], cam[1] + radius * np.sin(ang)])
    ox0, oy0 = spec.origin_xy_m
    c0 = max(0, math.floor((px.min() - ox0) / spec.cell_m) - 1)
    c1 = min(spec.cols, math.floor((px.max() - ox0) / spec.cell_m) + 2)
    r0 = max(0, math.floor((py.min() - oy0) / spec.cell_m) - 1)
    r1 = min(spec.rows, math.floor((py.max() - oy0) / spec.cell_m) + 2)
    shape = (max(0, r1 - r0), max(0, c1 - c0))
    zeros = np.zeros(shape)
    if reach <= 0 or shape[0] == 0 or shape[1] == 0:
        return ProjectedCone((r0, r1, c0, c1), zeros, np.zeros(shape, bool), zeros, zeros.copy())
    ox, oy = spec.origin_xy_m
    xc = ox + (np.arange(c0, c1) + 0.5) * spec.cell_m - cam[0]
    yc = oy + (np.arange(r0, r1) + 0.5) * spec.cell_m - cam[1]
    dx, dy = np.meshgrid(xc, yc)
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    fwd = dx * cy_ + dy * sy_
    lat = dx * sy_ - dy * cy_  # camera +x (image right) is the heading rotated by -90 deg
    in_front = fwd > 1e-9
    safe_f = np.where(in_front, fwd, 1.0)
    u = intrinsics.cx + intrinsics.fx * lat / safe_f
    n_cols = s.shape[0]
    col = np.floor(u / intrinsics.width * n_cols).astype(np.int64)
    in_img = in_front & (u >= 0) & (u < intrinsics.width)
    col = np.clip(col, 0, n_cols - 1)
    phi = np.arctan2(lat, safe_f)
    m = cone_mask(phi, hfov)
    dist = fwd if truncation == "forward" else np.hypot(dx, dy)
    visible = in_img & (np.abs(phi) <= hfov / 2.0) & (dist <= d[col]) & (d[col] > 0)
    rays = np.where(visible, s[col], 0.0)
    mask = np.where(visible, m, 0.0)
    return ProjectedCone((r0, r1, c0, c1), mask * rays, visible, mask, rays)


# ---------------------------------------------------------------------- fusion
def fuse_confidence_weighted(
    value: NDArray[np.float64],
    confidence: NDArray[np.float64],
    new_value: NDArray[np.float64],
    new_confidence: NDArray[np.float64],
    decision_threshold: float = 0.35,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """VLFM's fusion: ``V <- (C V + c v)/(C + c)``, ``C <- (C^2 + c^2)/(C + c)``.

    First, as VLFM does, new observations with ``c < decision_threshold`` *and*
    ``c < C`` are ignored (their ``c`` is set to 0), so a glancing view at the
    edge of the cone cannot overwrite a confident central one. Cells with
    ``C + c = 0`` keep value 0 and confidence 0.

    Returns:
        ``(V, C)`` new arrays.
    """
    c = np.where(
        (new_confidence < decision_threshold) & (new_confidence < confidence), 0.0, new_confidence
    )
    den = confidence + c
    pos = den > 0
    safe = np.where(pos, den, 1.0)
    v = np.where(pos, (confidence * value + c * new_value) / safe, 0.0)
    conf = np.where(pos, (confidence**2 + c**2) / safe, 0.0)
    return v, conf


# ---------------------------------------------------------------------- the map
@dataclass(frozen=True, slots=True)
class RelevanceMapConfig:
    """Settings of :class:`RelevanceMap`."""

    form: RelevanceForm = "best_match"
    """Per-pixel relevance from features: ``"best_match"`` (default, DESIGN.md) or ``"positional"`` (Eq. 1 as printed)."""
    normalisation: Normalisation = "none"
    """Normalisation of ``S_t`` over pixels; see :mod:`anyimagenav.mapping.similarity`."""
    temperature: float = 0.05
    """Softmax temperature for ``normalisation="softmax_sum1"``."""
    clip_negative: bool = True
    """Clip negative relevance to 0 before projecting (cosines can be negative)."""
    sigma_h_fraction: float = 0.25
    """Eq. 2's ``sigma_H`` as a fraction of the relevance image height H'."""
    max_depth_m: float = 5.0
    """Rays are capped at this range (VLFM: 5 m)."""
    truncation: Truncation = "forward"
    """How Eq. 4 compares a cell with its column depth (module docstring)."""
    fusion_value: FusionValue = "cone"
    """What is fused into G: ``"cone"`` = ``R_t`` (Eq. 4, mask included, default) or ``"ray"`` = ``s^(j)``."""
    min_confidence: float = 0.25
    """VLFM's floor: new confidence is ``min + (1 - min) * m(phi)`` inside the visible cone."""
    decision_threshold: float = 0.35
    """VLFM's rule: new confidence below this and below the old one is ignored."""
    mask_unexplored: bool = True
    """With an occupancy map given, zero G and its confidence outside the explored area (VLFM)."""
    calibration: Calibration = "goal_quantile"
    """``"none"``: project the rays of Eq. 2 as they are (the paper). ``"goal_quantile"``
    (default): map each ray value through this goal's own history of ray values,
    ``clip((s - q_low) / (q_high - q_low), 0, 1)``; see :func:`calibrate_rays`."""
    calibration_quantiles: tuple[float, float] = (0.5, 0.95)
    """``(q_low, q_high)`` of the calibration: the median ray maps to 0, the 95th
    percentile to 1."""
    calibration_history: int = 200
    """Frames of ray values kept for the calibration (the current frame included)."""
    calibration_warmup: int = 12
    """While fewer frames than this have been seen, the calibration is fitted mostly to
    the frame itself (its brightest rays map to 1 whatever they show), so the new
    confidence is scaled by ``frames / calibration_warmup``: later, better calibrated
    frames then outweigh the first ones in the fusion. 12 = one look-around at 30 deg.
    1 turns the ramp off."""
    gate_score: GateScore = "mutual_nn"
    """Which view score :attr:`RelevanceMap.last_gate_score` reports when features are given."""
    initial_size_m: float = 24.0
    """Side of the grid created around the first pose when no spec or occupancy map is given."""
    cell_m: float = 0.05
    """Cell size of a self-created grid."""

    def __post_init__(self) -> None:
        if self.form not in ("positional", "best_match"):
            raise ConfigError(f"RelevanceMapConfig.form: unknown {self.form!r}")
        if self.normalisation not in ("none", "sum1", "softmax_sum1"):
            raise ConfigError(f"RelevanceMapConfig.normalisation: unknown {self.normalisation!r}")
        if self.truncation not in ("forward", "radial"):
            raise ConfigError(f"RelevanceMapConfig.truncation: unknown {self.truncation!r}")
        if self.fusion_value not in ("cone", "ray"):
            raise ConfigError(f"RelevanceMapConfig.fusion_value: unknown {self.fusion_value!r}")
        if self.calibration not in ("none", "goal_quantile"):
            raise ConfigError(f"RelevanceMapConfig.calibration: unknown {self.calibration!r}")
        lo, hi = self.calibration_quantiles
        if not 0 <= lo < hi <= 1:
            raise ConfigError("RelevanceMapConfig.calibration_quantiles: need 0 <= low < high <= 1")
        if self.calibration_history < 1:
            raise ConfigError("RelevanceMapConfig.calibration_history must be >= 1")
        if self.calibration_warmup < 1:
            raise ConfigError("RelevanceMapConfig.calibration_warmup must be >= 1")
        if self.gate_score not in ("s_rel", "mutual_nn"):
            raise ConfigError(f"RelevanceMapConfig.gate_score: unknown {self.gate_score!r}")
        for name in ("temperature", "sigma_h_fraction", "max_depth_m", "initial_size_m", "cell_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"RelevanceMapConfig.{name} must be finite and > 0, got {v}")
        if not 0 <= self.min_confidence <= 1 or not 0 <= self.decision_threshold <= 1:
            raise ConfigError("RelevanceMapConfig: min_confidence, decision_threshold in [0, 1]")


class RelevanceMap:
    """The persistent BEV relevance map ``G`` (paper Eq. 1-4, VLFM fusion).

    Args:
        config: Settings; defaults to :class:`RelevanceMapConfig`.
        spec: A starting grid. Without it the grid follows the occupancy map
            passed to :meth:`update`, or is created around the first pose.

    Example:
        >>> rel = RelevanceMap()
        >>> rel.update(obs, current=feat_t, goal=feat_goal, occupancy=occ)  # doctest: +SKIP
        >>> rel.value.shape == occ.spec.shape, rel.s_rel                    # doctest: +SKIP
    """

    def __init__(self, config: RelevanceMapConfig | None = None, spec: GridSpec | None = None):
        self.config = config if config is not None else RelevanceMapConfig()
        self._initial_spec = spec
        self.reset()

    def reset(self) -> None:
        """Forget G and the per-step outputs (a new episode)."""
        self._spec: GridSpec | None = self._initial_spec
        shape = self._spec.shape if self._spec is not None else (1, 1)
        self._value = np.zeros(shape)
        self._conf = np.zeros(shape)
        self.last_cone: ProjectedCone | None = None
        """The last step's projection (``R_t`` on a window), None before any update."""
        self.last_relevance: NDArray[np.float64] | None = None
        """The last relevance image ``S_t`` (H', W') after normalisation and clipping."""
        self.last_rays: NDArray[np.float64] | None = None
        """The last ``s_t`` (W',) from Eq. 2."""
        self.last_column_depth: NDArray[np.float64] | None = None
        """The last ``d_t`` (W',) from Eq. 4."""
        self.s_rel: float = 0.0
        """``S_rel(t) = max_{i,j} S_t^(i,j)`` of the last update (paper Sec. 3.3)."""
        self.last_raw_rays: NDArray[np.float64] | None = None
        """The last ``s_t`` before calibration (equal to ``last_rays`` without it)."""
        self._ray_history: deque[NDArray[np.float64]] = deque(
            maxlen=self.config.calibration_history
        )
        self._frames_seen = 0
        self.last_gate_score: float = 0.0
        """The configured gate score of the last update (``s_rel`` or the mutual-NN fraction)."""

    # ------------------------------------------------------------------ state
    @property
    def spec(self) -> GridSpec:
        """The current grid."""
        if self._spec is None:
            raise ConfigError("RelevanceMap has no grid yet: call update() or pass spec=")
        return self._spec

    @property
    def has_grid(self) -> bool:
        """Whether a grid exists yet."""
        return self._spec is not None

    @property
    def value(self) -> NDArray[np.float64]:
        """(rows, cols) the fused relevance map ``G``."""
        return self._value

    @property
    def confidence(self) -> NDArray[np.float64]:
        """(rows, cols) the fused confidence of ``G``."""
        return self._conf

    def values_on(self, spec: GridSpec) -> NDArray[np.float64]:
        """``G`` resampled on another aligned grid (0 outside this map)."""
        return embed(self._value, self.spec, spec, 0.0)  # type: ignore[return-value]

    def last_cone_on(self, spec: GridSpec | None = None) -> NDArray[np.float64]:
        """The last per-step cone ``R_t`` as a full (rows, cols) array on ``spec`` (default: own)."""
        own = self.spec
        full = np.zeros(own.shape)
        if self.last_cone is not None:
            r0, r1, c0, c1 = self.last_cone.window
            full[r0:r1, c0:c1] = self.last_cone.values
        return full if spec is None or spec == own else embed(full, own, spec, 0.0)  # type: ignore[return-value]

    def _adopt(self, spec: GridSpec) -> None:
        if self._spec is None:
            self._spec = spec
            self._value = np.zeros(spec.shape)
            self._conf = np.zeros(spec.shape)
        elif spec != self._spec:
            self._value = embed(self._value, self._spec, spec, 0.0)  # type: ignore[assignment]
            self._conf = embed(self._conf, self._spec, spec, 0.0)  # type: ignore[assignment]
            self._spec = spec

    # ------------------------------------------------------------------ update
    def update(
        self,
        observation: Observation,
        relevance: NDArray[np.floating] | None = None,
        *,
        current: FeatureMap | None = None,
        goal: FeatureMap | None = None,
        occupancy: OccupancyMap | None = None,
    ) -> ProjectedCone:
        """Project one step's relevance and fuse it into ``G``.

        Give either ``relevance`` (a dense H' x W' image, used as it is apart
        from clipping negatives) or both feature maps ``current`` and ``goal``
        (then the configured form and normalisation compute it).

        Args:
            observation: The frame: depth (Eq. 4), pose and intrinsics.
            relevance: (H', W') relevance image ``S_t``.
            current: Features of the current image.
            goal: Features of the goal image.
            occupancy: If given, G lives on its grid and (``mask_unexplored``)
                is masked by its explored area, as VLFM does. Update the
                occupancy map with the same observation first.

        Returns:
            The per-step :class:`ProjectedCone`.

        Raises:
            ShapeError: Neither or both relevance inputs, or bad shapes.
        """
        cfg = self.config
        if not isinstance(observation, Observation):
            raise ShapeError("observation", "an anyimagenav.types.Observation", type(observation))
        if relevance is not None and (current is not None or goal is not None):
            raise ShapeError(
                "relevance", "either a relevance image or current + goal features", "both"
            )
        gate_score: float | None = None
        if relevance is None:
            if current is None or goal is None:
                raise ShapeError(
                    "relevance", "a relevance image or both current and goal", "neither"
                )
            if cfg.form == "best_match" and cfg.gate_score == "mutual_nn":
                raw, gate_score = best_match_and_mutual_nn(current, goal)
                s = normalise_relevance(raw, cfg.normalisation, cfg.temperature)
            else:
                s = dense_relevance(current, goal, cfg.form, cfg.normalisation, cfg.temperature)
                if cfg.gate_score == "mutual_nn":
                    gate_score = mutual_nn_fraction(current, goal)
        else:
            s = _check_relevance(relevance)
        self.s_rel = float(s.max())
        self.last_gate_score = self.s_rel if gate_score is None else gate_score
        if cfg.clip_negative:
            s = np.maximum(s, 0.0)
        self.last_relevance = s

        if occupancy is not None:
            if not occupancy.has_grid:
                occupancy.ensure_contains(observation.world_from_cam[:2, 3], cfg.max_depth_m)
            self._adopt(occupancy.spec)
        elif self._spec is None:
            self._adopt(
                GridSpec.centered_at(
                    observation.world_from_cam[:2, 3], cfg.initial_size_m, cfg.cell_m
                )
            )
        spec = self.spec

        rays = row_weighted_max(s, cfg.sigma_h_fraction * s.shape[0])  # Eq. 2
        self.last_raw_rays = rays
        warmup = 1.0
        if cfg.calibration == "goal_quantile":
            self._ray_history.append(rays)
            self._frames_seen += 1
            warmup = min(1.0, self._frames_seen / cfg.calibration_warmup)
            rays = calibrate_rays(
                rays, np.concatenate(self._ray_history), cfg.calibration_quantiles
            )
        depth = column_max_depth(observation.depth_m, s.shape[1], cfg.max_depth_m)  # Eq. 4
        cone = project_relevance(
            rays,
            depth,
            observation.intrinsics,
            observation.world_from_cam,
            spec,
            truncation=cfg.truncation,
        )
        self.last_rays, self.last_column_depth, self.last_cone = rays, depth, cone

        r0, r1, c0, c1 = cone.window
        if r1 > r0 and c1 > c0:
            # VLFM confidence: cos^2 remapped into [min_confidence, 1] inside the visible cone.
            new_c = warmup * np.where(
                cone.visible, cfg.min_confidence + (1.0 - cfg.min_confidence) * cone.mask, 0.0
            )
            new_v = cone.values if cfg.fusion_value == "cone" else cone.rays
            if occupancy is not None and cfg.mask_unexplored:
                new_c = np.where(occupancy.explored[r0:r1, c0:c1], new_c, 0.0)
            v, c = fuse_confidence_weighted(
                self._value[r0:r1, c0:c1],
                self._conf[r0:r1, c0:c1],
                new_v,
                new_c,
                cfg.decision_threshold,
            )
            if occupancy is not None and cfg.mask_unexplored:
                # VLFM zeroes G outside the explored area. The explored area only
                # grows and values are only written inside the cone window, so
                # masking the window is the same as masking the whole map.
                seen = occupancy.explored[r0:r1, c0:c1]
                v = np.where(seen, v, 0.0)
                c = np.where(seen, c, 0.0)
            self._value[r0:r1, c0:c1] = v
            self._conf[r0:r1, c0:c1] = c
        return cone


def _check_relevance(relevance: object) -> NDArray[np.float64]:
    if not isinstance(relevance, np.ndarray) or relevance.ndim != 2 or min(relevance.shape) == 0:
        raise ShapeError(
            "relevance", "a non-empty (H', W') array", getattr(relevance, "shape", relevance)
        )
    s = np.asarray(relevance, dtype=np.float64)
    check_finite("relevance", s)
    return s


# ---------------------------------------------------------------------- the gate
_MEASURED_FALLBACK_THETA: dict[str, float] = {
    # The 95th percentile of the mutual-NN fraction over views > 4 m from the goal,
    # measured on the built-in procedural apartments (4 scenes, 24 goals, 216 far
    # and 144 near views, 256 x 256): a 5 % false-gate rate before the per-goal
    # history exists. ROC AUC near (0.5-2 m) vs far: 0.88 and 0.84.
    "handcrafted": 0.22,
    "efficientnet-lite0": 0.27,
}
# Per-backend ``fallback_theta`` for the mutual-NN gate score, read only by
# RelevanceGateConfig.for_backend (the one public door to these measurements).


@dataclass(frozen=True, slots=True)
class RelevanceGateConfig:
    """Settings of :class:`RelevanceGate` (DESIGN.md section 3)."""

    mode: Literal["quantile", "absolute"] = "quantile"
    """``"quantile"``: per-goal adaptive threshold; ``"absolute"``: the paper's fixed theta."""
    quantile: float = 0.95
    """q: the threshold is this quantile of the goal's earlier scores (5 % false-gate rate)."""
    exclude_recent: int = 5
    """The latest this-many scores are left out of the history (they may already be near)."""
    min_history: int = 20
    """Below this many usable history scores, ``fallback_theta`` is used."""
    fallback_theta: float = 0.25
    """Threshold before enough history exists; set it per backend and score."""
    absolute_theta: float = 0.0014
    """The paper's theta on ``S_rel`` (meaningful only for a sum-to-1 normalisation)."""

    @classmethod
    def for_backend(cls, name: str, **changes: object) -> RelevanceGateConfig:
        """The quantile gate with the ``fallback_theta`` measured for feature backend ``name``.

        Measured on the built-in procedural apartments (the 95th percentile of the
        mutual-NN fraction over views > 4 m from the goal): hand-crafted 0.22,
        EfficientNet-Lite0 0.27. Unknown names keep the generic default (0.25).
        ``changes`` override fields.
        """
        theta = _MEASURED_FALLBACK_THETA.get(name, cls().fallback_theta)
        return dataclasses.replace(cls(fallback_theta=theta), **changes)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        if self.mode not in ("quantile", "absolute"):
            raise ConfigError(f"RelevanceGateConfig.mode: unknown {self.mode!r}")
        if not 0 < self.quantile < 1:
            raise ConfigError("RelevanceGateConfig.quantile must be in (0, 1)")
        if self.exclude_recent < 0 or self.min_history < 1:
            raise ConfigError("RelevanceGateConfig: exclude_recent >= 0 and min_history >= 1")
        if not (math.isfinite(self.fallback_theta) and math.isfinite(self.absolute_theta)):
            raise ConfigError("RelevanceGateConfig: thresholds must be finite")


class RelevanceGate:
    """Decides when ``S_rel(t)`` (or a view score) is high enough to verify geometry.

    ``quantile`` mode: at step t the threshold is the q-quantile of this goal's
    scores from steps ``0 .. t - 1 - exclude_recent``; with fewer than
    ``min_history`` of them, ``fallback_theta``. The gate opens when the score
    is strictly above the threshold. Call :meth:`reset` for a new goal.
    """

    def __init__(self, config: RelevanceGateConfig | None = None) -> None:
        self.config = config if config is not None else RelevanceGateConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the score history (a new goal or episode)."""
        self._history: list[float] = []
        self.last_threshold: float = self.threshold()
        """Threshold used by the last :meth:`update`."""

    @property
    def history(self) -> Sequence[float]:
        """Scores seen so far, oldest first."""
        return tuple(self._history)

    def threshold(self) -> float:
        """The threshold the next score will be compared with."""
        cfg = self.config
        if cfg.mode == "absolute":
            return cfg.absolute_theta
        usable = self._history[: max(0, len(self._history) - cfg.exclude_recent)]
        if len(usable) < cfg.min_history:
            return cfg.fallback_theta
        return float(np.quantile(np.asarray(usable), cfg.quantile))

    def update(self, score: float) -> bool:
        """Compare ``score`` with the current threshold, then add it to the history.

        Raises:
            DegenerateInputError: ``score`` is not finite.
        """
        check_finite("score", np.asarray(score, dtype=np.float64))
        thr = self.threshold()
        self.last_threshold = thr
        self._history.append(float(score))
        return float(score) > thr
