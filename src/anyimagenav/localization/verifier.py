"""Geometric verification (paper Eq. 7-8): does the goal image register with recent views?

The geometry backend registers the short window (reference first) plus the
goal image and returns, per view, a raw cross-view attention score and a raw
feature-similarity score to the reference. Each list is min-max normalised
across the m + 1 views (Eq. 7) and the goal's normalised scores are mixed into
``S_conf = w_a * att_norm(goal) + w_f * feat_norm(goal)`` (Eq. 8); the goal is
accepted when ``S_conf > tau``.

Gating by the semantic proximity score ``S_rel(t) > theta`` happens *before*
this call and is the caller's job (the agent uses
:class:`~anyimagenav.mapping.RelevanceGate`); the verifier never looks at
``S_rel``, so it can be tested and reused on its own.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav.backends.base import GeometryBackend, GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ConfigError, DegenerateInputError, ShapeError
from anyimagenav.types import Observation

__all__ = [
    "GeometryVerifier",
    "GeometryVerifierConfig",
    "VerificationResult",
    "minmax_normalise",
    "s_conf_from_scores",
    "views_from_observations",
]


@dataclass(frozen=True, slots=True)
class GeometryVerifierConfig:
    """Defaults are the paper's (Sec. "Geometric Verification")."""

    w_attention: float = 0.5
    """w_a in Eq. 8, weight of the normalised attention score."""
    w_feature: float = 0.5
    """w_f in Eq. 8, weight of the normalised feature-similarity score."""
    tau: float = 0.1
    """Accept when S_conf > tau (the ablation brackets it with 0.05 and 0.15)."""

    def __post_init__(self) -> None:
        for name in ("w_attention", "w_feature"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"GeometryVerifierConfig.{name} must be finite and >= 0")
        if self.w_attention + self.w_feature <= 0:
            raise ConfigError("GeometryVerifierConfig: w_attention + w_feature must be > 0")
        if not math.isfinite(self.tau):
            raise ConfigError("GeometryVerifierConfig.tau must be finite")


def minmax_normalise(scores: ArrayLike) -> NDArray[np.float64]:
    """Min-max normalise a score list to [0, 1] (Eq. 7).

    When every score is equal (``max == min``) the list carries no evidence
    that any view stands out, so every normalised score is defined as 0.0
    (a goal whose scores tie with the window's cannot be accepted on them).

    Args:
        scores: (N,) finite raw scores.

    Returns:
        (N,) normalised scores.

    Raises:
        ShapeError: Not a non-empty 1-D array.
        DegenerateInputError: Non-finite scores.
    """
    arr = np.asarray(scores, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] == 0:
        raise ShapeError("scores", "a non-empty (N,) array", arr.shape)
    if not np.all(np.isfinite(arr)):
        raise DegenerateInputError("scores: contains non-finite values (NaN or inf)")
    lo, hi = float(arr.min()), float(arr.max())
    span = hi - lo
    # Relative tolerance: scores equal up to rounding are treated as equal.
    if span <= 1e-12 * max(1.0, abs(hi), abs(lo)):
        return np.zeros_like(arr)
    out: NDArray[np.float64] = (arr - lo) / span
    return out


def s_conf_from_scores(
    attention: ArrayLike | None,
    feature: ArrayLike | None,
    goal_index: int = -1,
    w_a: float = 0.5,
    w_f: float = 0.5,
) -> float:
    """``S_conf`` of the goal view from raw score lists (Eq. 7-8).

    ``S_conf = w_a * att_norm[goal] + w_f * feat_norm[goal]`` with each list
    min-max normalised over all its views (:func:`minmax_normalise`). A
    backend that provides only one kind of score gives that score the whole
    weight (``S_conf = (w_a + w_f) * norm[goal]``), so tau keeps its meaning.

    Args:
        attention: (N,) raw attention scores to the reference, or None.
        feature: (N,) raw feature similarities to the reference, or None.
        goal_index: Index of the goal view (last by default).
        w_a: Attention weight.
        w_f: Feature weight.

    Returns:
        S_conf in [0, w_a + w_f] (in [0, 1] with the paper's weights).

    Raises:
        DegenerateInputError: Both score lists are None, or the weights of the
            given lists sum to 0, or non-finite scores.
        ShapeError: The lists differ in length or ``goal_index`` is out of range.
    """
    w_a, w_f = float(w_a), float(w_f)
    if w_a < 0 or w_f < 0 or w_a + w_f <= 0:
        raise DegenerateInputError(
            f"s_conf_from_scores: need w_a, w_f >= 0 with w_a + w_f > 0, got {w_a}, {w_f}"
        )
    att = None if attention is None else minmax_normalise(attention)
    feat = None if feature is None else minmax_normalise(feature)
    only = att if att is not None else feat
    if only is None:
        raise DegenerateInputError("s_conf_from_scores: no attention or feature scores given")
    n = only.shape[0]
    if att is not None and feat is not None and feat.shape[0] != n:
        raise ShapeError("feature", f"({n},) like attention", feat.shape)
    if not -n <= goal_index < n:
        raise ShapeError("goal_index", f"an index into {n} views", goal_index)
    if att is not None and feat is not None:
        return float(w_a * att[goal_index] + w_f * feat[goal_index])  # Eq. 8
    # One kind of score only: it takes the whole weight, so S_conf keeps Eq. 8's range.
    return float((w_a + w_f) * only[goal_index])


