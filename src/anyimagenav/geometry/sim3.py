"""Sim(3) similarities, Umeyama's estimator and the paper's trajectory alignment.

A geometry model returns camera poses in its own canonical frame, with an
arbitrary scale; the agent records the same cameras in its metric world.
:class:`Sim3Aligner` finds the similarity ``world_from_model`` that maps the
first onto the second (paper Eq. 9, then the orientation correction, the
paper's equation ``orient_fix``) and transfers the goal camera with it (the
paper's Step 3).

Notation (Umeyama 1991, "Least-squares estimation of transformation
parameters between two point patterns", IEEE TPAMI 13(4)): source points
``x_i`` (the model's camera centres), destination points ``y_i`` (the agent's),
similarity ``y = c R x + t``.

Frames and units follow ``docs/conventions.md``: world Z-up in metres, OpenCV
camera axes, poses are ``world_from_cam`` (4, 4) rigid transforms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import ROTATION_ATOL, as_array, as_pose, as_poses, as_rotation
from anyimagenav.errors import ConfigError, ConventionError, DegenerateInputError, ShapeError

__all__ = [
    "Sim3",
    "Sim3Aligner",
    "Sim3AlignerConfig",
    "Sim3Alignment",
    "position_conditioning",
    "umeyama",
]

# Below this ratio of singular values the centred points are collinear to
# floating-point precision: the rotation about their line is not determined.
_EXACT_COLLINEAR_TOL = 1e-9
# Spread below this fraction of the coordinates' magnitude is coincidence to
# floating-point precision (zero variance).
_EXACT_COINCIDENT_TOL = 1e-12


def _readonly(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.array(arr, dtype=np.float64, copy=True)
    out.flags.writeable = False
    return out


def _project_to_so3(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Closest rotation to ``m`` in the Frobenius norm (reflection-safe polar factor).

    Umeyama 1991 Eq. 39-40 with ``S = diag(1, 1, det(U) det(V))`` (Eq. 43 form,
    which stays valid when ``m`` has rank 2).
    """
    u, _, vt = np.linalg.svd(m)
    d = np.ones(3)
    d[2] = 1.0 if np.linalg.det(u) * np.linalg.det(vt) > 0 else -1.0
    out: NDArray[np.float64] = (u * d) @ vt
    return out


def _nearest_rotations(rots: NDArray[np.float64]) -> NDArray[np.float64]:
    """Project (..., 3, 3) nearly orthonormal blocks onto SO(3) (float32 model output)."""
    u, _, vt = np.linalg.svd(rots)
    out: NDArray[np.float64] = u @ vt  # det stays +1: inputs passed the det > 0 check
    return out


