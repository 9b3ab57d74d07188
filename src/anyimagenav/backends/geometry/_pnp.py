"""PnP pieces of the weight-free geometry backend (internal): RANSAC with fallbacks,
LM refinement with or without the focal length, and the photometric self-check.

All functions take the ``cv2`` module as an argument so this module imports
nothing heavy; points use the library's pixel convention (pixel ``(i, j)``
has its centre at ``(u, v) = (j + 0.5, i + 0.5)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.geometry.camera import pixel_rays
from anyimagenav.geometry.transforms import invert_se3, transform_points_blas_free
from anyimagenav.geometry.visibility import FreeSpaceSource, VisibilityConfig, unobserved_rays
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "RANSAC_METHODS",
    "PnPSolution",
    "WarpSource",
    "count_inliers",
    "gate_iterations",
    "photometric_scores",
    "refine_pose",
    "refine_pose_and_focal",
    "solve_pnp_ransac",
    "transform_points_blas_free",
]


@dataclass(frozen=True, slots=True, eq=False)
class PnPSolution:
    """A goal-camera pose from 2-D/3-D correspondences."""

    cam_from_world: NDArray[np.float64]
    """(4, 4) world -> goal camera."""
    inliers: NDArray[np.bool_]
    """(M,) which correspondences reproject within the threshold."""
    reproj_px: float
    """Mean reprojection error of the inliers, pixels."""
    method: str
    """Which OpenCV solver produced the RANSAC hypothesis."""

    @property
    def n_inliers(self) -> int:
        """Number of inliers."""
        return int(self.inliers.sum())


def _pose_from_rt(
    cv2: Any, rvec: NDArray[np.float64], tvec: NDArray[np.float64]
) -> NDArray[np.float64]:
    rot, _ = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return pose


def _reproj_errors(
    cam_from_world: NDArray[np.float64],
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
) -> NDArray[np.float64]:
    cam = transform_points_blas_free(cam_from_world, obj)
    z = cam[:, 2]
    front = z > 1e-6
    safe = np.where(front, z, 1.0)
    u = k[0, 0] * cam[:, 0] / safe + k[0, 2]
    v = k[1, 1] * cam[:, 1] / safe + k[1, 2]
    err = np.hypot(u - img[:, 0], v - img[:, 1])
    return np.where(front, err, np.inf)


def count_inliers(
    cam_from_world: NDArray[np.float64],
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
    reproj_px: float,
) -> tuple[NDArray[np.bool_], float]:
    """Inlier mask (in front, error <= ``reproj_px``) and the inliers' mean error."""
    err = _reproj_errors(cam_from_world, obj, img, k)
    mask = err <= reproj_px
    mean = float(err[mask].mean()) if mask.any() else math.inf
    return mask, mean


# OpenCV 4.x/5.x: SQPnP occasionally trips an internal assertion; EPnP and the
# iterative solver are the fallbacks (DESIGN.md section 4).
_SOLVER_ORDER = ("SOLVEPNP_SQPNP", "SOLVEPNP_EPNP", "SOLVEPNP_ITERATIVE")

RANSAC_METHODS = ("usac", "classic")
"""``solve_pnp_ransac`` methods: OpenCV's USAC framework or its classic RANSAC."""


def _usac_params(
    cv2: Any, *, reproj_px: float, iterations: int, confidence: float, seed: int
) -> Any:
    """LO-RANSAC in OpenCV's USAC framework (its ``USAC_DEFAULT``), explicitly seeded.

    Uniform sampling of P3P minimal samples, MSAC scoring, inner local
    optimisation and a least-squares polish; the iteration count adapts to the
    best inlier ratio found (``confidence``), capped at ``iterations``.
    """
    params = cv2.UsacParams()
    params.threshold = float(reproj_px)
    params.confidence = float(confidence)
    params.maxIterations = int(iterations)
    params.randomGeneratorState = int(seed)
    params.isParallel = False
    params.sampler = cv2.SAMPLING_UNIFORM
    params.score = cv2.SCORE_METHOD_MSAC
    params.loMethod = cv2.LOCAL_OPTIM_INNER_LO
    params.final_polisher = cv2.LSQ_POLISHER
    return params