@dataclass(frozen=True, slots=True, eq=False)
class VerificationResult:
    """Decision of :meth:`GeometryVerifier.verify` with everything it was based on."""

    accepted: bool
    """S_conf > tau and the backend posed the goal view."""
    s_conf: float
    """Eq. 8 confidence of the goal view (0.0 when it could not be computed)."""
    reason: str
    """Why it was rejected ("" when accepted)."""
    attention_raw: NDArray[np.float64] | None = None
    """(m+1,) raw attention scores as the backend gave them (None if it gave none)."""
    feature_raw: NDArray[np.float64] | None = None
    """(m+1,) raw feature similarities (None if the backend gave none)."""
    attention_norm: NDArray[np.float64] | None = None
    """(m+1,) Eq. 7 min-max normalised attention scores."""
    feature_norm: NDArray[np.float64] | None = None
    """(m+1,) Eq. 7 min-max normalised feature scores."""
    prediction: MultiViewPrediction | None = None
    """The backend's full output (poses too), for reuse and diagnostics."""


def views_from_observations(
    frames: Sequence[Observation], goal_view: GeometryView
) -> list[GeometryView]:
    """Backend input: each frame as a posed RGB-D view, then the goal view last."""
    views = [
        GeometryView(
            rgb=f.rgb, depth_m=f.depth_m, intrinsics=f.intrinsics, world_from_cam=f.world_from_cam
        )
        for f in frames
    ]
    views.append(goal_view)
    return views


class GeometryVerifier:
    """Eq. 7-8 verification of the goal image against the short window.

    Args:
        backend: Any :class:`~anyimagenav.backends.base.GeometryBackend`; it
            should fill ``attention_scores`` and/or ``feature_scores``.
        config: Weights, tau and m (paper defaults).
    """

    def __init__(
        self, backend: GeometryBackend, config: GeometryVerifierConfig | None = None
    ) -> None:
        self.backend = backend
        self.config = config or GeometryVerifierConfig()

    def verify(
        self, short_window: Sequence[Observation], goal_view: GeometryView
    ) -> VerificationResult:
        """Register ``short_window`` + goal in one backend call and decide.

        Args:
            short_window: Frames in backend order, reference first (e.g.
                ``KeyframeMemory.short().frames``; its size ``m`` is
                ``KeyframeMemoryConfig.short_m``); used as it is.
            goal_view: The goal image (usually rgb only, maybe intrinsics).

        Returns:
            The decision. A rejection is a normal result: an empty window, a
            backend that returned no scores, or a goal the backend could not pose.

        Raises:
            BackendError: The backend raised, or returned a prediction with the
                wrong number of views (the agent catches this and keeps exploring).
        """
        frames = list(short_window)
        if not frames:
            return VerificationResult(accepted=False, s_conf=0.0, reason="empty short window")
        views = views_from_observations(frames, goal_view)
        try:
            pred = self.backend.infer(views)
        except BackendError:
            raise
        except Exception as exc:  # a user's backend may raise anything; report it typed
            raise BackendError(
                f"geometry backend {getattr(self.backend, 'name', '?')!r} "
                f"failed in verification: {exc!r}"
            ) from exc
        if not isinstance(pred, MultiViewPrediction) or pred.n_views != len(views):
            got = pred.n_views if isinstance(pred, MultiViewPrediction) else type(pred).__name__
            raise BackendError(f"geometry backend returned {got} views for {len(views)} inputs")
        att, feat = pred.attention_scores, pred.feature_scores
        if att is None and feat is None:
            return VerificationResult(
                accepted=False,
                s_conf=0.0,
                reason="backend returned neither attention nor feature scores",
                prediction=pred,
            )
        cfg = self.config
        att_norm = None if att is None else minmax_normalise(att)
        feat_norm = None if feat is None else minmax_normalise(feat)
        s_conf = s_conf_from_scores(att, feat, -1, cfg.w_attention, cfg.w_feature)
        reason = ""
        if pred.pose_valid is not None and not bool(pred.pose_valid[-1]):
            reason = "backend could not pose the goal view"
        elif not s_conf > cfg.tau:
            reason = f"S_conf {s_conf:.3f} <= tau {cfg.tau}"
        return VerificationResult(
            accepted=reason == "",
            s_conf=s_conf,
            reason=reason,
            attention_raw=att,
            feature_raw=feat,
            attention_norm=att_norm,
            feature_norm=feat_norm,
            prediction=pred,
        )