def _rotation_angle_rad(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) geodesic angles of (N, 3, 3) rotations, accurate near 0 and pi.

    ``atan2(sin, cos)`` with ``sin`` from the skew part and ``cos`` from the
    trace, instead of ``arccos`` which loses half the digits near 0.
    """
    skew = np.stack(
        [
            rot[..., 2, 1] - rot[..., 1, 2],
            rot[..., 0, 2] - rot[..., 2, 0],
            rot[..., 1, 0] - rot[..., 0, 1],
        ],
        axis=-1,
    )
    sin = 0.5 * np.linalg.norm(skew, axis=-1)
    cos = 0.5 * (np.trace(rot, axis1=-2, axis2=-1) - 1.0)
    out: NDArray[np.float64] = np.arctan2(sin, cos)
    return out


@dataclass(frozen=True, slots=True, eq=False)
class Sim3:
    """A similarity transform ``x -> scale * rotation @ x + translation``.

    Named like a pose, by direction: a ``Sim3`` used as ``world_from_model``
    maps points in the model's frame to the world. Applied to a *camera pose*
    (:meth:`apply_pose`) the result stays rigid: the scale multiplies the
    camera's position only.

    Raises:
        ShapeError: ``rotation`` is not (3, 3) or ``translation`` not (3,).
        ConventionError: ``rotation`` is not in SO(3), or ``scale`` is not a
            finite number > 0.
        DegenerateInputError: Non-finite entries.
    """

    scale: float
    """Positive scale factor ``c`` (dimensionless: target units per source unit)."""
    rotation: NDArray[np.float64]
    """(3, 3) proper rotation ``R``."""
    translation: NDArray[np.float64]
    """(3,) translation ``t``, in target units."""

    def __post_init__(self) -> None:
        scale = float(self.scale)
        if not math.isfinite(scale) or scale <= 0.0:
            raise ConventionError(f"scale: must be a finite number > 0, got {self.scale}")
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "rotation", _readonly(as_rotation("rotation", self.rotation)))
        object.__setattr__(
            self, "translation", _readonly(as_array("translation", self.translation, (3,)))
        )

    @classmethod
    def identity(cls) -> Sim3:
        """The identity similarity (scale 1, no rotation, no translation)."""
        return cls(1.0, np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, matrix: ArrayLike, *, atol: float = ROTATION_ATOL) -> Sim3:
        """Split a (4, 4) similarity matrix ``[[c R, t], [0, 1]]``.

        Args:
            matrix: (4, 4) homogeneous similarity.
            atol: Tolerance on the orthonormality of ``A / c``, ``A`` the upper-left block.

        Raises:
            ShapeError: Not (4, 4).
            DegenerateInputError: Non-finite entries.
            ConventionError: Bottom row not ``[0, 0, 0, 1]``, ``det(A) <= 0``
                (a reflection or a collapse), or ``A`` is not a scaled rotation.
        """
        m = as_array("matrix", matrix, (4, 4))
        if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
            raise ConventionError(f"matrix: bottom row must be [0, 0, 0, 1], got {m[3].tolist()}")
        a = m[:3, :3]
        det = float(np.linalg.det(a))
        if not det > 0.0:
            raise ConventionError(
                f"matrix: the 3x3 block has det = {det:.3g}; a similarity needs det > 0"
            )
        c = det ** (1.0 / 3.0)
        return cls(c, as_rotation("matrix[:3, :3] / scale", a / c, atol=atol), m[:3, 3])

    @property
    def matrix(self) -> NDArray[np.float64]:
        """(4, 4) homogeneous matrix ``[[scale * R, t], [0, 0, 0, 1]]``."""
        out = np.eye(4)
        out[:3, :3] = self.scale * self.rotation
        out[:3, 3] = self.translation
        return out

    def inverse(self) -> Sim3:
        """The inverse similarity ``x -> (1/c) R^T (x - t)``."""
        rt = self.rotation.T
        return Sim3(1.0 / self.scale, rt, -(rt @ self.translation) / self.scale)

    def compose(self, other: Sim3) -> Sim3:
        """``self @ other``: apply ``other`` first, then ``self`` (``a_from_c = a_from_b.compose(b_from_c)``)."""
        if not isinstance(other, Sim3):
            raise ShapeError("other", "a Sim3", type(other).__name__)
        return Sim3(
            self.scale * other.scale,
            self.rotation @ other.rotation,
            self.scale * (self.rotation @ other.translation) + self.translation,
        )

    def apply_points(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map (N, 3) points: ``c R p + t`` for each row."""
        pts = as_array("points", points, (None, 3))
        out: NDArray[np.float64] = self.scale * (pts @ self.rotation.T) + self.translation
        return out

    def apply_pose(
        self, world_from_cam: ArrayLike, *, atol: float = ROTATION_ATOL
    ) -> NDArray[np.float64]:
        """Carry a rigid (4, 4) camera pose through the similarity.

        The camera centre moves like a point (``c R p + t``) and its
        orientation is rotated (``R R_cam``); the output is rigid.

        Args:
            world_from_cam: (4, 4) rigid pose in the similarity's source frame.
            atol: Tolerance on the input's ``|R^T R - I|``; the rotation block is
                projected onto SO(3) first, so the output is rigid to float64
                precision even for float32 model output.

        Returns:
            (4, 4) rigid pose in the target frame.

        Raises:
            ShapeError: Not (4, 4).
            DegenerateInputError: Non-finite entries.
            ConventionError: Not rigid within ``atol``.
        """
        pose = as_pose("world_from_cam", world_from_cam, atol=atol)
        out = np.eye(4)
        out[:3, :3] = self.rotation @ _nearest_rotations(pose[:3, :3])
        out[:3, 3] = self.scale * (self.rotation @ pose[:3, 3]) + self.translation
        return out

    def __repr__(self) -> str:
        return (
            f"Sim3(scale={self.scale:.6g}, rotation={self.rotation.tolist()}, "
            f"translation={self.translation.tolist()})"
        )