def solve_pnp_ransac(
    cv2: Any,
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
    *,
    reproj_px: float,
    iterations: int,
    confidence: float,
    method: str = "classic",
    seed: int = 0,
    min_inliers: int | None = None,
) -> PnPSolution | None:
    """RANSAC PnP; None when no pose is found.

    ``method="classic"`` (the default) is ``cv2.solvePnPRansac`` with the SQPnP
    solver, falling back to EPnP and the iterative solver when one raises or
    returns an unusable pose. All three draw the same EPnP minimal samples from
    OpenCV's fixed-seed generator, so when one finds no consensus at all, the
    others cannot either and are not run (``seed`` is unused here).
    ``method="usac"`` runs OpenCV's USAC LO-RANSAC (P3P samples) seeded with
    ``seed``, then SQPnP's least-squares pose on its inliers; if USAC raises,
    the classic path runs. Both are deterministic for the same input and seed.

    ``min_inliers``: a pose with fewer inliers will be rejected anyway, so the
    iteration count is capped at what finding an all-inlier sample among
    ``min_inliers`` inliers with ``confidence`` needs
    (:func:`gate_iterations`); the capped run draws the same samples as the
    uncapped one, in the same order, and stops earlier only where the inlier
    ratio of an acceptable pose allows it. None: ``iterations`` always.

    Raises:
        ConfigError: Unknown ``method``.
    """
    if method not in RANSAC_METHODS:
        raise ConfigError(f"method must be one of {RANSAC_METHODS}, got {method!r}")
    if obj.shape[0] < 6:
        return None
    obj64 = np.ascontiguousarray(obj, np.float64)
    img64 = np.ascontiguousarray(img, np.float64)
    if min_inliers is not None:
        iterations = gate_iterations(
            obj.shape[0], min_inliers, confidence, iterations, 4 if method == "usac" else 5
        )
    if method == "usac":
        params = _usac_params(
            cv2, reproj_px=reproj_px, iterations=iterations, confidence=confidence, seed=seed
        )
        try:
            ok, _, rvec, tvec, idx = cv2.solvePnPRansac(
                obj64, img64, np.array(k, np.float64), None, params=params
            )
        except cv2.error:
            pass  # the classic path below
        else:
            sol = _solution(cv2, ok, rvec, tvec, idx, obj, img, k, reproj_px, "USAC")
            return None if sol is None else _polish_sqpnp(cv2, obj64, img64, k, sol, reproj_px)
    for flag_name in _SOLVER_ORDER:
        try:
            ok, rvec, tvec, idx = cv2.solvePnPRansac(
                obj64,
                img64,
                k,
                None,
                iterationsCount=iterations,
                reprojectionError=reproj_px,
                confidence=confidence,
                flags=getattr(cv2, flag_name),
            )
        except cv2.error:
            continue
        if not ok and (idx is None or len(idx) == 0):
            return None  # no consensus: the other solvers' RANSAC draws the same samples
        sol = _solution(cv2, ok, rvec, tvec, idx, obj, img, k, reproj_px, flag_name)
        if sol is not None:
            return sol
    return None


def gate_iterations(
    n_points: int, min_inliers: int, confidence: float, iterations: int, sample_size: int = 5
) -> int:
    """RANSAC iterations that find, with ``confidence``, an all-inlier minimal sample
    when ``min_inliers`` of ``n_points`` correspondences are inliers (at most
    ``iterations``; samples drawn without replacement).

    Args:
        n_points: Correspondences.
        min_inliers: Inliers of the least acceptable pose.
        confidence: Probability of drawing at least one all-inlier sample, in (0, 1).
        iterations: The cap.
        sample_size: Minimal sample size (OpenCV's classic PnP RANSAC: 5).

    Returns:
        An iteration count in ``[1, iterations]``.
    """
    if n_points <= min_inliers:
        return 1 if n_points >= sample_size else iterations
    if min_inliers < sample_size:
        return iterations
    p = 1.0
    for i in range(sample_size):
        p *= (min_inliers - i) / (n_points - i)
    if p >= 1.0:
        return 1
    need = math.ceil(math.log(1.0 - confidence) / math.log1p(-p))
    return max(1, min(iterations, need))


