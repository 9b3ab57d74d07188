"""Weight-free geometry backend: register the goal image against posed RGB-D keyframes.

No network and no weights. The agent already knows each keyframe's depth,
intrinsics and odometry pose, so the goal camera is a PnP problem:

1. SIFT keypoints (RootSIFT descriptors) in the goal and in every keyframe;
   matches pass Lowe's ratio test and a mutual-nearest-neighbour check.
2. Keyframe keypoints are lifted to 3-D world points with their depth
   (bilinear, rejected near depth edges) and pose.
3. ``cv2.solvePnPRansac`` (SQPnP, falling back to EPnP and the iterative
   solver when OpenCV's occasional SQPnP assertion fires), its iterations
   capped at what finding a ``min_inliers``-inlier pose with
   ``ransac_confidence`` needs (fewer inliers are rejected anyway), then
   Levenberg-Marquardt refinement on the inliers.
4. When the goal's intrinsics are unknown (a user's photo), RANSAC runs over a
   grid of horizontal fields of view, the best inlier count wins, and the
   focal length is refined jointly with the pose.
5. A photometric self-check warps the supporting keyframes into the goal view
   with the estimated pose and their depth and correlates them with the goal
   image (zero-mean NCC): a confident but wrong pose (repeated objects,
   texture-poor walls) warps the wrong pixels and is rejected. Repeated
   structure supports several consistent poses, so RANSAC is re-run on the
   outliers (up to ``max_hypotheses``) and the photometrically best pose wins.
6. Inlier gate (``min_inliers``, 12) and NCC gate (``min_ncc``).

Everything is deterministic: OpenCV's classic RANSAC uses a fixed internal
seed (USAC, ``ransac_method="usac"``, is seeded by ``ransac_seed``), and the
SIFT and match caches are keyed by pixel content, so a cache hit returns what a
recomputation would.

Measured on synthetic textured rooms (DESIGN.md section 4): goals 0.5-3 m and
up to 60 deg from the nearest of 6 keyframes registered with median error
0.6 cm / 0.09 deg; photos of another room reach ~6 chance inliers, below the
12-inlier gate.

**View order.** Views with a ``world_from_cam`` and ``depth_m`` (and
intrinsics) are keyframes; views without ``world_from_cam`` are query views,
registered one by one; the *last* query view is the goal that the per-view
scores refer to (the verifier and localizer put it last). Keyframes' poses
are passed through unchanged, so the prediction is in the ``"world"`` frame.

**Scores** (inputs of the paper's Eq. 7-8 min-max form, relative to the goal,
the view this backend registers everything against):

* ``attention_scores[k]``, keyframe ``k``: its share of the goal
  registration's inliers (the shares sum to 1, or are all 0); goal: its
  registration confidence in [0, 1] (0 when the pose is rejected).
* ``feature_scores[k]``, keyframe ``k``: NCC (clipped to [0, 1]) of that
  keyframe warped into the goal view; goal: NCC of the z-buffered composite of
  the supporting keyframes, 0 when the pose is rejected. None when the
  photometric check is disabled.

A rejected goal thus scores the minimum of both lists (S_conf = 0); a
confident goal scores at or near the top of them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.backends.base import GeometryView, MultiViewPrediction
from anyimagenav.backends.geometry._pnp import (
    RANSAC_METHODS,
    PnPSolution,
    WarpSource,
    photometric_scores,
    refine_photometric,
    refine_pose,
    refine_pose_and_focal,
    solve_pnp_ransac,
    transform_points_blas_free,
)
from anyimagenav.errors import BackendError, ConfigError, ShapeError
from anyimagenav.geometry.image_noise import estimate_noise_grey
from anyimagenav.geometry.transforms import invert_se3
from anyimagenav.geometry.visibility import FreeSpaceSource, VisibilityConfig
from anyimagenav.types import CameraIntrinsics

__all__ = ["WeightFreeGeometry", "WeightFreeGeometryConfig"]


@dataclass(frozen=True, slots=True)
class WeightFreeGeometryConfig:
    """Options of :class:`WeightFreeGeometry` (defaults tuned at 256 x 256)."""

    max_keypoints: int = 1000
    """SIFT keypoints kept per image (strongest first)."""
    sift_contrast_threshold: float = 0.01
    """SIFT's contrast threshold (OpenCV default 0.04; lower finds more on dim walls).
    Measured on the development split's scenes (keyframes rendered 0.3-2 m behind the
    goal, one keyframe per registration, 234 registrations): recall 0.55 at 0.03 and
    0.80 at 0.01 (with ``goal_resolution_ratio``), 2 of 40 registrations against
    unrelated views accepted (0 at 0.03); the arrival checks catch those."""
    denoise: bool = True
    """Estimate each image's sensor noise (Immerkaer's Laplacian estimator, grey
    levels) and, when it exceeds ``noise_threshold_grey``, smooth it with a Gaussian
    before SIFT so that about ``denoise_target_grey`` of noise is left. Clean
    renders estimate 1.5-4 grey levels (texture), habitat-like Gaussian RGB noise
    (0.1 of the range) about 17. Measured on the development split's scenes with
    that noise (keyframes 0.3-2 m behind a clean goal photo, 342 single-keyframe and
    57 four-keyframe registrations): recall 0.29 / 0.77 without, 0.39 / 0.86 with
    it, 0.52 / 0.86 with ``match_goal_blur`` as well; clean images are not touched."""
    match_goal_blur: bool = True
    """When the keyframes were smoothed for noise (their median smoothing > 0), smooth
    the goal with the same Gaussian (after its resolution matching) instead of by its
    own noise estimate."""
    noise_threshold_grey: float = 6.0
    """Estimated noise (grey levels, 0-255) above which an image is smoothed."""
    denoise_target_grey: float = 4.5
    """Noise level (grey levels) the smoothing aims at (a Gaussian of sigma s divides
    white noise by about 2 sqrt(pi) s). Smoothing more loses the low-contrast wall
    texture (target 3: no gain over none, 2: recall halved)."""
    max_image_side_px: int = 640
    """Larger images (a user's full-resolution photo) are downscaled to this longest
    side before SIFT; keypoints are mapped back to the input's pixels."""
    goal_resolution_ratio: float | None = 1.0
    """When the goal's intrinsics are known, the goal is downscaled (never upscaled)
    so that its focal length is at most this many times the keyframes' median
    focal length before SIFT; None keeps its resolution (up to ``max_image_side_px``)."""
    ratio: float = 0.8
    """Lowe's ratio test on descriptor distances."""
    noisy_ratio: float | None = None
    """Lowe's ratio for a pair in which either image was smoothed for sensor noise
    (``denoise``); None uses ``ratio``. Noise moves a correct match's descriptor
    distance toward the second-nearest one's, so the clean-image ratio drops the
    correct matches first. Measured on the development split's scenes (30 windows
    of four frames 1.25 and 2 m behind the goal, exact odometry, habitat-like
    noise): 12 of 30 registered at 0.8, 15 at 0.9; clean images are not smoothed,
    so their matches are unchanged. The agent did not gain from 0.9 (development
    split, standard noise: SR 0.867 -> 0.850, 63 -> 68 geometry calls), so it is off."""
    mutual: bool = True
    """Keep only mutual nearest neighbours."""
    min_inliers: int = 12
    """Inlier gate: fewer PnP inliers reject the pose (chance matches reach ~6)."""
    ransac_reproj_px: float = 3.0
    """RANSAC inlier threshold in pixels of the goal image SIFT ran on (scaled up
    for a goal downscaled by ``max_image_side_px``)."""
    ransac_iterations: int = 1000
    """Most RANSAC iterations. It stops earlier once ``ransac_confidence`` is reached
    for the best pose found, and never runs more than finding a pose with
    ``min_inliers`` inliers with that confidence needs (with few matches, that is
    a few dozen)."""
    ransac_confidence: float = 0.999
    """RANSAC confidence."""
    ransac_method: Literal["classic", "usac"] = "usac"
    """``"usac"``: OpenCV's USAC LO-RANSAC (P3P samples, MSAC score, local
    optimisation, seeded by ``ransac_seed``), then SQPnP on its inliers.
    ``"classic"``: OpenCV's RANSAC with SQPnP, EPnP and the iterative solver as
    fallbacks (fixed internal seed); its 5-point samples need more iterations than
    the 1,000 cap at the inlier ratios of low-contrast walls, so it misses poses
    USAC finds. Measured on the development split (60 episodes, continuous, with
    the band-passed photometric check): SR 0.93 with classic, 0.98 with USAC; about
    10x less time per RANSAC. USAC's maximal consensus also gives chance matches
    more inliers (against unrelated views, 10 wrong poses reached ``min_ncc`` with
    the plain photometric check, 2 with the band-passed one)."""
    ransac_seed: int = 0
    """Seed of the USAC generator (the same seed and input give the same pose)."""
    depth_edge_ratio: float = 0.05
    """A keypoint is not lifted when its 3 x 3 depth neighbourhood varies by more
    than this fraction (a depth edge: the point may belong to either surface)."""
    depth_range_m: tuple[float, float] = (0.05, 20.0)
    """Depths outside this range are treated as invalid."""
    photometric_check: bool = True
    """Warp keyframes into the goal view and correlate (rejects confident wrong poses)."""
    photometric_width: int = 64
    """Goal-image width (pixels) at which the photometric check runs."""
    photometric_source_width: int = 128
    """Keyframe width used as warp source (larger = fewer holes, slower)."""
    photometric_highpass_px: float | None = 4.0
    """Band-pass of the photometric check: subtract both images' masked Gaussian
    blur of this sigma (pixels at ``photometric_width``) before correlating, so the
    layout every room shares (bright ceiling, walls, dark floor) does not count as
    agreement. Measured on the development split's scenes (all registrations scored,
    none rejected by NCC): correct poses' 1st percentile 0.95 without, 0.83 with it
    (0.72 with habitat-like RGB noise); of 24 wrong poses, 6 scored >= ``min_ncc``
    without it, 1 with it. None correlates the lightly smoothed grey images."""
    photometric_keyframes: int = 4
    """The check warps at most this many keyframes, those with most inliers."""
    photometric_free_space: bool = True
    """Leave out of the check the goal pixels whose ray crosses space the warped
    keyframes never saw (:func:`~anyimagenav.geometry.visibility.unobserved_rays`): a
    goal photo taken from higher up sees table tops the robot saw edge-on, and the
    warp would fill them with the floor behind, disagreeing at the right pose."""
    max_hypotheses: int = 3
    """Poses tried: RANSAC is re-run on the previous hypotheses' outliers and the
    candidate with the best photometric agreement wins (repeated objects and tiled
    textures support several consistent poses). 1 keeps the first RANSAC pose."""
    hypothesis_min_share: float = 0.25
    """A competing pose needs at least this fraction of the first pose's inliers."""
    min_ncc: float = 0.7
    """Reject the pose when the composite NCC is below this. On the built-in scenes
    (75 registrations) correct poses scored >= 0.79 and wrong ones from repeated
    objects or tiled wall textures 0.07-0.68; lower it for real photographs taken
    under other lighting than the keyframes."""
    good_ncc: float = 0.95
    """NCC at which the photometric factor of the confidence saturates."""
    photometric_refine_from: float | None = 0.4
    """When the keyframes were smoothed for sensor noise (``denoise``), a pose whose
    photometric NCC is at least this but below ``min_ncc`` is refined photometrically
    before the gate: coordinate ascent of the NCC over small camera motions (8 cm /
    1.5 deg, halved three times; ``_pnp.refine_photometric``), and judged on where it
    ends. Noise leaves keypoints imprecise, so a right pose lands 0.1-0.4 m off and
    scores 0.5-0.7 (measured on development scenes); on clean images a low score means
    a wrong pose, and they are never refined: refining them too lost 3 of 60
    development episodes to confident wrong registrations (docs/results.md, session
    10). None: never."""
    min_coverage: float = 0.08
    """Reject when the warped keyframes cover less of the goal view than this."""
    hfov_grid_deg: tuple[float, ...] = (40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0)
    """Candidate goal fields of view searched when the goal's intrinsics are unknown."""
    refine_focal: bool = True
    """After the field-of-view search, refine the focal length with the pose."""
    fallback_hfov_deg: float = 90.0
    """Intrinsics reported for a goal of unknown intrinsics that could not be registered."""
    max_keyframes: int | None = 16
    """Frame budget: at most this many keyframes are matched (evenly spaced over the
    input, first and last kept); None matches all."""
    feature_cache_size: int = 64
    """Images whose SIFT features are kept between calls (keyed by pixel content);
    0 disables the cache. Sliding windows re-use most keyframes and the goal."""
    match_cache_size: int = 256
    """Image pairs (query, keyframe) whose descriptor matches are kept between calls
    (keyed by both images' pixel content; needs the feature cache); 0 disables it.
    A sliding window matches the goal against the same keyframes again."""

    def __post_init__(self) -> None:
        if not (self.noise_threshold_grey >= 0 and self.denoise_target_grey > 0):
            raise ConfigError(
                "noise_threshold_grey must be >= 0 and denoise_target_grey > 0, got "
                f"{self.noise_threshold_grey}, {self.denoise_target_grey}"
            )
        if self.photometric_highpass_px is not None and not self.photometric_highpass_px > 0:
            raise ConfigError(
                f"photometric_highpass_px must be > 0 or None, got {self.photometric_highpass_px}"
            )
        if self.max_keypoints < 8:
            raise ConfigError(f"max_keypoints must be >= 8, got {self.max_keypoints}")
        if self.max_image_side_px < 32:
            raise ConfigError(f"max_image_side_px must be >= 32, got {self.max_image_side_px}")
        if not 0.0 < self.ratio <= 1.0:
            raise ConfigError(f"ratio must be in (0, 1], got {self.ratio}")
        if self.noisy_ratio is not None and not 0.0 < self.noisy_ratio <= 1.0:
            raise ConfigError(f"noisy_ratio must be in (0, 1] or None, got {self.noisy_ratio}")
        if self.min_inliers < 6:
            raise ConfigError(f"min_inliers must be >= 6 (PnP + RANSAC), got {self.min_inliers}")
        if not self.ransac_reproj_px > 0:
            raise ConfigError(f"ransac_reproj_px must be > 0, got {self.ransac_reproj_px}")
        if self.ransac_iterations < 1 or not 0.0 < self.ransac_confidence < 1.0:
            raise ConfigError("need ransac_iterations >= 1 and 0 < ransac_confidence < 1")
        if not self.depth_edge_ratio > 0:
            raise ConfigError(f"depth_edge_ratio must be > 0, got {self.depth_edge_ratio}")
        lo, hi = self.depth_range_m
        if not 0.0 <= lo < hi:
            raise ConfigError(f"depth_range_m must satisfy 0 <= lo < hi, got {self.depth_range_m}")
        if self.photometric_width < 16 or self.photometric_source_width < 16:
            raise ConfigError("photometric_width and photometric_source_width must be >= 16")
        if self.photometric_keyframes < 1:
            raise ConfigError("photometric_keyframes must be >= 1")
        if self.max_hypotheses < 1:
            raise ConfigError(f"max_hypotheses must be >= 1, got {self.max_hypotheses}")
        if not 0.0 < self.hypothesis_min_share <= 1.0:
            raise ConfigError(
                f"hypothesis_min_share must be in (0, 1], got {self.hypothesis_min_share}"
            )
        if not -1.0 <= self.min_ncc < self.good_ncc <= 1.0:
            raise ConfigError(
                f"need -1 <= min_ncc < good_ncc <= 1, got {self.min_ncc}, {self.good_ncc}"
            )
        if not 0.0 <= self.min_coverage < 1.0:
            raise ConfigError(f"min_coverage must be in [0, 1), got {self.min_coverage}")
        floor = self.photometric_refine_from
        if floor is not None and not (math.isfinite(floor) and -1.0 <= floor <= 1.0):
            raise ConfigError(f"photometric_refine_from must be None or in [-1, 1], got {floor}")
        if not self.hfov_grid_deg or any(not 10.0 <= h <= 170.0 for h in self.hfov_grid_deg):
            raise ConfigError(
                f"hfov_grid_deg must be non-empty, in [10, 170], got {self.hfov_grid_deg}"
            )
        if not 0.0 < self.fallback_hfov_deg < 180.0:
            raise ConfigError(
                f"fallback_hfov_deg must be in (0, 180), got {self.fallback_hfov_deg}"
            )
        if self.max_keyframes is not None and self.max_keyframes < 1:
            raise ConfigError(f"max_keyframes must be >= 1 or None, got {self.max_keyframes}")
        if self.feature_cache_size < 0:
            raise ConfigError(f"feature_cache_size must be >= 0, got {self.feature_cache_size}")
        if self.match_cache_size < 0:
            raise ConfigError(f"match_cache_size must be >= 0, got {self.match_cache_size}")
        if self.ransac_method not in RANSAC_METHODS:
            raise ConfigError(
                f"ransac_method must be one of {RANSAC_METHODS}, got {self.ransac_method!r}"
            )


@dataclass(frozen=True, slots=True, eq=False)
class _Features:
    uv: NDArray[np.float64]
    """(n, 2) keypoints in library pixel coordinates (pixel centres at +0.5)."""
    desc: NDArray[np.float32]
    """(n, 128) RootSIFT descriptors, unit L2 norm."""
    scale: float = 1.0
    """Size of the image SIFT ran on relative to the input (<= 1)."""
    key: bytes = b""
    """Content digest of the image (empty when the feature cache is off)."""
    blur_px: float = 0.0
    """Gaussian smoothing applied before SIFT, in pixels of the image SIFT ran on."""


_Matches = tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float32]]
"""Query keypoint indices, keyframe keypoint indices and their descriptor similarity."""