@dataclass(frozen=True, slots=True)
class _UmeyamaParts:
    """Intermediate quantities of Umeyama's estimator, for the aligner."""

    mu_x: NDArray[np.float64]
    mu_y: NDArray[np.float64]
    var_x: float
    var_y: float
    d: NDArray[np.float64]  # singular values of Sigma_xy (Eq. 38)
    rotation: NDArray[np.float64]  # Eq. 40
    trace_ds: float  # tr(D S), numerator of Eq. 42


def _umeyama_parts(x: NDArray[np.float64], y: NDArray[np.float64]) -> _UmeyamaParts:
    """Umeyama 1991 Eq. 34-43 without any degeneracy check (never NaN)."""
    n = x.shape[0]
    mu_x = x.mean(axis=0)  # Eq. 34
    mu_y = y.mean(axis=0)  # Eq. 35
    xc = x - mu_x
    yc = y - mu_y
    var_x = float(np.einsum("ij,ij->", xc, xc)) / n  # Eq. 36
    var_y = float(np.einsum("ij,ij->", yc, yc)) / n  # Eq. 37
    sigma_xy = (yc.T @ xc) / n  # Eq. 38
    u, d, vt = np.linalg.svd(sigma_xy)
    # Eq. 39/43: S = diag(1, 1, -1) when det(U) det(V) < 0, which keeps R a
    # rotation when the best orthogonal fit would be a reflection.
    s = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2] = -1.0
    rotation = (u * s) @ vt  # Eq. 40
    return _UmeyamaParts(mu_x, mu_y, var_x, var_y, d, rotation, float(d @ s))


def _spread_and_conditioning(
    pts: NDArray[np.float64],
) -> tuple[float, float, NDArray[np.float64]]:
    """RMS distance from the centroid, ratio s2/s1 of centred singular values, and those values."""
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False) if pts.shape[0] else np.zeros(3)
    spread = float(math.sqrt(float(np.einsum("ij,ij->", centred, centred)) / max(pts.shape[0], 1)))
    ratio = float(sv[1] / sv[0]) if sv.shape[0] > 1 and sv[0] > 0 else 0.0
    return spread, ratio, sv


def position_conditioning(positions: ArrayLike) -> tuple[float, float]:
    """How well (N, 3) positions fix a Sim(3) alignment, as :class:`Sim3Aligner` judges it.

    Returns:
        ``(spread_m, ratio)``: the RMS distance of the positions from their centroid
        (compared with ``Sim3AlignerConfig.min_spread_m``), and ``s2 / s1`` of the
        centred singular values (compared with ``Sim3AlignerConfig.collinear_ratio``;
        0 for collinear or fewer than two distinct positions).

    Raises:
        ShapeError: ``positions`` is not (N, 3).
    """
    pts = as_array("positions", positions, (None, 3))
    spread, ratio, _ = _spread_and_conditioning(pts)
    return spread, ratio


def _is_coincident(pts: NDArray[np.float64], spread: float) -> bool:
    magnitude = float(np.abs(pts).max(initial=0.0))
    return spread == 0.0 or spread <= _EXACT_COINCIDENT_TOL * magnitude