def _polish_sqpnp(
    cv2: Any,
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
    sol: PnPSolution,
    reproj_px: float,
) -> PnPSolution:
    """SQPnP's global least-squares pose on ``sol``'s inliers (what the classic path
    ends with), re-scored; ``sol`` itself when SQPnP raises or keeps fewer inliers."""
    sel = sol.inliers
    if sel.sum() < 6:
        return sol
    try:
        ok, rvec, tvec = cv2.solvePnP(
            np.ascontiguousarray(obj[sel]),
            np.ascontiguousarray(img[sel]),
            k,
            None,
            flags=cv2.SOLVEPNP_SQPNP,
        )
    except cv2.error:
        return sol
    if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        return sol
    pose = _pose_from_rt(cv2, rvec, tvec)
    mask, mean = count_inliers(pose, obj, img, k, reproj_px)
    if mask.sum() < sol.n_inliers:
        return sol
    return PnPSolution(pose, mask, mean, sol.method)


def _solution(
    cv2: Any,
    ok: bool,
    rvec: Any,
    tvec: Any,
    idx: Any,
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
    reproj_px: float,
    method: str,
) -> PnPSolution | None:
    """A RANSAC result as a :class:`PnPSolution` (inliers recounted), or None."""
    if not ok or idx is None or len(idx) < 4:
        return None
    if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        return None
    pose = _pose_from_rt(cv2, rvec, tvec)
    mask, mean = count_inliers(pose, obj, img, k, reproj_px)
    return PnPSolution(pose, mask, mean, method)


def refine_pose(
    cv2: Any,
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
    solution: PnPSolution,
    *,
    reproj_px: float,
    rounds: int = 2,
) -> PnPSolution:
    """Levenberg-Marquardt on the inliers, re-selecting inliers after each round."""
    best = solution
    for _ in range(rounds):
        sel = best.inliers
        if sel.sum() < 4:
            break
        rvec, _ = cv2.Rodrigues(best.cam_from_world[:3, :3])
        tvec = best.cam_from_world[:3, 3].reshape(3, 1).copy()
        try:
            rvec, tvec = cv2.solvePnPRefineLM(
                np.ascontiguousarray(obj[sel]), np.ascontiguousarray(img[sel]), k, None, rvec, tvec
            )
        except cv2.error:
            break
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            break
        pose = _pose_from_rt(cv2, rvec, tvec)
        mask, mean = count_inliers(pose, obj, img, k, reproj_px)
        if mask.sum() < best.n_inliers or (mask.sum() == best.n_inliers and mean >= best.reproj_px):
            break
        best = PnPSolution(pose, mask, mean, best.method)
    return best


def _focal_residuals(
    x: NDArray[np.float64],
    cv2: Any,
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    centre: tuple[float, float],
) -> NDArray[np.float64]:
    """Reprojection residuals of (rvec, tvec, log f) with a fixed principal point."""
    rot, _ = cv2.Rodrigues(x[:3])
    cam = transform_points_blas_free(np.column_stack([rot, x[3:6]]), obj)
    f = math.exp(x[6])
    z = np.maximum(cam[:, 2], 1e-6)
    return np.concatenate(
        [f * cam[:, 0] / z + centre[0] - img[:, 0], f * cam[:, 1] / z + centre[1] - img[:, 1]]
    )


