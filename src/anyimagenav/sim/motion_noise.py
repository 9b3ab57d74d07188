"""Motion noise models: noisy actuation (what the body really does) and noisy odometry.

Pure samplers for the actuation errors of
:class:`~anyimagenav.sim.noise.ActuationNoiseConfig` and :class:`Odometry`, the
drifting pose sensor of :class:`~anyimagenav.sim.noise.OdometryNoiseConfig`. Planar
motion: positions in the world XY plane (metres), yaw counter-clockwise about +Z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from anyimagenav.sim.noise import ActuationNoiseConfig, MotionNoiseParams, OdometryNoiseConfig

__all__ = [
    "BodyMotion",
    "Odometry",
    "sample_discrete_motion",
    "sample_move_by",
    "truncated_normal",
]


def truncated_normal(
    rng: np.random.Generator,
    mean: float,
    std: float,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    """One draw of ``N(mean, std)`` truncated to 3 std and to ``[lo, hi]`` (by rejection).

    The truncation interval always contains ``mean``'s 3-sigma neighbourhood's
    intersection with ``[lo, hi]``; when that is empty (``lo`` above ``mean + 3 std``),
    the bound nearest the mean is returned.
    """
    if std <= 0:
        v = mean
        if lo is not None:
            v = max(v, lo)
        if hi is not None:
            v = min(v, hi)
        return v
    a, b = mean - 3 * std, mean + 3 * std
    if lo is not None:
        a = max(a, lo)
    if hi is not None:
        b = min(b, hi)
    if a > b:
        return a if lo is not None and lo > mean else b
    for _ in range(1000):
        v = float(rng.normal(mean, std))
        if a <= v <= b:
            return v
    return min(max(mean, a), b)


@dataclass(frozen=True, slots=True)
class BodyMotion:
    """A body motion in the body's own frame at the start of the step.

    The body first translates by ``(along_m, left_m)`` (along its heading and to its
    left) and then turns by ``turn_rad``; ``turn_first_rad`` is a turn applied before the
    translation (:class:`~anyimagenav.actions.MoveBy` turns first, then drives).
    """

    along_m: float = 0.0
    """Translation along the heading (after ``turn_first_rad``)."""
    left_m: float = 0.0
    """Translation to the left of the heading."""
    turn_rad: float = 0.0
    """Heading change after the translation."""
    turn_first_rad: float = 0.0
    """Heading change before the translation."""


def _sign(x: float) -> float:
    # habitat-sim: np.sign(x + 1e-8), so 0 counts as positive.
    return 1.0 if x + 1e-8 >= 0 else -1.0


def _translation_noise(
    rng: np.random.Generator, p: MotionNoiseParams, mult: float, lo_along: float | None
) -> tuple[float, float]:
    e_along = mult * truncated_normal(
        rng,
        p.translation_mean_m[0],
        math.sqrt(p.translation_var_m2[0]),
        lo_along,
    )
    e_side = mult * truncated_normal(
        rng, p.translation_mean_m[1], math.sqrt(p.translation_var_m2[1])
    )
    return e_along, e_side


def sample_discrete_motion(
    rng: np.random.Generator,
    config: ActuationNoiseConfig,
    forward_m: float = 0.0,
    turn_rad: float = 0.0,
) -> BodyMotion:
    """The noisy body motion of a discrete forward move or turn (habitat-sim's model).

    Exactly one of ``forward_m`` (a ``MOVE_FORWARD`` of that distance) and ``turn_rad``
    (a ``TURN_LEFT`` > 0 or ``TURN_RIGHT`` < 0) is non-zero. As in habitat-sim's
    ``_noisy_action_impl``: the translation error is drawn from the motion's ``linear``
    Gaussian (for a move, its forward part truncated at ``-0.95 |forward_m|`` before the
    multiplier, so a move keeps at least 5 % of its length for multipliers up to 1),
    multiplied by ``noise_multiplier`` and by the sign of the commanded translation; the body translates along its heading by ``forward_m + e_along`` and
    sideways by ``e_side`` (habitat's local +X, the agent's right); then it turns by
    ``turn_rad + sign(turn_rad) * e_rot``, ``e_rot`` from the ``rotation`` Gaussian (for a
    turn truncated at ``-0.95 |turn_rad|`` before the multiplier) times the multiplier.

    Args:
        rng: The simulator's actuation stream.
        config: Robot, controller and multiplier.
        forward_m: Commanded forward distance.
        turn_rad: Commanded turn.

    Returns:
        The executed :class:`BodyMotion`.
    """
    mult = config.noise_multiplier
    if mult <= 0:
        return BodyMotion(along_m=forward_m, turn_rad=turn_rad)
    rotational = forward_m == 0.0 and turn_rad != 0.0
    p = config.model["rotational" if rotational else "linear"]
    lo = None if rotational else -0.95 * abs(forward_m)
    e_along, e_side = _translation_noise(rng, p, mult, lo)
    s = _sign(forward_m)
    rot_lo = -0.95 * abs(turn_rad) if rotational else None
    e_rot = mult * truncated_normal(
        rng, p.rotation_mean_rad, math.sqrt(p.rotation_var_rad2), rot_lo
    )
    return BodyMotion(
        along_m=forward_m + s * e_along,
        left_m=-s * e_side,  # habitat's perpendicular axis is the agent's right
        turn_rad=turn_rad + _sign(turn_rad) * e_rot,
    )


def sample_move_by(
    rng: np.random.Generator,
    config: ActuationNoiseConfig,
    forward_m: float,
    turn_rad: float,
) -> BodyMotion:
    """The noisy body motion of a :class:`~anyimagenav.actions.MoveBy` (already clipped).

    Zero-mean proportional errors, each a Gaussian truncated at 3 std: the turn
    ``turn_rad * (1 + N(0, turn_std_frac))`` comes first, then the drive
    ``forward_m * (1 + N(0, forward_std_frac))`` along the new heading and
    ``|forward_m| * N(0, lateral_std_frac)`` to its left, then a heading change
    ``|forward_m| * N(0, yaw_std_per_m)``.

    Args:
        rng: The simulator's actuation stream.
        config: The proportional noise fractions.
        forward_m: Commanded (clipped) forward distance.
        turn_rad: Commanded (clipped) turn.

    Returns:
        The executed :class:`BodyMotion`.
    """
    c = config
    turn = turn_rad * (1.0 + truncated_normal(rng, 0.0, c.turn_std_frac))
    along = forward_m * (1.0 + truncated_normal(rng, 0.0, c.forward_std_frac))
    d = abs(forward_m)
    left = d * truncated_normal(rng, 0.0, c.lateral_std_frac)
    yaw_after = d * truncated_normal(rng, 0.0, c.yaw_std_per_m)
    return BodyMotion(along_m=along, left_m=left, turn_rad=yaw_after, turn_first_rad=turn)


class Odometry:
    """A drifting planar pose estimate (:class:`~anyimagenav.sim.noise.OdometryNoiseConfig`).

    :meth:`reset` sets the estimate to the true start pose; each :meth:`update` takes
    the body's true motion of a step (measured in the true body frame at the start of
    the step) and integrates it, plus Gaussian errors, in the estimated frame. The error
    is a random walk: with no motion its x and y variances grow by
    ``xy_std_per_step_m**2`` per step.

    Args:
        config: The error magnitudes.
    """

    def __init__(self, config: OdometryNoiseConfig) -> None:
        self.config = config
        self.xy = np.zeros(2)
        self.yaw_rad = 0.0
        self._rng = np.random.default_rng(0)

    def reset(self, xy: tuple[float, float], yaw_rad: float, rng: np.random.Generator) -> None:
        """Start at the true pose ``(xy, yaw_rad)``; later errors come from ``rng``."""
        self.xy = np.array([float(xy[0]), float(xy[1])])
        self.yaw_rad = float(yaw_rad)
        self._rng = rng

    def update(self, forward_m: float, left_m: float, dyaw_rad: float) -> None:
        """Integrate one step's true motion (body frame at the step's start) with errors.

        Args:
            forward_m: True displacement along the old heading.
            left_m: True displacement to the left of the old heading.
            dyaw_rad: True heading change (wrapped to [-pi, pi)).
        """
        c = self.config
        moved = math.hypot(forward_m, left_m)
        s_xy = c.xy_std_per_step_m + c.xy_std_per_m * moved
        s_yaw = c.yaw_std_per_step_rad + c.yaw_std_per_m * moved + c.yaw_std_per_rad * abs(dyaw_rad)
        e = self._rng.standard_normal(3)
        dx = forward_m + s_xy * float(e[0])
        dy = left_m + s_xy * float(e[1])
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        self.xy = self.xy + np.array([cy * dx - sy * dy, sy * dx + cy * dy])
        yaw = self.yaw_rad + dyaw_rad + s_yaw * float(e[2])
        self.yaw_rad = (yaw + math.pi) % (2 * math.pi) - math.pi