def umeyama(src: ArrayLike, dst: ArrayLike, with_scale: bool = True) -> Sim3:
    """Least-squares similarity between point sets (Umeyama 1991; paper Eq. 9).

    Minimises ``sum_i ||dst_i - (c R src_i + t)||^2`` over ``c > 0``,
    ``R`` in SO(3) (never a reflection) and ``t``.

    Args:
        src: (N, 3) source points ``x_i`` (e.g. the model's camera centres).
        dst: (N, 3) destination points ``y_i`` (e.g. the agent's camera centres).
        with_scale: Estimate ``c``; if False, ``c = 1`` (a rigid fit).

    Returns:
        The similarity ``dst_from_src``.

    Raises:
        ShapeError: Not (N, 3), or different N.
        DegenerateInputError: Non-finite values; fewer than 3 pairs; coincident
            points (zero variance) in ``src`` or ``dst``; collinear points in
            ``src`` or ``dst`` or a rank < 2 cross-covariance (the rotation
            about the line is undetermined).
    """
    x = as_array("src", src, (None, 3))
    y = as_array("dst", dst, (None, 3))
    if x.shape[0] != y.shape[0]:
        raise ShapeError("dst", f"({x.shape[0]}, 3) to match src", y.shape)
    n = x.shape[0]
    if n < 3:
        raise DegenerateInputError(
            f"umeyama: needs at least 3 point pairs to fix a rotation, got {n}"
        )
    # Centre and scale each set first, so coordinates far from the origin (or of any
    # magnitude up to float64's range) neither overflow the covariance nor lose
    # precision; the similarity is composed back below.
    normed = []
    for name, pts in (("src", x), ("dst", y)):
        centre = pts.mean(axis=0)
        centred = pts - centre
        size = float(np.abs(centred).max(initial=0.0))
        magnitude = float(np.abs(pts).max(initial=0.0))
        if size == 0.0 or size <= _EXACT_COINCIDENT_TOL * magnitude:
            raise DegenerateInputError(
                f"umeyama: {name} points are coincident (zero variance); "
                "scale and rotation are undetermined"
            )
        unit = centred / size
        _, ratio, _ = _spread_and_conditioning(unit)
        if ratio <= _EXACT_COLLINEAR_TOL:
            raise DegenerateInputError(
                f"umeyama: {name} points are collinear (singular-value ratio {ratio:.1e}); "
                "the rotation about their line is undetermined"
            )
        normed.append((centre, size, unit))
    (mx, sx, xn), (my, sy, yn) = normed
    parts = _umeyama_parts(xn, yn)
    if parts.d[1] <= _EXACT_COLLINEAR_TOL * parts.d[0]:
        raise DegenerateInputError(
            "umeyama: the cross-covariance of src and dst has rank < 2; "
            "the rotation is undetermined"
        )
    # On the unit sets y_n = c_n R x_n + t_n (Eq. 41-42); with x = mx + sx x_n and
    # y = my + sy y_n this is y = (sy c_n / sx) R x + my + sy t_n - (sy c_n / sx) R mx.
    c_n = parts.trace_ds / parts.var_x if with_scale else sx / sy  # Eq. 42
    t_n = parts.mu_y - c_n * (parts.rotation @ parts.mu_x)  # Eq. 41
    c = c_n * sy / sx
    t = my + sy * t_n - c * (parts.rotation @ mx)
    return Sim3(c, parts.rotation, t)


@dataclass(frozen=True, slots=True)
class Sim3AlignerConfig:
    """Settings of :class:`Sim3Aligner`.

    The aligner distinguishes three kinds of input (see :meth:`Sim3Aligner.align`):
    *undetermined* (always an error), *ill-conditioned* (an error unless
    ``allow_ill_conditioned``, then a flagged result) and *normal*.
    """

    min_views: int = 3
    """Fewer frames than this is ill-conditioned (the paper asks for at least three positions)."""
    collinear_ratio: float = 0.05
    """Reference positions whose centred singular values have ``s2 / s1`` below
    this are called collinear. With ``orientation_correction`` this is a normal
    case (reported only); without it the rotation about the line rests on
    noise and the input is ill-conditioned."""
    min_spread_m: float = 0.02
    """When the scale is estimated, reference positions whose RMS distance from
    their centroid is below this (metres) are ill-conditioned: the scale is
    then fixed by centimetres of motion."""
    orientation_correction: bool = True
    """Apply the paper's Step 2 (rotation from camera orientations, applied
    about the reference centroid). Off: positions alone (Step 1 only)."""
    allow_ill_conditioned: bool = False
    """Return a result flagged ``ill_conditioned`` instead of raising for
    ill-conditioned input. Undetermined input raises regardless."""
    rotation_atol: float = 1e-4
    """Tolerance on ``|R^T R - I|`` of the input rotation blocks (the same as
    :class:`~anyimagenav.backends.base.MultiViewPrediction`'s, for float32 model
    output); blocks within it are projected onto SO(3) before use."""

    def __post_init__(self) -> None:
        if isinstance(self.min_views, bool) or not isinstance(self.min_views, int):
            raise ConfigError(f"min_views must be an int, got {self.min_views!r}")
        if self.min_views < 1:
            raise ConfigError(f"min_views must be >= 1, got {self.min_views}")
        if not 0.0 <= self.collinear_ratio < 1.0:
            raise ConfigError(f"collinear_ratio must be in [0, 1), got {self.collinear_ratio}")
        if not (math.isfinite(self.min_spread_m) and self.min_spread_m >= 0.0):
            raise ConfigError(f"min_spread_m must be finite and >= 0, got {self.min_spread_m}")
        if not (math.isfinite(self.rotation_atol) and self.rotation_atol > 0.0):
            raise ConfigError(f"rotation_atol must be finite and > 0, got {self.rotation_atol}")


