"""Last-meter localization (paper Sec. "Last-Meter Localization", Eq. 9).

The long window plus the goal image go through the geometry backend in one
call; the predicted keyframe poses are aligned to the recorded (odometry)
poses by :class:`~anyimagenav.geometry.Sim3Aligner` (Umeyama + orientation
correction), and the same transform maps the predicted goal pose into the
world: ``T_g* = (s, R_or R, t) . T_g_hat``.

Two deviations from the paper's recipe, both measured (DESIGN.md section 3):

* where the backend predicts depth, the Sim(3) scale is taken from the
  robot's metric depth against the predicted depth (robust median ratio over
  pixels valid in both) instead of from the camera centres, whose spread on a
  short window is small and makes scale the largest error source;
* the estimate is gated on the aligner's *predicted goal error* (from the
  residuals, the spread and the goal's distance from the keyframes), not only
  on counting positions.

Backends that return metric world poses (``frame == "world"``, the weight-free
one) skip the alignment; their goal pose is used as it is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from anyimagenav.backends.base import GeometryBackend, GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ConfigError, ConventionError, DegenerateInputError
from anyimagenav.geometry.sim3 import Sim3Aligner, Sim3AlignerConfig
from anyimagenav.geometry.transforms import camera_yaw_pitch
from anyimagenav.localization.keyframes import position_spread
from anyimagenav.localization.verifier import views_from_observations
from anyimagenav.types import Observation

__all__ = [
    "LastMeterLocalizer",
    "LastMeterLocalizerConfig",
    "LocalizationQuality",
    "LocalizationResult",
    "depth_scale",
]

ScaleSource = Literal["depth", "centres", "world"]


@dataclass(frozen=True, slots=True)
class LastMeterLocalizerConfig:
    """Acceptance gates and the depth-scale estimator of :class:`LastMeterLocalizer`."""

    max_goal_error_m: float = 0.20
    """Reject when the aligner's predicted goal error exceeds this (DESIGN.md: a 0.2 m
    gate kept 47 % of windows and cut the p90 error from 0.56 m to 0.23 m)."""
    max_rms_residual_m: float = 0.25
    """Reject when the RMS keyframe residual after alignment exceeds this."""
    reject_ill_conditioned: bool = True
    """Reject when the aligner reports an ill-conditioned (degenerate) fit."""
    depth_scale: bool = True
    """Take the Sim(3) scale from metric vs predicted depth when the backend predicts depth."""
    min_depth_pixels: int = 200
    """Pixels valid in both depths needed for the depth scale (else centre-based scale)."""
    max_depth_m: float = 10.0
    """Metric depths beyond this are ignored for the scale (sensor range)."""
    min_views: int = 2
    """Keyframes (besides the goal) needed to try at all."""

    def __post_init__(self) -> None:
        for name in ("max_goal_error_m", "max_rms_residual_m", "max_depth_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"LastMeterLocalizerConfig.{name} must be finite and > 0")
        if self.min_depth_pixels < 1:
            raise ConfigError("LastMeterLocalizerConfig.min_depth_pixels must be >= 1")
        if self.min_views < 1:
            raise ConfigError("LastMeterLocalizerConfig.min_views must be >= 1")


@dataclass(frozen=True, slots=True, eq=False)
class LocalizationQuality:
    """How much to trust a goal estimate."""

    scale: float
    """Sim(3) scale applied to the prediction (1.0 for world-frame predictions)."""
    scale_source: ScaleSource
    """"depth" (metric vs predicted depth), "centres" (Umeyama) or "world" (no alignment)."""
    residuals_m: NDArray[np.float64]
    """(K,) keyframe camera-centre residuals after alignment, metres."""
    rms_residual_m: float
    """Root mean square of ``residuals_m``."""
    ill_conditioned: bool
    """The aligner's verdict on the fit's conditioning."""
    predicted_goal_error_m: float
    """The aligner's predicted goal position error (0.0 for world-frame predictions
    unless the backend reports one in ``extras['goal_error_m']``)."""
    spread_singular_values: NDArray[np.float64]
    """(3,) RMS extents of the recorded keyframe positions (conditioning)."""
    n_keyframes: int
    """Keyframes registered with the goal."""


@dataclass(frozen=True, slots=True, eq=False)
class LocalizationResult:
    """Goal pose estimate ``T_g*`` in the world frame, with its quality report."""

    accepted: bool
    """Whether every gate passed."""
    reason: str
    """Why it was rejected ("" when accepted)."""
    goal_world_from_cam: NDArray[np.float64] | None = None
    """(4, 4) estimated goal camera pose (None if none could be computed)."""
    quality: LocalizationQuality | None = None
    """The quality report (None if the backend output was unusable)."""
    prediction: MultiViewPrediction | None = None
    """The backend's raw output."""

    @property
    def position_xy(self) -> NDArray[np.float64] | None:
        """(2,) goal position on the ground plane, metres (None without an estimate)."""
        if self.goal_world_from_cam is None:
            return None
        return np.array(self.goal_world_from_cam[:2, 3], dtype=np.float64)

    @property
    def yaw_rad(self) -> float | None:
        """Goal heading (CCW about +Z from +X), None without an estimate or when vertical."""
        if self.goal_world_from_cam is None:
            return None
        try:
            return camera_yaw_pitch(self.goal_world_from_cam)[0]
        except DegenerateInputError:
            return None