def refine_pose_and_focal(
    cv2: Any,
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
    solution: PnPSolution,
    *,
    reproj_px: float,
    focal_bounds: tuple[float, float],
    rounds: int = 2,
) -> tuple[PnPSolution, NDArray[np.float64]]:
    """Jointly refine pose and a shared focal length (square pixels, fixed centre).

    Robust (soft-L1) least squares over the inliers, then inliers are
    re-selected; returns the refined solution and its calibration matrix.
    """
    from scipy.optimize import least_squares

    best, best_k = solution, k
    for _ in range(rounds):
        sel = best.inliers
        if sel.sum() < 6:
            break
        o, p = obj[sel], img[sel]
        cx, cy = best_k[0, 2], best_k[1, 2]
        rvec0, _ = cv2.Rodrigues(best.cam_from_world[:3, :3])
        x0 = np.concatenate([rvec0.ravel(), best.cam_from_world[:3, 3], [math.log(best_k[0, 0])]])

        lo, hi = math.log(focal_bounds[0]), math.log(focal_bounds[1])
        x0[6] = min(max(x0[6], lo + 1e-9), hi - 1e-9)
        bounds = (
            np.array([-np.inf] * 6 + [lo]),
            np.array([np.inf] * 6 + [hi]),
        )
        fit = least_squares(
            _focal_residuals,
            x0,
            bounds=bounds,
            loss="soft_l1",
            f_scale=reproj_px,
            max_nfev=60,
            args=(cv2, o, p, (cx, cy)),
        )
        if not np.all(np.isfinite(fit.x)):
            break
        pose = _pose_from_rt(cv2, fit.x[:3], fit.x[3:6])
        f = math.exp(fit.x[6])
        new_k = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        mask, mean = count_inliers(pose, obj, img, new_k, reproj_px)
        if mask.sum() < best.n_inliers or (mask.sum() == best.n_inliers and mean >= best.reproj_px):
            break
        best, best_k = PnPSolution(pose, mask, mean, best.method), new_k
    return best, best_k


@dataclass(frozen=True, slots=True, eq=False)
class WarpSource:
    """A keyframe prepared for forward warping: grey values and world points."""

    grey: NDArray[np.float32]
    """(M,) grey values in [0, 1] of the keyframe's valid pixels."""
    points_world: NDArray[np.float64]
    """(M, 3) their 3-D points in the world frame."""
    free_space: FreeSpaceSource | None = None
    """The keyframe's depth, intrinsics and pose for the free-space test
    (:func:`~anyimagenav.geometry.visibility.unobserved_rays`); None: not tested."""


def _splat(
    source: WarpSource, cam_from_world: NDArray[np.float64], target: CameraIntrinsics
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float32]]:
    cam = transform_points_blas_free(cam_from_world, source.points_world)
    z = cam[:, 2]
    front = z > 1e-3
    safe = np.where(front, z, 1.0)
    u = np.floor(target.fx * cam[:, 0] / safe + target.cx).astype(np.intp)
    v = np.floor(target.fy * cam[:, 1] / safe + target.cy).astype(np.intp)
    ok = front & (u >= 0) & (u < target.width) & (v >= 0) & (v < target.height)
    return v[ok] * target.width + u[ok], z[ok], source.grey[ok]


def _zbuffer(
    lin: NDArray[np.intp], z: NDArray[np.float64], val: NDArray[np.float32], size: int
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float64]]:
    """Per pixel the nearest point: ``(value, covered, depth)`` images, each (size,)."""
    img = np.zeros(size, np.float32)
    mask = np.zeros(size, bool)
    depth = np.zeros(size, np.float64)
    if lin.size:
        # One sort by (pixel, depth): z / (z_max + 1) < 1 never crosses a pixel boundary.
        order = np.argsort(lin + z / (float(z.max()) + 1.0), kind="stable")
        sorted_lin = lin[order]
        first = np.ones(sorted_lin.size, bool)
        first[1:] = sorted_lin[1:] != sorted_lin[:-1]
        pick = order[first]  # the nearest surface point of each covered pixel
        img[lin[pick]] = val[pick]
        mask[lin[pick]] = True
        depth[lin[pick]] = z[pick]
    return img, mask, depth