@dataclass(frozen=True, slots=True, eq=False)
class Sim3Alignment:
    """Result of :meth:`Sim3Aligner.align`: ``world_from_model`` and its diagnostics.

    ``transform`` is the composed Step 1 + Step 2 similarity; :meth:`apply`
    carries a predicted camera pose (the goal) into the world (Step 3).
    """

    transform: Sim3
    """Composed similarity ``world_from_model`` (Steps 1 and 2), to apply to the goal."""
    umeyama: Sim3
    """Step 1 alone (paper Eq. 9). When the reference positions are collinear the
    positions do not fix the rotation about their line; Step 1 then takes its
    rotation from the camera orientations and ``orientation_correction`` is the identity."""
    orientation_correction: NDArray[np.float64]
    """(3, 3) ``R_or`` of Eq. ``orient_fix``, applied about ``reference_centroid``."""
    reference_centroid: NDArray[np.float64]
    """(3,) ``Y_bar``, the mean reference camera centre (world, metres)."""
    residuals_m: NDArray[np.float64]
    """(N,) per-frame camera-centre error ``||Y_k - transform(X_k)||`` (metres)."""
    rotation_residuals_deg: NDArray[np.float64]
    """(N,) per-frame angle between ``R_ref_k`` and the aligned ``R R_pred_k`` (degrees)."""
    conditioning: float
    """``s2 / s1``, the ratio of the second to the first singular value of the
    centred reference positions: 1 for an isotropic cloud, 0 for collinear or
    coincident positions."""
    spread_m: float
    """RMS distance of the reference camera centres from ``reference_centroid`` (metres)."""
    collinear: bool
    """``conditioning < config.collinear_ratio`` (the robot drove straight)."""
    ill_conditioned: bool
    """True when the input was ill-conditioned and the config allowed a result; see ``reasons``."""
    scale_estimated: bool
    """False when the caller passed the scale."""
    reasons: tuple[str, ...] = field(default=())
    """Human-readable notes on every flag raised (collinear, ill-conditioned...)."""
    rotation_atol: float = 1e-4
    """Tolerance on the rotation block of poses passed to :meth:`apply`."""

    @property
    def scale(self) -> float:
        """The composed transform's scale ``s`` (world metres per model unit)."""
        return self.transform.scale

    @property
    def n_views(self) -> int:
        """Number of frames N used for the alignment."""
        return int(self.residuals_m.shape[0])

    @property
    def residual_rms_m(self) -> float:
        """RMS of :attr:`residuals_m` (metres)."""
        return float(np.sqrt(np.mean(self.residuals_m**2)))

    @property
    def rotation_residual_rms_deg(self) -> float:
        """RMS of :attr:`rotation_residuals_deg` (degrees)."""
        return float(np.sqrt(np.mean(self.rotation_residuals_deg**2)))

    def apply(self, world_from_cam: ArrayLike) -> NDArray[np.float64]:
        """Step 3: carry a predicted camera pose into the world.

        ``T_g* = transform . T_g_hat``: the camera centre maps as a point
        (``s R p + t``), the orientation is rotated (``R R_cam``); the output is rigid.

        Args:
            world_from_cam: (4, 4) rigid pose in the model's frame (e.g. the goal camera).

        Returns:
            (4, 4) rigid ``world_from_cam`` in the agent's world (Z-up, metres, OpenCV camera).
        """
        return self.transform.apply_pose(world_from_cam, atol=self.rotation_atol)

    def predicted_goal_error_m(
        self,
        goal_world_from_cam: ArrayLike | None = None,
        *,
        goal_pred: ArrayLike | None = None,
    ) -> float:
        """A first-order estimate of the goal-position error, for gating.

        Pass the goal once, as a (4, 4) pose or a (3,) position: either in the
        world after :meth:`apply` (``goal_world_from_cam``, positional) or in
        the model's frame as the geometry model returned it (``goal_pred``).
        With ``d`` the distance from the reference centroid to the aligned
        goal, ``L`` = :attr:`spread_m`, ``N`` views, ``r`` the position
        residual RMS and ``rho`` the rotation residual RMS (radians), both with
        ``N - 1`` degrees of freedom (``r^2 = sum_k e_k^2 / (N - 1)``):

        ``err^2 = r^2 + (r^2 + d^2 rho^2 + [d^2 r^2 / L^2]) / N``

        The first ``r^2`` stands for the goal's own pose noise (taken equal to
        a keyframe's), the rest for the alignment: translation error at the
        centroid, rotation error times the lever arm ``d``, and (only when the
        scale was estimated: the bracketed term) scale error ``~ r / L`` times
        ``d``. A single view (no residual degrees of freedom) gives ``inf``.

        Returns:
            Predicted error in metres (finite and >= 0, or ``inf``).

        Raises:
            ShapeError: Neither or both arguments, or a wrong shape.
            ConventionError: A (4, 4) goal that is not rigid.
        """
        if (goal_pred is None) == (goal_world_from_cam is None):
            raise ShapeError(
                "goal_world_from_cam",
                "exactly one of goal_world_from_cam or goal_pred",
                "both or neither",
            )
        name, value = (
            ("goal_pred", goal_pred)
            if goal_pred is not None
            else ("goal_world_from_cam", goal_world_from_cam)
        )
        try:
            shape: tuple[int, ...] = np.asarray(value).shape
        except (TypeError, ValueError):
            shape = ()
        if shape == (4, 4):
            pos = as_pose(name, value, atol=self.rotation_atol)[:3, 3]
        else:
            pos = as_array(name, value, (3,))
        if goal_pred is not None:
            pos = self.transform.apply_points(pos[None])[0]
        n = self.n_views
        if n < 2:
            return math.inf
        r2 = float(np.sum(self.residuals_m**2)) / (n - 1)
        rho2 = float(np.sum(np.radians(self.rotation_residuals_deg) ** 2)) / (n - 1)
        d2 = float(np.sum((pos - self.reference_centroid) ** 2))
        align2 = r2 + d2 * rho2
        if self.scale_estimated and r2 > 0.0:
            if self.spread_m <= 0.0:
                return math.inf
            align2 += d2 * r2 / self.spread_m**2
        return float(math.sqrt(r2 + align2 / n))