def _resize_nearest(img: NDArray[np.floating], shape: tuple[int, int]) -> NDArray[np.floating]:
    """Nearest-pixel resampling of an (h, w) map to ``shape`` (pixel centres aligned)."""
    h, w = img.shape
    if (h, w) == shape:
        return img
    rows = np.minimum(((np.arange(shape[0]) + 0.5) * h / shape[0]).astype(np.intp), h - 1)
    cols = np.minimum(((np.arange(shape[1]) + 0.5) * w / shape[1]).astype(np.intp), w - 1)
    out: NDArray[np.floating] = img[rows[:, None], cols[None, :]]
    return out


def depth_scale(
    metric_depths: Sequence[NDArray[np.floating]],
    predicted_depths: Sequence[NDArray[np.floating]],
    *,
    max_depth_m: float = 10.0,
    min_pixels: int = 200,
) -> float | None:
    """Metric-over-predicted depth scale: the median of ``D_metric / D_pred``.

    Predicted maps are resampled (nearest) to each metric map's size. Pixels
    count when both depths are finite and > 0 and the metric one is at most
    ``max_depth_m``. The median makes it robust to outliers (sky, glass,
    mismatched edges).

    Args:
        metric_depths: K (H, W) metric z-depths, 0 = invalid.
        predicted_depths: K (h, w) depths in the model's scale.
        max_depth_m: Upper bound on metric depths used.
        min_pixels: Fewer valid pixels than this gives None.

    Returns:
        The scale ``s`` with ``metric ~ s * predicted``, or None when there
        are too few valid pixels or the ratio is not positive and finite.
    """
    ratios: list[NDArray[np.float64]] = []
    for metric, pred in zip(metric_depths, predicted_depths):
        m = np.asarray(metric, dtype=np.float64)
        p = _resize_nearest(np.asarray(pred, dtype=np.float64), (m.shape[0], m.shape[1]))
        ok = np.isfinite(m) & np.isfinite(p) & (m > 0) & (m <= max_depth_m) & (p > 1e-9)
        if ok.any():
            ratios.append(m[ok] / p[ok])
    if not ratios:
        return None
    all_r = np.concatenate(ratios)
    if all_r.size < min_pixels:
        return None
    s = float(np.median(all_r))
    return s if math.isfinite(s) and s > 0 else None