def _drop_unobserved(
    mask: NDArray[np.bool_],
    depth: NDArray[np.float64],
    rays: NDArray[np.float64],
    world_from_target: NDArray[np.float64],
    sources: list[FreeSpaceSource],
    visibility: VisibilityConfig,
) -> NDArray[np.bool_]:
    """``mask`` without the pixels whose ray crosses space no source saw (free-space test).

    ``rays``: (size, 3) the target's pixel rays (:func:`pixel_rays`, flattened).
    """
    covered = np.flatnonzero(mask)
    if covered.size == 0 or not sources:
        return mask
    hidden = unobserved_rays(rays[covered], depth[covered], world_from_target, sources, visibility)
    out: NDArray[np.bool_] = mask.copy()
    out[covered[hidden]] = False
    return out


def _ncc(
    cv2: Any,
    warped: NDArray[np.float32],
    mask: NDArray[np.bool_],
    goal: NDArray[np.float32],
    shape: tuple[int, int],
    blur_sigma: float,
    highpass_sigma: float | None = None,
) -> tuple[float, float]:
    """Zero-mean NCC over covered pixels after normalised-convolution smoothing.

    ``highpass_sigma``: subtract both images' masked Gaussian blur of this sigma
    first (a band-pass that ignores the large-scale shading all rooms share).
    """
    w = warped.reshape(shape)
    m = mask.reshape(shape).astype(np.float32)
    if blur_sigma > 0:
        num = cv2.GaussianBlur(w * m, (0, 0), blur_sigma)
        den = cv2.GaussianBlur(m, (0, 0), blur_sigma)
        cover = den > 0.3
        w = np.where(cover, num / np.maximum(den, 1e-6), 0.0)
        g = cv2.GaussianBlur(goal.reshape(shape), (0, 0), blur_sigma)
    else:
        cover = m > 0
        g = goal.reshape(shape)
    coverage = float(cover.mean())
    if cover.sum() < 16:
        return 0.0, coverage
    if highpass_sigma is not None:
        c = cover.astype(np.float32)
        wide = np.maximum(cv2.GaussianBlur(c, (0, 0), highpass_sigma), 1e-6)
        w = (
            w
            - cv2.GaussianBlur(np.where(cover, w, 0.0).astype(np.float32), (0, 0), highpass_sigma)
            / wide
        )
        g = g - cv2.GaussianBlur((g * c).astype(np.float32), (0, 0), highpass_sigma) / wide
    a = w[cover] - w[cover].mean()
    b = g[cover] - g[cover].mean()
    denom = math.sqrt(float(a @ a) * float(b @ b))
    if denom < 1e-9:
        return 0.0, coverage
    return float(a @ b) / denom, coverage


def photometric_scores(
    cv2: Any,
    sources: dict[int, WarpSource],
    cam_from_world: NDArray[np.float64],
    goal_grey: NDArray[np.float32],
    target: CameraIntrinsics,
    *,
    blur_sigma: float = 1.0,
    highpass_sigma: float | None = None,
    per_view: bool = True,
    visibility: VisibilityConfig | None = None,
) -> tuple[float, float, dict[int, float]]:
    """Warp keyframes into the goal view and correlate with the goal image.

    Args:
        cv2: The OpenCV module.
        sources: Keyframe index -> prepared :class:`WarpSource`.
        cam_from_world: (4, 4) estimated goal pose (world -> camera).
        goal_grey: (h, w) goal grey image in [0, 1] at ``target``'s size.
        target: Goal intrinsics at the check's (small) resolution.
        blur_sigma: Smoothing of both images before correlating, pixels.
        highpass_sigma: Band-pass: subtract both images' masked blur of this
            sigma (pixels) before correlating; None keeps the low frequencies.
        per_view: Also score each keyframe alone (False: the composite only,
            and ``per_keyframe_ncc`` is empty).
        visibility: When given, goal pixels whose ray crosses space the keyframes
            never saw (a surface they could not see may stand there; sources with
            ``free_space``) are left out, as uncovered; None: every warped pixel counts.

    Returns:
        ``(ncc, coverage, per_keyframe_ncc)``: the z-buffered composite's
        zero-mean NCC, the fraction of goal pixels it covers, and each
        keyframe's own NCC.
    """
    size = target.width * target.height
    shape = (target.height, target.width)
    per: dict[int, float] = {}
    parts = []
    if visibility is not None:  # pose-only work of the free-space test, once per call
        rays = pixel_rays(target).reshape(-1, 3)
        world_from_target = invert_se3(cam_from_world)

    def visible(
        mask: NDArray[np.bool_], depth: NDArray[np.float64], srcs: list[WarpSource]
    ) -> NDArray[np.bool_]:
        if visibility is None:
            return mask
        free = [s.free_space for s in srcs if s.free_space is not None]
        return _drop_unobserved(mask, depth, rays, world_from_target, free, visibility)

    for idx, src in sources.items():
        lin, z, val = _splat(src, cam_from_world, target)
        parts.append((lin, z, val))
        if per_view:
            img, mask, depth = _zbuffer(lin, z, val, size)
            mask = visible(mask, depth, [src])
            per[idx] = _ncc(cv2, img, mask, goal_grey, shape, blur_sigma, highpass_sigma)[0]
    if not parts:
        return 0.0, 0.0, per
    lin = np.concatenate([p[0] for p in parts])
    z = np.concatenate([p[1] for p in parts])
    val = np.concatenate([p[2] for p in parts])
    img, mask, depth = _zbuffer(lin, z, val, size)
    mask = visible(mask, depth, list(sources.values()))
    ncc, coverage = _ncc(cv2, img, mask, goal_grey, shape, blur_sigma, highpass_sigma)
    return ncc, coverage, per