class Sim3Aligner:
    """Align a model's camera trajectory to the agent's (paper Eq. 9 and ``orient_fix``).

    Step 1 fits the similarity between camera centres (Umeyama), or, with a
    known scale, the rotation and translation only. Step 2 (orientation
    correction) rotates about the reference centroid ``Y_bar`` by
    ``R_or = argmin sum_k ||R_ref_k - R_or R* R_pred_k||_F^2`` (the chordal L2
    mean of ``R_ref_k (R* R_pred_k)^T``, projected to SO(3)). Step 3
    (:meth:`Sim3Alignment.apply`) carries the goal pose.

    Composing Steps 1 and 2 gives ``R = R_or R*``, which equals the chordal mean
    of ``R_ref_k R_pred_k^T`` whatever ``R*`` is, and ``t = Y_bar - s R X_bar``.
    That is why collinear reference positions (the robot drove straight),
    where positions leave the rotation about the line undetermined, are a
    normal case with the correction on.

    Args:
        config: Settings; the defaults follow the paper.
    """

    def __init__(self, config: Sim3AlignerConfig | None = None) -> None:
        if config is not None and not isinstance(config, Sim3AlignerConfig):
            raise ConfigError(f"config must be a Sim3AlignerConfig, got {type(config).__name__}")
        self.config = config if config is not None else Sim3AlignerConfig()

    def align(
        self,
        pred_world_from_cam: ArrayLike,
        ref_world_from_cam: ArrayLike,
        *,
        scale: float | None = None,
    ) -> Sim3Alignment:
        """Find ``world_from_model`` mapping predicted cameras onto reference cameras.

        Args:
            pred_world_from_cam: (N, 4, 4) rigid camera poses in the model's
                frame (OpenCV cameras, arbitrary scale), e.g. a geometry
                backend's output for the keyframes.
            ref_world_from_cam: (N, 4, 4) rigid poses of the same cameras in
                the agent's world (Z-up, metres).
            scale: Known ``world / model`` scale (e.g. from metric against
                predicted depth); then only rotation and translation are fitted.

        Returns:
            The alignment; apply it to the goal with :meth:`Sim3Alignment.apply`.

        Raises:
            ShapeError: Wrong shapes or N mismatch.
            ConventionError: A rotation block is not in SO(3) or a bottom row is wrong.
            DegenerateInputError: Undetermined input, always: non-finite values,
                no frames, a non-positive or non-finite ``scale``; with the
                scale estimated, fewer than 2 frames or coincident
                (zero-variance) predicted or reference centres; without the
                orientation correction, fewer than 3 frames or exactly collinear
                reference centres; camera orientations whose relative rotations
                average to a rank < 2 matrix. Ill-conditioned input unless
                ``config.allow_ill_conditioned`` (fewer than ``min_views``
                frames, reference spread below ``min_spread_m`` with the scale
                estimated, collinear reference centres without the orientation
                correction).
        """
        cfg = self.config
        pred = as_poses("pred_world_from_cam", pred_world_from_cam, atol=cfg.rotation_atol).copy()
        ref = as_poses("ref_world_from_cam", ref_world_from_cam, atol=cfg.rotation_atol).copy()
        if pred.shape[0] != ref.shape[0]:
            raise ShapeError(
                "ref_world_from_cam",
                f"({pred.shape[0]}, 4, 4) to match pred_world_from_cam",
                ref.shape,
            )
        n = pred.shape[0]
        if n == 0:
            raise DegenerateInputError("align: no frames (N = 0)")
        pred[:, :3, :3] = _nearest_rotations(pred[:, :3, :3])
        ref[:, :3, :3] = _nearest_rotations(ref[:, :3, :3])
        scale_estimated = scale is None
        if scale is not None:
            if isinstance(scale, bool) or not isinstance(scale, (int, float, np.number)):
                raise ShapeError("scale", "a positive real number or None", type(scale).__name__)
            known = float(scale)
            if not math.isfinite(known) or known <= 0.0:
                raise DegenerateInputError(f"scale: must be finite and > 0, got {scale}")

        x = pred[:, :3, 3]
        y = ref[:, :3, 3]
        spread_y, conditioning, _ = _spread_and_conditioning(y)
        spread_x, cond_x, _ = _spread_and_conditioning(x)
        collinear = conditioning < cfg.collinear_ratio
        exactly_collinear = conditioning <= _EXACT_COLLINEAR_TOL
        reasons: list[str] = []
        ill: list[str] = []

        # --- undetermined input: no defined answer ---------------------------
        if scale_estimated:
            if n < 2:
                raise DegenerateInputError(
                    f"align: needs at least 2 frames to estimate the scale, got {n}; pass scale="
                )
            if _is_coincident(y, spread_y):
                raise DegenerateInputError(
                    "align: reference camera centres are coincident (zero variance: the "
                    "agent did not move); the scale is undetermined; pass scale="
                )
            if _is_coincident(x, spread_x):
                raise DegenerateInputError(
                    "align: predicted camera centres are coincident (zero variance); "
                    "the scale is undetermined; pass scale="
                )
        if not cfg.orientation_correction:
            if n < 3:
                raise DegenerateInputError(
                    f"align: needs at least 3 frames without orientation correction, got {n}"
                )
            if exactly_collinear or cond_x <= _EXACT_COLLINEAR_TOL:
                which = "reference" if exactly_collinear else "predicted"
                raise DegenerateInputError(
                    f"align: {which} camera centres are collinear (or coincident); the rotation "
                    "about their line is undetermined without orientation correction"
                )

        # --- ill-conditioned input: solvable, poorly -------------------------
        if n < cfg.min_views:
            ill.append(f"only {n} frames (min_views = {cfg.min_views})")
        if scale_estimated and spread_y < cfg.min_spread_m:
            ill.append(
                f"reference spread {spread_y:.3g} m < min_spread_m = {cfg.min_spread_m} m "
                "(scale poorly determined)"
            )
        if collinear:
            if cfg.orientation_correction and _is_coincident(y, spread_y):
                reasons.append(
                    "coincident reference centres (the agent only turned): rotation taken "
                    "from camera orientations, translation from the centroid"
                )
            elif cfg.orientation_correction:
                reasons.append(
                    f"collinear reference centres (s2/s1 = {conditioning:.2e}): rotation taken "
                    "from camera orientations"
                )
            else:
                ill.append(
                    f"collinear reference centres (s2/s1 = {conditioning:.2e}) without "
                    "orientation correction"
                )
        if ill and not cfg.allow_ill_conditioned:
            raise DegenerateInputError(
                "align: ill-conditioned input: "
                + "; ".join(ill)
                + " (set allow_ill_conditioned=True to get a flagged result)"
            )
        reasons.extend(f"ill-conditioned: {msg}" for msg in ill)

        # --- Step 1: Sim(3) position alignment (Eq. 9) -----------------------
        x_s = x if scale_estimated else known * x
        parts = _umeyama_parts(x_s, y)
        if scale_estimated:
            s = parts.trace_ds / parts.var_x  # Umeyama Eq. 42
        else:
            s = known
        mu_x, mu_y = x.mean(axis=0), parts.mu_y

        # --- Step 2: orientation correction (Eq. orient_fix) ----------------
        if cfg.orientation_correction:
            # Chordal L2 mean of the relative rotations R_ref_k R_pred_k^T.
            m = np.einsum("nij,nkj->ik", ref[:, :3, :3], pred[:, :3, :3])
            sv = np.linalg.svd(m, compute_uv=False)
            if sv[1] <= 1e-6 * n:
                raise DegenerateInputError(
                    "align: camera orientations are inconsistent: the relative rotations "
                    "R_ref_k R_pred_k^T average to a rank < 2 matrix, so no mean rotation exists"
                )
            rot = _project_to_so3(m)
            step1_rot = rot if (collinear or n < 3) else parts.rotation
        else:
            if parts.d[1] <= _EXACT_COLLINEAR_TOL * parts.d[0]:
                raise DegenerateInputError(
                    "align: the cross-covariance of predicted and reference centres has "
                    "rank < 2; the rotation is undetermined without orientation correction"
                )
            rot = parts.rotation
            step1_rot = rot
        # Step 1 maps the centroid of X onto Y_bar (Umeyama Eq. 41).
        step1 = Sim3(s, step1_rot, mu_y - s * (step1_rot @ mu_x))
        r_or = rot @ step1_rot.T
        # Rotating Step 1's output by R_or about Y_bar keeps mu_x -> Y_bar, so
        # the composed transform is (s, R_or R*, Y_bar - s R_or R* X_bar).
        transform = Sim3(s, rot, mu_y - s * (rot @ mu_x))

        residuals = np.linalg.norm(transform.apply_points(x) - y, axis=1)
        rel = np.einsum("nij,njk->nik", np.swapaxes(ref[:, :3, :3], 1, 2), rot @ pred[:, :3, :3])
        rot_res = np.degrees(_rotation_angle_rad(rel))
        return Sim3Alignment(
            transform=transform,
            umeyama=step1,
            orientation_correction=_readonly(r_or),
            reference_centroid=_readonly(mu_y),
            residuals_m=_readonly(residuals),
            rotation_residuals_deg=_readonly(rot_res),
            conditioning=conditioning,
            spread_m=spread_y,
            collinear=collinear,
            ill_conditioned=bool(ill),
            scale_estimated=scale_estimated,
            reasons=tuple(reasons),
            rotation_atol=cfg.rotation_atol,
        )