@dataclass(slots=True)
class _QueryResult:
    world_from_cam: NDArray[np.float64] | None
    intrinsics: CameraIntrinsics
    confidence: float
    inliers_per_view: NDArray[np.int64]
    matches_per_view: NDArray[np.int64]
    ncc_per_view: NDArray[np.float64]
    diagnostics: dict[str, object] = field(default_factory=dict)
    ncc: float = 0.0


def _keyframe_parts(
    view: GeometryView,
) -> tuple[NDArray[np.floating], CameraIntrinsics, NDArray[np.float64]]:
    """Depth, intrinsics and pose of a keyframe view (checked when views are sorted)."""
    if view.depth_m is None or view.intrinsics is None or view.world_from_cam is None:
        raise BackendError("internal: a keyframe lacks depth_m, intrinsics or world_from_cam")
    return view.depth_m, view.intrinsics, view.world_from_cam


def _intrinsics_from_k(k: NDArray[np.float64], width: int, height: int) -> CameraIntrinsics:
    return CameraIntrinsics(
        fx=float(k[0, 0]),
        fy=float(k[1, 1]),
        cx=float(k[0, 2]),
        cy=float(k[1, 2]),
        width=width,
        height=height,
    )


class WeightFreeGeometry:
    """Goal registration by SIFT + PnP against posed RGB-D keyframes (no weights).

    Args:
        config: Options; defaults to :class:`WeightFreeGeometryConfig`.
        **options: Field overrides applied on top of ``config``
            (``WeightFreeGeometry(min_inliers=20)``), so the registry can pass them.

    ``infer`` returns a :class:`MultiViewPrediction` in the ``"world"`` frame;
    its ``extras`` hold diagnostics of the goal registration: ``goal_index``,
    ``inliers``, ``matches``, ``inliers_per_view``, ``matches_per_view``,
    ``photometric_ncc``, ``photometric_coverage``, ``hfov_deg``,
    ``hfov_estimated``, ``reproj_error_px`` (the inliers' mean, goal pixels),
    ``reproj_threshold_px`` (RANSAC's inlier threshold there), ``confidence``, ``failure`` (None
    or why the pose was rejected), ``rejected_world_from_cam`` (only when a pose
    was found and then rejected by ``min_inliers`` or the photometric check: the
    (4, 4) goal camera it gave, for diagnosis; the prediction's own goal pose is
    then the identity), ``pnp_method``, ``keyframes_used`` and ``timing_ms``; with several query views, ``queries`` maps each query index
    to its own diagnostics.
    """

    name = "weightfree"
    cheap_calls = True
    """Calls take ~20 ms on one CPU core: the cascade may verify every second step."""

    def __init__(self, config: WeightFreeGeometryConfig | None = None, **options: Any) -> None:
        base = config if config is not None else WeightFreeGeometryConfig()
        try:
            self.config = dataclasses.replace(base, **options) if options else base
        except TypeError as exc:
            raise ConfigError(f"WeightFreeGeometry: unknown option ({exc})") from exc
        self._cv2 = require("cv2", extra="core", purpose="the weight-free geometry backend")
        self._sift = self._cv2.SIFT_create(
            nfeatures=self.config.max_keypoints,
            contrastThreshold=self.config.sift_contrast_threshold,
        )
        self._cache: OrderedDict[bytes, _Features] = OrderedDict()
        self._match_cache: OrderedDict[bytes, _Matches] = OrderedDict()
        self.cache_stats = {"feature_hits": 0, "feature_misses": 0, "match_hits": 0}
        """Cache counters since construction (read them to see what the caches save)."""

    # -- public -----------------------------------------------------------------------

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        """Register the query views (those without a pose) against the keyframes.

        Args:
            views: Keyframes (``rgb``, ``depth_m``, ``intrinsics``,
                ``world_from_cam``) and query views (no ``world_from_cam``),
                the goal last.

        Returns:
            Poses in the world frame: keyframes' as given, each query view's
            estimate (identity and ``pose_valid`` False where rejected).

        Raises:
            BackendError: No views, or query views but no usable keyframe, or a
                posed view without intrinsics.
            ShapeError: An item is not a :class:`GeometryView`.
        """
        t_start = time.perf_counter()
        views = list(views)
        if not views:
            raise BackendError(
                "weightfree geometry: views is empty; pass keyframes and a goal view"
            )
        for i, view in enumerate(views):
            if not isinstance(view, GeometryView):
                raise ShapeError(f"views[{i}]", "a GeometryView", type(view).__name__)
        n = len(views)
        queries = [i for i, v in enumerate(views) if v.world_from_cam is None]
        keyframes = [
            i
            for i, v in enumerate(views)
            if v.world_from_cam is not None and v.depth_m is not None and v.intrinsics is not None
        ]
        for i, v in enumerate(views):
            if v.world_from_cam is not None and v.intrinsics is None:
                raise BackendError(
                    f"weightfree geometry: views[{i}] has a pose but no intrinsics; "
                    "keyframes need depth_m, intrinsics and world_from_cam"
                )
        if queries and not keyframes:
            raise BackendError(
                "weightfree geometry needs at least one keyframe with depth_m, intrinsics and "
                "world_from_cam to register the goal against; got none"
            )
        used = self._budget(keyframes)
        poses = np.tile(np.eye(4), (n, 1, 1))
        valid = np.zeros(n, bool)
        intrinsics: list[CameraIntrinsics] = []
        for i, v in enumerate(views):
            if v.world_from_cam is not None:
                poses[i] = v.world_from_cam
                valid[i] = True
            k = v.intrinsics
            if k is None:
                k = CameraIntrinsics.from_hfov(
                    v.rgb.shape[1], v.rgb.shape[0], self.config.fallback_hfov_deg
                )
            intrinsics.append(k)

        attention = np.zeros(n)
        feature = np.zeros(n)
        extras: dict[str, object] = {"keyframes_used": used, "goal_index": None}
        per_query: dict[int, dict[str, object]] = {}
        goal_result: _QueryResult | None = None
        for q in queries:
            result = self._register(views, q, used)
            intrinsics[q] = result.intrinsics
            if result.world_from_cam is not None:
                poses[q] = result.world_from_cam
                valid[q] = True
            attention[q] = result.confidence
            per_query[q] = result.diagnostics
            goal_result = result
        if goal_result is not None:
            goal = queries[-1]
            total = goal_result.inliers_per_view.sum()
            is_kf = np.zeros(n, bool)
            is_kf[keyframes] = True
            if total > 0 and valid[goal]:
                attention[is_kf] = goal_result.inliers_per_view[is_kf] / total
                feature[is_kf] = np.clip(goal_result.ncc_per_view[is_kf], 0.0, 1.0)
                feature[goal] = min(1.0, max(0.0, goal_result.ncc))
            extras.update(goal_result.diagnostics)
            extras["goal_index"] = goal
            if len(queries) > 1:
                extras["queries"] = per_query
        timing = extras.get("timing_ms")
        if isinstance(timing, dict):
            timing["total"] = 1e3 * (time.perf_counter() - t_start)
        else:
            extras["timing_ms"] = {"total": 1e3 * (time.perf_counter() - t_start)}
        return MultiViewPrediction(
            world_from_cam=poses,
            intrinsics=tuple(intrinsics),
            frame="world",
            pose_valid=valid,
            attention_scores=attention,
            feature_scores=feature if self.config.photometric_check else None,
            extras=extras,
        )

    # -- steps ------------------------------------------------------------------------

    def _budget(self, keyframes: list[int]) -> list[int]:
        cap = self.config.max_keyframes
        if cap is None or len(keyframes) <= cap:
            return list(keyframes)
        pick = np.unique(np.round(np.linspace(0, len(keyframes) - 1, cap)).astype(int))
        return [keyframes[i] for i in pick]

    def _features(
        self, rgb: NDArray[np.uint8], max_scale: float = 1.0, blur_px: float | None = None
    ) -> _Features:
        """SIFT of ``rgb``; ``blur_px`` (pixels after downscaling) replaces the
        noise-adaptive smoothing (a clean goal matched against smoothed keyframes)."""
        cache_on = self.config.feature_cache_size > 0
        key = b""
        if cache_on:
            digest = hashlib.blake2b(np.ascontiguousarray(rgb).data, digest_size=16)
            digest.update(repr((rgb.shape, round(max_scale, 4), blur_px)).encode())
            key = digest.digest()
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                self.cache_stats["feature_hits"] += 1
                return hit
        self.cache_stats["feature_misses"] += 1
        cv2 = self._cv2
        grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        blur = 0.0
        if self.config.denoise and blur_px is None:
            sigma_n = estimate_noise_grey(cv2, grey)
            if sigma_n > self.config.noise_threshold_grey:
                blur = sigma_n / (2.0 * math.sqrt(math.pi) * self.config.denoise_target_grey)
                grey = cv2.GaussianBlur(grey, (0, 0), blur)
        side = max(grey.shape)
        scale = min(1.0, max_scale, self.config.max_image_side_px / side)
        if scale < 1.0:
            size = (max(1, round(grey.shape[1] * scale)), max(1, round(grey.shape[0] * scale)))
            grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
            scale_xy = np.array([size[0] / rgb.shape[1], size[1] / rgb.shape[0]])
        else:
            scale_xy = np.ones(2)
        blur *= scale
        if blur_px is not None and blur_px > 0:
            grey = cv2.GaussianBlur(grey, (0, 0), blur_px)
            blur = blur_px
        kps, desc = self._sift.detectAndCompute(grey, None)
        if desc is None or len(kps) == 0:
            feats = _Features(np.zeros((0, 2)), np.zeros((0, 128), np.float32), scale, key, blur)
        else:
            # OpenCV puts pixel centres at integers; the library at +0.5.
            # Continuous coordinates scale linearly under pixel-centre-aligned resizing.
            uv = (np.array([kp.pt for kp in kps], np.float64) + 0.5) / scale_xy
            d = desc.astype(np.float32)
            d /= np.maximum(d.sum(axis=1, keepdims=True), 1e-6)  # RootSIFT: L1, then sqrt
            feats = _Features(uv, np.sqrt(d), scale, key, blur)
        if cache_on:
            self._cache[key] = feats
            while len(self._cache) > self.config.feature_cache_size:
                self._cache.popitem(last=False)
        return feats

    def _goal_scale(
        self, views: list[GeometryView], goal: GeometryView, keyframes: list[int]
    ) -> float:
        """How much to downscale the goal so its pixels subtend what keyframe pixels do.

        A goal photo of a narrow or high-resolution camera has a focal length of
        several times the keyframes'; its fine-scale SIFT features then have no
        counterpart in the keyframes. Matching at the keyframes' angular resolution
        (times ``goal_resolution_ratio``) keeps the features comparable.
        """
        ratio = self.config.goal_resolution_ratio
        if ratio is None or goal.intrinsics is None or not keyframes:
            return 1.0
        kf_f = [float(k.fx) for k in (views[i].intrinsics for i in keyframes) if k is not None]
        if not kf_f:
            return 1.0
        return float(min(1.0, ratio * float(np.median(kf_f)) / float(goal.intrinsics.fx)))

    def _match(self, a: _Features, b: _Features) -> _Matches:
        """Ratio-test + mutual nearest neighbours from ``a`` to ``b`` (cached by content)."""
        cache_on = self.config.match_cache_size > 0 and bool(a.key) and bool(b.key)
        key = a.key + b.key
        if cache_on:
            hit = self._match_cache.get(key)
            if hit is not None:
                self._match_cache.move_to_end(key)
                self.cache_stats["match_hits"] += 1
                return hit
        found = self._match_uncached(a, b)
        if cache_on:
            self._match_cache[key] = found
            while len(self._match_cache) > self.config.match_cache_size:
                self._match_cache.popitem(last=False)
        return found

    def _match_uncached(self, a: _Features, b: _Features) -> _Matches:
        empty = (np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, np.float32))
        if a.desc.shape[0] < 2 or b.desc.shape[0] < 2:
            return empty
        # cv2.gemm, not numpy's matmul: multi-threaded BLAS oversubscribes a shared CPU
        # (measured 1.5 ms vs 10 ms CPU for 450 x 450 SIFT descriptors).
        sim = self._cv2.gemm(a.desc, b.desc, 1.0, None, 0.0, flags=self._cv2.GEMM_2_T)
        best = np.argmax(sim, axis=1)
        rows = np.arange(sim.shape[0])
        s1 = sim[rows, best]
        back = np.argmax(sim, axis=0) if self.config.mutual else None
        # The second-best similarity: mask each row's best and take the maximum (two
        # linear passes; the same value np.partition gives, ties included).
        sim[rows, best] = -np.inf
        top2 = sim.max(axis=1)
        d1 = np.sqrt(np.maximum(2.0 - 2.0 * s1, 0.0))
        d2 = np.sqrt(np.maximum(2.0 - 2.0 * top2, 0.0))
        ratio = self.config.ratio
        if self.config.noisy_ratio is not None and (a.blur_px > 0 or b.blur_px > 0):
            ratio = self.config.noisy_ratio
        keep = d1 < ratio * d2
        if back is not None:
            keep &= back[best] == rows
        return rows[keep], best[keep], s1[keep]

    def _lift(
        self, view: GeometryView, uv: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """World points of keyframe pixels ``uv`` and which of them are usable."""
        depth_m, k, pose = _keyframe_parts(view)
        depth = np.asarray(depth_m, np.float64)
        h, w = depth.shape
        lo, hi = self.config.depth_range_m
        cols = np.clip(np.floor(uv[:, 0]).astype(np.intp), 1, w - 2)
        rows = np.clip(np.floor(uv[:, 1]).astype(np.intp), 1, h - 2)
        offs = np.arange(-1, 2)
        nb = depth[
            rows[:, None, None] + offs[None, :, None], cols[:, None, None] + offs[None, None, :]
        ]
        nb = nb.reshape(uv.shape[0], 9)
        ok = np.all(np.isfinite(nb) & (nb > lo) & (nb < hi), axis=1)
        spread = nb.max(axis=1) / np.maximum(nb.min(axis=1), 1e-9) - 1.0
        ok &= spread <= self.config.depth_edge_ratio
        # Bilinear depth between the four pixel centres around (u, v).
        x = np.clip(uv[:, 0] - 0.5, 0, w - 1.001)
        y = np.clip(uv[:, 1] - 0.5, 0, h - 1.001)
        x0, y0 = x.astype(np.intp), y.astype(np.intp)
        fx, fy = x - x0, y - y0
        z = (
            depth[y0, x0] * (1 - fx) * (1 - fy)
            + depth[y0, x0 + 1] * fx * (1 - fy)
            + depth[y0 + 1, x0] * (1 - fx) * fy
            + depth[y0 + 1, x0 + 1] * fx * fy
        )
        cam = np.stack([(uv[:, 0] - k.cx) / k.fx * z, (uv[:, 1] - k.cy) / k.fy * z, z], axis=1)
        return transform_points_blas_free(pose, cam), ok & np.isfinite(z)

    def _warp_source(self, view: GeometryView) -> WarpSource:
        depth_m, intrinsics, pose = _keyframe_parts(view)
        cv2 = self._cv2
        h, w = view.rgb.shape[:2]
        ws = min(self.config.photometric_source_width, w)
        hs = max(1, round(h * ws / w))
        grey = cv2.cvtColor(np.ascontiguousarray(view.rgb), cv2.COLOR_RGB2GRAY)
        grey = cv2.resize(grey, (ws, hs), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        depth = cv2.resize(
            np.asarray(depth_m, np.float32), (ws, hs), interpolation=cv2.INTER_NEAREST
        ).astype(np.float64)
        k = intrinsics.scaled(ws, hs)
        lo, hi = self.config.depth_range_m
        rows, cols = np.nonzero(np.isfinite(depth) & (depth > lo) & (depth < hi))
        z = depth[rows, cols]
        cam = np.stack([(cols + 0.5 - k.cx) / k.fx * z, (rows + 0.5 - k.cy) / k.fy * z, z], axis=1)
        free = (
            FreeSpaceSource(np.where(depth > lo, depth, 0.0), k, pose)
            if self.config.photometric_free_space
            else None
        )
        return WarpSource(grey[rows, cols], transform_points_blas_free(pose, cam), free)

    def _register(self, views: list[GeometryView], q: int, keyframes: list[int]) -> _QueryResult:
        cfg = self.config
        cv2 = self._cv2
        n = len(views)
        goal = views[q]
        height, width = goal.rgb.shape[:2]
        timing: dict[str, float] = {}
        t0 = time.perf_counter()
        kf_feats = {k: self._features(views[k].rgb) for k in keyframes}
        goal_blur = None
        # The keyframes' median smoothing: > 0 when they were smoothed for sensor noise.
        kf_blur = float(np.median([f.blur_px for f in kf_feats.values()])) if kf_feats else 0.0
        noisy_keyframes = kf_blur > 0
        if cfg.match_goal_blur and noisy_keyframes:
            # Smooth a sharper goal alike, so the two are described at the same
            # effective resolution.
            goal_blur = round(kf_blur, 2)
        gf = self._features(goal.rgb, self._goal_scale(views, goal, keyframes), goal_blur)
        timing["features"] = 1e3 * (time.perf_counter() - t0)

        t0 = time.perf_counter()
        obj_parts, img_parts, src_parts, sim_parts = [], [], [], []
        matches_per_view = np.zeros(n, np.int64)
        for k in keyframes:
            iq, ik, sim = self._match(gf, kf_feats[k])
            if iq.size == 0:
                continue
            pts, ok = self._lift(views[k], kf_feats[k].uv[ik])
            matches_per_view[k] = int(ok.sum())
            obj_parts.append(pts[ok])
            img_parts.append(gf.uv[iq[ok]])
            src_parts.append(np.full(int(ok.sum()), k, np.intp))
            sim_parts.append(sim[ok])
        timing["matching"] = 1e3 * (time.perf_counter() - t0)
        obj = np.concatenate(obj_parts) if obj_parts else np.zeros((0, 3))
        img = np.concatenate(img_parts) if img_parts else np.zeros((0, 2))
        src = np.concatenate(src_parts) if src_parts else np.zeros(0, np.intp)

        known = goal.intrinsics is not None
        diag: dict[str, object] = {
            "matches": int(obj.shape[0]),
            "matches_per_view": matches_per_view,
            "inliers": 0,
            "inliers_per_view": np.zeros(n, np.int64),
            "photometric_ncc": None,
            "photometric_coverage": None,
            "photometric_ncc_per_view": np.zeros(n),
            "hfov_deg": goal.intrinsics.hfov_deg if goal.intrinsics is not None else None,
            "hfov_estimated": not known,
            "reproj_error_px": None,
            "confidence": 0.0,
            "failure": None,
            "pnp_method": None,
            "timing_ms": timing,
        }
        fallback_k = goal.intrinsics or CameraIntrinsics.from_hfov(
            width, height, cfg.fallback_hfov_deg
        )

        def failed(reason: str, rejected: PnPSolution | None = None) -> _QueryResult:
            diag["failure"] = reason
            if rejected is not None:
                # For diagnosis only: where the rejected pose put the goal camera.
                diag["rejected_world_from_cam"] = invert_se3(rejected.cam_from_world)
            return _QueryResult(
                None,
                fallback_k,
                0.0,
                np.asarray(diag["inliers_per_view"]),
                matches_per_view,
                np.asarray(diag["photometric_ncc_per_view"]),
                diag,
            )

        if obj.shape[0] < cfg.min_inliers:
            return failed(
                f"{obj.shape[0]} matches with valid depth, fewer than min_inliers={cfg.min_inliers}"
            )

        t0 = time.perf_counter()
        # The threshold is in the pixels SIFT saw; a downscaled goal's are larger.
        reproj_px = cfg.ransac_reproj_px / gf.scale
        diag["reproj_threshold_px"] = reproj_px
        solution, k_mat = self._solve(obj, img, goal.intrinsics, width, height, reproj_px, diag)
        timing["pnp"] = 1e3 * (time.perf_counter() - t0)
        if solution is None:
            return failed("PnP failed with every solver")
        k_goal = _intrinsics_from_k(k_mat, width, height)
        diag["hfov_deg"] = k_goal.hfov_deg
        if solution.n_inliers < cfg.min_inliers:
            self._record(diag, solution, src, n)
            return failed(
                f"{solution.n_inliers} PnP inliers, fewer than min_inliers={cfg.min_inliers}",
                solution,
            )

        photo_factor = 1.0
        ncc_per_view = np.zeros(n)
        if cfg.photometric_check:
            t0 = time.perf_counter()
            tw = min(cfg.photometric_width, width)
            th = max(1, round(height * tw / width))
            goal_grey = cv2.cvtColor(np.ascontiguousarray(goal.rgb), cv2.COLOR_RGB2GRAY)
            goal_grey = (
                cv2.resize(goal_grey, (tw, th), interpolation=cv2.INTER_AREA).astype(np.float32)
                / 255.0
            )
            target = k_goal.scaled(tw, th)
            visibility = VisibilityConfig() if cfg.photometric_free_space else None
            # Repeated objects and tiled wall textures give competing consistent poses;
            # the photometric agreement arbitrates between them.
            candidates = [solution, *self._alternatives(obj, img, k_mat, solution, reproj_px)]
            sources: dict[int, WarpSource] = {}
            scored = []
            for cand in candidates:
                cand_per_view = np.bincount(src[cand.inliers], minlength=n)
                ranked = [
                    int(k)
                    for k in np.argsort(-cand_per_view, kind="stable")
                    if cand_per_view[k] >= 4
                ]
                chosen = ranked[: cfg.photometric_keyframes]
                for k in chosen:
                    if k not in sources:
                        sources[k] = self._warp_source(views[k])
                ncc, coverage, per = photometric_scores(
                    cv2,
                    {k: sources[k] for k in chosen},
                    cand.cam_from_world,
                    goal_grey,
                    target,
                    highpass_sigma=cfg.photometric_highpass_px,
                    visibility=visibility,
                )
                scored.append((ncc, coverage, per, cand, chosen))
            best_i = max(range(len(scored)), key=lambda i: scored[i][0])
            ncc, coverage, per, solution, chosen = scored[best_i]
            floor = cfg.photometric_refine_from
            if (
                floor is not None
                and noisy_keyframes
                and floor <= ncc < cfg.min_ncc
                and coverage >= cfg.min_coverage
            ):
                pose, refined_ncc, refined_cov = refine_photometric(
                    cv2,
                    {k: sources[k] for k in chosen},
                    solution.cam_from_world,
                    goal_grey,
                    target,
                    highpass_sigma=cfg.photometric_highpass_px,
                    visibility=visibility,
                )
                diag["photometric_ncc_before_refinement"] = ncc
                # The per-keyframe NCCs (the feature scores) stay those of the PnP pose,
                # as measured (docs/results.md, session 10); only the composite moves.
                if refined_ncc > ncc:
                    solution = dataclasses.replace(solution, cam_from_world=pose)
                    ncc, coverage = refined_ncc, refined_cov
            for k, value in per.items():
                ncc_per_view[k] = value
            timing["photometric"] = 1e3 * (time.perf_counter() - t0)
            diag.update(
                photometric_ncc=ncc,
                photometric_coverage=coverage,
                photometric_ncc_per_view=ncc_per_view,
                hypotheses=[(c.n_inliers, round(v, 4)) for v, _, _, c, _ in scored],
            )
            self._record(diag, solution, src, n)
            if coverage < cfg.min_coverage:
                return failed(
                    f"photometric check: warped keyframes cover {coverage:.2f} of the goal view "
                    f"(< {cfg.min_coverage})",
                    solution,
                )
            if ncc < cfg.min_ncc:
                return failed(f"photometric check: NCC {ncc:.2f} < min_ncc={cfg.min_ncc}", solution)
            # Eq. 7-8 input: the photometric agreement scales the confidence in [0.5, 1].
            photo_factor = 0.5 + 0.5 * min(1.0, (ncc - cfg.min_ncc) / (cfg.good_ncc - cfg.min_ncc))
        else:
            self._record(diag, solution, src, n)
        inl_per_view = np.asarray(diag["inliers_per_view"], np.int64)
        inlier_factor = min(1.0, solution.n_inliers / (3.0 * cfg.min_inliers))
        confidence = inlier_factor * photo_factor
        diag["confidence"] = confidence
        world_from_cam = invert_se3(solution.cam_from_world)
        ncc_value = diag["photometric_ncc"]
        return _QueryResult(
            world_from_cam,
            k_goal,
            confidence,
            inl_per_view,
            matches_per_view,
            ncc_per_view,
            diag,
            ncc=float(ncc_value) if isinstance(ncc_value, float) else 1.0,
        )

    @staticmethod
    def _record(
        diag: dict[str, object], solution: PnPSolution, src: NDArray[np.intp], n: int
    ) -> None:
        diag.update(
            inliers=solution.n_inliers,
            inliers_per_view=np.bincount(src[solution.inliers], minlength=n).astype(np.int64),
            reproj_error_px=solution.reproj_px,
            pnp_method=solution.method,
        )

    def _alternatives(
        self,
        obj: NDArray[np.float64],
        img: NDArray[np.float64],
        k: NDArray[np.float64],
        first: PnPSolution,
        reproj_px: float,
    ) -> list[PnPSolution]:
        """Competing poses supported by the first solution's outliers (RANSAC on the rest)."""
        cfg = self.config
        out: list[PnPSolution] = []
        remaining = ~first.inliers
        floor = max(cfg.min_inliers, cfg.hypothesis_min_share * first.n_inliers)
        for _ in range(cfg.max_hypotheses - 1):
            if remaining.sum() < floor:
                break
            idx = np.flatnonzero(remaining)
            sub = solve_pnp_ransac(
                self._cv2,
                obj[idx],
                img[idx],
                k,
                reproj_px=reproj_px,
                iterations=cfg.ransac_iterations,
                confidence=cfg.ransac_confidence,
                method=cfg.ransac_method,
                seed=cfg.ransac_seed,
                # A competitor with fewer than ``floor`` inliers is dropped below, so
                # RANSAC needs only the iterations that find one with ``floor``.
                min_inliers=math.ceil(floor),
            )
            if sub is None or sub.n_inliers < floor:
                break
            mask = np.zeros_like(remaining)
            mask[idx[sub.inliers]] = True
            cand = refine_pose(
                self._cv2,
                obj,
                img,
                k,
                PnPSolution(sub.cam_from_world, mask, sub.reproj_px, sub.method),
                reproj_px=reproj_px,
            )
            remaining &= ~cand.inliers
            out.append(cand)
        return out

    def _solve(
        self,
        obj: NDArray[np.float64],
        img: NDArray[np.float64],
        intrinsics: CameraIntrinsics | None,
        width: int,
        height: int,
        reproj_px: float,
        diag: dict[str, object],
    ) -> tuple[PnPSolution | None, NDArray[np.float64]]:
        cfg = self.config
        cv2 = self._cv2

        def ransac(k: NDArray[np.float64]) -> PnPSolution | None:
            return solve_pnp_ransac(
                cv2,
                obj,
                img,
                k,
                reproj_px=reproj_px,
                iterations=cfg.ransac_iterations,
                confidence=cfg.ransac_confidence,
                method=cfg.ransac_method,
                seed=cfg.ransac_seed,
                min_inliers=cfg.min_inliers,
            )

        if intrinsics is not None:
            k = intrinsics.K
            sol = ransac(k)
            if sol is None:
                return None, k
            return refine_pose(cv2, obj, img, k, sol, reproj_px=reproj_px), k
        # Unknown goal intrinsics: search the field of view, keep the best inlier count.
        best: tuple[PnPSolution, NDArray[np.float64]] | None = None
        scores: dict[float, int] = {}
        for hfov in cfg.hfov_grid_deg:
            k = CameraIntrinsics.from_hfov(width, height, hfov).K
            sol = ransac(k)
            scores[hfov] = 0 if sol is None else sol.n_inliers
            if sol is not None and (
                best is None
                or sol.n_inliers > best[0].n_inliers
                or (sol.n_inliers == best[0].n_inliers and sol.reproj_px < best[0].reproj_px)
            ):
                best = (sol, k)
        diag["hfov_search"] = scores
        if best is None:
            return None, CameraIntrinsics.from_hfov(width, height, cfg.fallback_hfov_deg).K
        sol, k = best
        sol = refine_pose(cv2, obj, img, k, sol, reproj_px=reproj_px)
        if cfg.refine_focal:
            lo_deg = max(5.0, min(cfg.hfov_grid_deg) - 15.0)
            hi_deg = min(175.0, max(cfg.hfov_grid_deg) + 15.0)

            def focal(deg: float) -> float:
                return (width / 2.0) / math.tan(math.radians(deg) / 2.0)

            sol, k = refine_pose_and_focal(
                cv2,
                obj,
                img,
                k,
                sol,
                reproj_px=reproj_px,
                focal_bounds=(focal(hi_deg), focal(lo_deg)),
            )
        return sol, k