class LastMeterLocalizer:
    """Goal pose from the long window: one backend call, then Sim(3) alignment.

    Args:
        backend: Any :class:`~anyimagenav.backends.base.GeometryBackend`.
        aligner: The :class:`~anyimagenav.geometry.Sim3Aligner` to use (a
            default one when None). Its ill-conditioned and undetermined cases
            (DegenerateInputError) become rejections with the reason.
        config: Gates and the depth-scale estimator.
    """

    def __init__(
        self,
        backend: GeometryBackend,
        aligner: Sim3Aligner | None = None,
        config: LastMeterLocalizerConfig | None = None,
    ) -> None:
        self.backend = backend
        # Backends' rotations are validated at 1e-4 (MultiViewPrediction); match that.
        self.aligner = (
            aligner if aligner is not None else Sim3Aligner(Sim3AlignerConfig(rotation_atol=1e-4))
        )
        self.config = config or LastMeterLocalizerConfig()

    def localize(
        self, long_window: Sequence[Observation], goal_view: GeometryView
    ) -> LocalizationResult:
        """Estimate the goal camera pose ``T_g*`` in the world frame.

        Args:
            long_window: Keyframes with recorded poses and metric depth (e.g.
                ``KeyframeMemory.long().frames``); view 0 is the backend's reference.
            goal_view: The goal image.

        Returns:
            The estimate and its quality; rejections (too few keyframes, an
            unposed goal, a degenerate or poor alignment, a large predicted
            goal error) are normal results with a reason.

        Raises:
            BackendError: The backend raised, returned the wrong number of
                views, or returned non-finite poses.
        """
        cfg = self.config
        frames = list(long_window)
        if len(frames) < cfg.min_views:
            return LocalizationResult(
                accepted=False, reason=f"{len(frames)} keyframes < min_views {cfg.min_views}"
            )
        views = views_from_observations(frames, goal_view)
        try:
            pred = self.backend.infer(views)
        except BackendError:
            raise
        except Exception as exc:  # a user's backend may raise anything; report it typed
            raise BackendError(
                f"geometry backend {getattr(self.backend, 'name', '?')!r} failed in "
                f"localization: {exc!r}"
            ) from exc
        return self.localize_prediction(frames, pred)

    def localize_prediction(
        self, long_window: Sequence[Observation], prediction: MultiViewPrediction
    ) -> LocalizationResult:
        """The alignment half of :meth:`localize`, on a prediction already made.

        Use it to reuse a backend output, e.g. the verifier's on the short
        window (views = the frames in order, then the goal). No backend call.

        Args:
            long_window: The frames the prediction was made on, in the same order.
            prediction: The backend's output for those frames plus the goal (last).

        Returns:
            As :meth:`localize`.

        Raises:
            BackendError: The prediction has the wrong number of views or non-finite poses.
        """
        cfg = self.config
        frames = list(long_window)
        pred = prediction
        n_expected = len(frames) + 1
        if not isinstance(pred, MultiViewPrediction) or pred.n_views != n_expected:
            got = pred.n_views if isinstance(pred, MultiViewPrediction) else type(pred).__name__
            raise BackendError(f"geometry backend returned {got} views for {n_expected} inputs")
        if not np.all(np.isfinite(pred.world_from_cam)):
            raise BackendError("geometry backend returned non-finite poses")
        if len(frames) < cfg.min_views:
            return LocalizationResult(
                accepted=False,
                reason=f"{len(frames)} keyframes < min_views {cfg.min_views}",
                prediction=pred,
            )
        k = len(frames)
        ref = np.stack([f.world_from_cam for f in frames])
        spread = position_spread(ref[:, :3, 3])
        valid = np.ones(pred.n_views, bool) if pred.pose_valid is None else pred.pose_valid
        if not bool(valid[-1]):
            return LocalizationResult(
                accepted=False, reason="backend could not pose the goal view", prediction=pred
            )
        if pred.frame == "world":
            return self._world_frame_result(pred, ref, spread, valid)
        keep = np.flatnonzero(valid[:k])
        if keep.size < cfg.min_views:
            return LocalizationResult(
                accepted=False,
                reason=f"backend posed {keep.size} keyframes < min_views {cfg.min_views}",
                prediction=pred,
            )
        scale: float | None = None
        if cfg.depth_scale and pred.depth is not None:
            scale = depth_scale(
                [frames[i].depth_m for i in keep],
                [pred.depth[i] for i in keep],
                max_depth_m=cfg.max_depth_m,
                min_pixels=cfg.min_depth_pixels,
            )
        try:
            alignment = self.aligner.align(pred.world_from_cam[keep], ref[keep], scale=scale)
            goal = np.asarray(alignment.apply(pred.world_from_cam[-1]), dtype=np.float64)
            goal_err = float(alignment.predicted_goal_error_m(goal))
        except (DegenerateInputError, ConventionError) as exc:
            return LocalizationResult(
                accepted=False, reason=f"degenerate alignment: {exc}", prediction=pred
            )
        residuals = np.asarray(alignment.residuals_m, dtype=np.float64)
        quality = LocalizationQuality(
            scale=float(alignment.transform.scale),
            scale_source="depth" if scale is not None else "centres",
            residuals_m=residuals,
            rms_residual_m=_rms(residuals),
            ill_conditioned=bool(alignment.ill_conditioned),
            predicted_goal_error_m=goal_err,
            spread_singular_values=spread,
            n_keyframes=int(keep.size),
        )
        reason = self._gate(goal, quality)
        return LocalizationResult(
            accepted=reason == "",
            reason=reason,
            goal_world_from_cam=goal if np.all(np.isfinite(goal)) else None,
            quality=quality,
            prediction=pred,
        )

    def _world_frame_result(
        self,
        pred: MultiViewPrediction,
        ref: NDArray[np.float64],
        spread: NDArray[np.float64],
        valid: NDArray[np.bool_],
    ) -> LocalizationResult:
        k = ref.shape[0]
        keep = np.flatnonzero(valid[:k])
        residuals = np.linalg.norm(pred.world_from_cam[keep, :3, 3] - ref[keep, :3, 3], axis=1)
        reported = pred.extras.get("goal_error_m", 0.0)
        goal_err = float(reported) if isinstance(reported, (int, float)) else 0.0
        quality = LocalizationQuality(
            scale=1.0,
            scale_source="world",
            residuals_m=residuals,
            rms_residual_m=_rms(residuals),
            ill_conditioned=False,
            predicted_goal_error_m=goal_err,
            spread_singular_values=spread,
            n_keyframes=int(keep.size),
        )
        goal = np.array(pred.world_from_cam[-1], dtype=np.float64)
        reason = self._gate(goal, quality)
        return LocalizationResult(
            accepted=reason == "",
            reason=reason,
            goal_world_from_cam=goal,
            quality=quality,
            prediction=pred,
        )

    def _gate(self, goal: NDArray[np.float64], q: LocalizationQuality) -> str:
        cfg = self.config
        if not np.all(np.isfinite(goal)):
            return "non-finite goal pose after alignment"
        if cfg.reject_ill_conditioned and q.ill_conditioned:
            return "ill-conditioned alignment"
        if not math.isfinite(q.predicted_goal_error_m) or (
            q.predicted_goal_error_m > cfg.max_goal_error_m
        ):
            return (
                f"predicted goal error {q.predicted_goal_error_m:.3f} m > "
                f"max_goal_error_m {cfg.max_goal_error_m}"
            )
        if not q.rms_residual_m <= cfg.max_rms_residual_m:
            return (
                f"RMS keyframe residual {q.rms_residual_m:.3f} m > "
                f"max_rms_residual_m {cfg.max_rms_residual_m}"
            )
        return ""


def _rms(x: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else 0.0