def refine_photometric(
    cv2: Any,
    sources: dict[int, WarpSource],
    cam_from_world: NDArray[np.float64],
    goal_grey: NDArray[np.float32],
    target: CameraIntrinsics,
    *,
    step_m: float = 0.08,
    step_rad: float = math.radians(1.5),
    levels: int = 3,
    highpass_sigma: float | None = None,
    visibility: VisibilityConfig | None = None,
) -> tuple[NDArray[np.float64], float, float]:
    """Move a goal pose to where the warped keyframes agree best with the goal image.

    Coordinate ascent of :func:`photometric_scores`' composite NCC over the six
    camera-frame motions (three translations of ``step_m``, three rotations of
    ``step_rad``), halving the steps ``levels`` times: a direct (photometric)
    refinement of a pose whose keypoints were too imprecise to place it well.
    It only climbs, so the returned NCC is never below the input pose's.

    Args:
        cv2: The OpenCV module.
        sources: Keyframe index -> prepared :class:`WarpSource`.
        cam_from_world: (4, 4) the starting pose (world -> goal camera).
        goal_grey: (h, w) goal grey image in [0, 1] at ``target``'s size.
        target: Goal intrinsics at the check's resolution.
        step_m: First translation step, metres.
        step_rad: First rotation step, radians.
        levels: Step sizes tried (each half the previous).
        highpass_sigma: As in :func:`photometric_scores`.
        visibility: As in :func:`photometric_scores`.

    Returns:
        ``(cam_from_world, ncc, coverage)`` of the best pose found.
    """

    def score(pose: NDArray[np.float64]) -> tuple[float, float]:
        ncc, coverage, _ = photometric_scores(
            cv2,
            sources,
            pose,
            goal_grey,
            target,
            highpass_sigma=highpass_sigma,
            per_view=False,
            visibility=visibility,
        )
        return ncc, coverage

    best = np.asarray(cam_from_world, np.float64)
    best_ncc, best_cov = score(best)
    steps = np.array([step_m] * 3 + [step_rad] * 3, np.float64)
    for _ in range(max(0, levels)):
        improved = True
        passes = 0
        while improved and passes < 3:
            improved, passes = False, passes + 1
            for axis in range(6):
                for sign in (1.0, -1.0):
                    delta = np.zeros(6)
                    delta[axis] = sign * steps[axis]
                    pose = _pose_from_rt(cv2, delta[3:], delta[:3]) @ best
                    ncc, cov = score(pose)
                    if ncc > best_ncc:
                        best, best_ncc, best_cov, improved = pose, ncc, cov, True
                        break
        steps = steps / 2.0
    return best, best_ncc, best_cov
