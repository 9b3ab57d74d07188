"""Frontier selection with the paper's gated weighting (Eq. 5) and hysteresis.

``score(f) = w_s S_norm + (1 - S_norm)(w_d D_norm + w_h H_norm) + w_e E_norm``

with (DESIGN.md section 3)

- ``Norm(x) = 0.5 + 0.5 tanh((x - mean(x)) / std(x))`` over the scored
  frontiers (population std). When ``std <= std_epsilon`` -- one frontier, or
  all values equal -- ``Norm`` is 0.5 for every frontier: no information.
- ``S_norm = min(S / theta_relev, 1)`` (negative S is clipped to 0).
- ``D_norm = Norm(1 / D)`` with ``D`` clamped below at ``min_distance_m`` (one
  5 cm cell), so a frontier under the agent scores as the nearest, not inf.
- ``H_norm = Norm(1 - A / 180)``, A the heading deviation in degrees.
- ``E_norm = Norm(E)``.

Frontiers with non-finite ``D`` (unreachable) get score ``-inf``, are never
chosen, and do not enter the ``Norm`` statistics. Ties break toward the
smaller ``D``, then the lower index; indices always refer to the order the
frontiers were passed in (VLFM's fallback mixes sorted and unsorted indices
and picks the *farthest* frontier; neither happens here).

Hysteresis: :meth:`FrontierScorer.select` keeps the current target while a
frontier still exists within ``match_radius_m`` of it, the agent has not
reached it, and no other frontier beats its score by ``hysteresis_margin``.
A margin in score units alone cannot stop flip-flopping: ``Norm`` is
scale-free, so with two frontiers *any* difference in ``1/D`` becomes
``z = +-1`` (``D_norm`` 0.12 vs 0.88, a 0.42 score gap). The current target's
``D`` is therefore also discounted by ``sticky_distance_factor`` before
normalising: another frontier must be truly closer to win on distance.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping.frontiers import Frontier

__all__ = [
    "ABLATION_PRESETS",
    "FrontierChoice",
    "FrontierScorer",
    "FrontierScorerConfig",
    "FrontierScores",
    "frontier_scores",
    "tanh_norm",
]


@dataclass(frozen=True, slots=True)
class FrontierScorerConfig:
    """Settings of :class:`FrontierScorer` (paper Eq. 5 defaults)."""

    w_s: float = 0.60
    """Weight of the semantic pull ``S_norm``."""
    w_d: float = 0.55
    """Weight of the distance term ``D_norm`` (suppressed by ``1 - S_norm``)."""
    w_h: float = 0.35
    """Weight of the heading term ``H_norm`` (suppressed by ``1 - S_norm``)."""
    w_e: float = 0.10
    """Weight of the coverage term ``E_norm``."""
    theta_relev: float = 0.75
    """``S_norm = min(S / theta_relev, 1)``, in the units of ``G``. The default suits the
    calibrated map (``RelevanceMapConfig.calibration="goal_quantile"``, G in [0, 1], 1 =
    above this goal's 95th percentile). Raw best-match cosines (``calibration="none"``)
    sit at 0.78-0.97 for views far from the goal, so any theta below that saturates
    S_norm at 1 for every frontier and the efficiency terms of Eq. 5 vanish."""
    min_distance_m: float = 0.05
    """``D`` is clamped below at this (one cell) before ``1 / D``."""
    std_epsilon: float = 1e-9
    """``Norm`` returns 0.5 when the std is at most this."""
    hysteresis_margin: float = 0.05
    """Another frontier must beat the current target's score by this to replace it."""
    match_radius_m: float = 0.5
    """A frontier within this of the current target's waypoint is "the same" target."""
    reach_radius_m: float = 0.75
    """The current target is dropped once the agent is within this of it; matches
    ``SafeFMMPlannerConfig`` (``goal_radius_m`` 0.5 + ``stop_distance_m`` 0.25), where the
    planner reports it reached -- a smaller value keeps a target the planner says STOP to."""
    sticky_distance_factor: float = 0.8
    """The current target's ``D`` is multiplied by this before scoring (1 = no stickiness)."""

    def __post_init__(self) -> None:
        for name in ("w_s", "w_d", "w_h", "w_e", "hysteresis_margin", "std_epsilon"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"FrontierScorerConfig.{name} must be finite and >= 0, got {v}")
        if not 0 < self.sticky_distance_factor <= 1:
            raise ConfigError("FrontierScorerConfig.sticky_distance_factor must be in (0, 1]")
        for name in ("theta_relev", "min_distance_m", "match_radius_m", "reach_radius_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"FrontierScorerConfig.{name} must be finite and > 0, got {v}")

    @classmethod
    def preset(cls, name: str) -> FrontierScorerConfig:
        """One of :data:`ABLATION_PRESETS` (``"full"``, ``"s_only"``, ``"d_only"``, ``"e_only"``).

        Raises:
            ConfigError: Unknown name.
        """
        if name not in ABLATION_PRESETS:
            raise ConfigError(
                f"unknown frontier scorer preset {name!r}; choose from {sorted(ABLATION_PRESETS)}"
            )
        return ABLATION_PRESETS[name]


ABLATION_PRESETS: dict[str, FrontierScorerConfig] = {
    # The paper's full gated score (Eq. 5).
    "full": FrontierScorerConfig(),
    # Semantic relevance only: go where G is highest (ties by distance).
    "s_only": FrontierScorerConfig(w_s=1.0, w_d=0.0, w_h=0.0, w_e=0.0),
    # Geodesic distance only: nearest frontier first (classic frontier exploration).
    "d_only": FrontierScorerConfig(w_s=0.0, w_d=1.0, w_h=0.0, w_e=0.0),
    # Information gain only: the most unexplored surroundings first.
    "e_only": FrontierScorerConfig(w_s=0.0, w_d=0.0, w_h=0.0, w_e=1.0),
}
"""Single-factor ablation rows of the paper's frontier-scoring study, plus the full score."""


def tanh_norm(x: NDArray[np.floating], std_epsilon: float = 1e-9) -> NDArray[np.float64]:
    """``Norm(x) = 0.5 + 0.5 tanh((x - mean) / std)`` (population std); 0.5 when std <= eps."""
    v = np.asarray(x, dtype=np.float64)
    if v.size == 0:
        return np.zeros(0)
    std = float(v.std())
    if not std > std_epsilon:
        return np.full(v.shape, 0.5)
    return np.asarray(0.5 + 0.5 * np.tanh((v - v.mean()) / std))


@dataclass(frozen=True, slots=True, eq=False)
class FrontierScores:
    """Eq. 5 per frontier, with every normalised term (NaN where not scored)."""

    score: NDArray[np.float64]
    """(N,) composite score; ``-inf`` for unreachable frontiers."""
    s_norm: NDArray[np.float64]
    """(N,) ``min(S / theta_relev, 1)``."""
    d_norm: NDArray[np.float64]
    """(N,) ``Norm(1 / D)``."""
    h_norm: NDArray[np.float64]
    """(N,) ``Norm(1 - A / 180)``."""
    e_norm: NDArray[np.float64]
    """(N,) ``Norm(E)``."""
    valid: NDArray[np.bool_]
    """(N,) frontiers that were scored (finite D)."""

    def best(self, distance_m: NDArray[np.float64] | None = None) -> int | None:
        """Index of the best valid frontier (ties: smaller D, then lower index), or None."""
        if not self.valid.any():
            return None
        idx = np.flatnonzero(self.valid)
        s = self.score[idx]
        top = idx[s >= s.max() - 1e-12]
        if distance_m is not None and top.size > 1:
            top = top[np.argsort(np.asarray(distance_m)[top], kind="stable")]
        return int(top[0])


def frontier_scores(
    relevance: ArrayLike,
    distance_m: ArrayLike,
    heading_deviation_deg: ArrayLike,
    info_gain: ArrayLike,
    config: FrontierScorerConfig | None = None,
) -> FrontierScores:
    """Eq. 5 on arrays: ``S``, ``D`` (metres), ``A`` (degrees), ``E`` -> scores.

    Args:
        relevance: (N,) ``S``.
        distance_m: (N,) geodesic ``D``; inf (unreachable) frontiers are not scored.
        heading_deviation_deg: (N,) ``A`` in [0, 180].
        info_gain: (N,) ``E`` in [0, 1].
        config: Weights and normalisation settings.

    Raises:
        ShapeError: Arrays of different lengths.
        DegenerateInputError: NaN or inf in S, A or E, or NaN in D.
    """
    cfg = config if config is not None else FrontierScorerConfig()
    s = as_array("relevance", relevance, (None,))
    n = s.shape[0]
    d = as_array("distance_m", distance_m, (n,), finite=False)
    a = as_array("heading_deviation_deg", heading_deviation_deg, (n,))
    e = as_array("info_gain", info_gain, (n,))
    if np.isnan(d).any():
        raise ShapeError("distance_m", "no NaN (use inf for unreachable)", "NaN")
    valid = np.isfinite(d)
    nan = np.full(n, np.nan)
    s_norm, d_norm, h_norm, e_norm = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    score = np.full(n, -np.inf)
    if valid.any():
        sv = np.minimum(np.maximum(s[valid], 0.0) / cfg.theta_relev, 1.0)
        dv = tanh_norm(1.0 / np.maximum(d[valid], cfg.min_distance_m), cfg.std_epsilon)
        hv = tanh_norm(1.0 - np.clip(a[valid], 0.0, 180.0) / 180.0, cfg.std_epsilon)
        ev = tanh_norm(e[valid], cfg.std_epsilon)
        # Eq. 5: the (1 - S_norm) gate suppresses efficiency near semantic evidence.
        score[valid] = cfg.w_s * sv + (1.0 - sv) * (cfg.w_d * dv + cfg.w_h * hv) + cfg.w_e * ev
        s_norm[valid], d_norm[valid], h_norm[valid], e_norm[valid] = sv, dv, hv, ev
    return FrontierScores(score, s_norm, d_norm, h_norm, e_norm, valid)


@dataclass(frozen=True, slots=True, eq=False)
class FrontierChoice:
    """What :meth:`FrontierScorer.select` decided."""

    index: int | None
    """Index into the frontiers passed in, or None when none is usable."""
    frontier: Frontier | None
    """The chosen frontier, or None."""
    scores: FrontierScores
    """Eq. 5 for every frontier."""
    switched: bool
    """Whether the target changed (or was set for the first time)."""


class FrontierScorer:
    """Eq. 5 scoring plus target hysteresis; see the module docstring.

    Example:
        >>> scorer = FrontierScorer()
        >>> choice = scorer.select(frontiers, agent_xy, agent_yaw)   # doctest: +SKIP
    """

    def __init__(self, config: FrontierScorerConfig | None = None) -> None:
        self.config = config if config is not None else FrontierScorerConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the current target."""
        self.target_xy: NDArray[np.float64] | None = None
        """Waypoint of the current target frontier, or None."""

    def score(
        self,
        frontiers: Sequence[Frontier],
        distance_m: ArrayLike | None = None,
        heading_deviation_deg: ArrayLike | None = None,
    ) -> FrontierScores:
        """Eq. 5 for frontiers; ``S`` and ``E`` come from them.

        Args:
            frontiers: The candidates.
            distance_m: (N,) geodesic ``D``; defaults to each frontier's ``distance_m``.
            heading_deviation_deg: (N,) ``A``; defaults to 0 (then ``H_norm`` = 0.5).
        """
        n = len(frontiers)
        s = np.array([f.relevance for f in frontiers], dtype=np.float64)
        e = np.array([f.info_gain for f in frontiers], dtype=np.float64)
        d = (
            np.array([f.distance_m for f in frontiers], dtype=np.float64)
            if distance_m is None
            else np.asarray(distance_m, dtype=np.float64)
        )
        a = np.zeros(n) if heading_deviation_deg is None else heading_deviation_deg
        return frontier_scores(s, d, a, e, self.config)

    def select(
        self,
        frontiers: Sequence[Frontier],
        agent_xy: ArrayLike,
        distance_m: ArrayLike | None = None,
        heading_deviation_deg: ArrayLike | None = None,
    ) -> FrontierChoice:
        """Score the frontiers and pick the target, with hysteresis.

        Args:
            frontiers: The candidates (possibly empty).
            agent_xy: (2,) agent world (x, y), for the reached check.
            distance_m: (N,) geodesic ``D`` (default: each frontier's ``distance_m``;
                NaN entries -- no distance field -- become the straight-line distance).
            heading_deviation_deg: (N,) ``A`` in degrees (default 0).

        Returns:
            A :class:`FrontierChoice`; ``index`` None when no frontier is usable
            (then the current target is cleared).
        """
        cfg = self.config
        agent = as_array("agent_xy", agent_xy, (2,))
        n = len(frontiers)
        d = np.array(
            [f.distance_m for f in frontiers] if distance_m is None else distance_m,
            dtype=np.float64,
        ).reshape(-1)
        if d.shape != (n,):
            raise ShapeError("distance_m", f"({n},) (one per frontier)", d.shape)
        if n and np.isnan(d).any():
            # Frontiers extracted without a distance field: fall back to the
            # straight-line distance (a lower bound of the geodesic D).
            wps = np.stack([f.waypoint_xy for f in frontiers])
            d = np.where(np.isnan(d), np.hypot(*(wps - agent).T), d)
        keep: int | None = None
        target = self.target_xy
        if target is not None and n and float(np.hypot(*(agent - target))) > cfg.reach_radius_m:
            wps = np.stack([f.waypoint_xy for f in frontiers])
            gap = np.hypot(*(wps - target).T)
            near = np.flatnonzero((gap <= cfg.match_radius_m) & np.isfinite(d))
            if near.size:
                keep = int(near[np.argmin(gap[near])])
        d_scored = d.copy()
        if keep is not None:
            d_scored[keep] *= cfg.sticky_distance_factor
        scores = self.score(frontiers, d_scored, heading_deviation_deg)
        best = scores.best(d_scored)
        if best is None:
            self.target_xy = None
            return FrontierChoice(None, None, scores, switched=False)
        if keep is not None and scores.score[best] < scores.score[keep] + cfg.hysteresis_margin:
            chosen, switched = keep, False
        else:
            chosen, switched = best, keep is None or best != keep
        self.target_xy = frontiers[chosen].waypoint_xy.copy()
        return FrontierChoice(chosen, frontiers[chosen], scores, switched)

    def with_config(self, **changes: float) -> FrontierScorer:
        """A new scorer with some config fields replaced (and no target)."""
        return FrontierScorer(dataclasses.replace(self.config, **changes))  # type: ignore[arg-type]
