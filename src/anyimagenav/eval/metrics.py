"""Episode metrics of the paper (Sec. 3.1) and habitat-lab: eps_pos, eps_head, success, SPL.

Positions are in the Z-up world (metres); the ground plane is XY. Yaw is
counter-clockwise about +Z from +X, in radians (``docs/conventions.md``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError

__all__ = ["heading_error_deg", "position_error_m", "spl", "success"]


def _ground_xy(name: str, value: ArrayLike) -> tuple[float, float]:
    try:
        shape: tuple[int, ...] = np.asarray(value).shape
    except (TypeError, ValueError):
        shape = ()
    arr = as_array(name, value, (3,) if shape == (3,) else (2,))
    return float(arr[0]), float(arr[1])


def _finite_scalar(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ShapeError(name, "a real number", type(value).__name__)
    out = float(value)
    if not math.isfinite(out):
        raise DegenerateInputError(f"{name}: must be finite, got {value}")
    return out


def position_error_m(agent_xy: ArrayLike, goal_xy: ArrayLike) -> float:
    """``eps_pos``: ground-plane distance between the agent and the goal camera (metres).

    Args:
        agent_xy: (2,) agent position ``(x, y)``, or (3,) ``(x, y, z)`` whose
            ``z`` is dropped (projection onto the ground plane).
        goal_xy: (2,) or (3,) goal camera position, the same way.

    Returns:
        ``||p_agent - p_goal||_2`` over ``x, y``.

    Raises:
        ShapeError: Not (2,) or (3,).
        DegenerateInputError: Non-finite values.
    """
    ax, ay = _ground_xy("agent_xy", agent_xy)
    gx, gy = _ground_xy("goal_xy", goal_xy)
    return math.hypot(ax - gx, ay - gy)


def heading_error_deg(agent_yaw_rad: float, goal_yaw_rad: float) -> float:
    """``eps_head``: the smallest absolute yaw difference, in degrees in [0, 180].

    The paper writes ``|psi_hat - psi_g|_180``; we read it as the minimum
    angular difference on the circle (so 350 deg vs 10 deg is 20 deg, and a
    camera facing backwards is 180 deg off).

    Args:
        agent_yaw_rad: Agent (camera) yaw, radians, CCW about +Z from +X; any range.
        goal_yaw_rad: Goal camera yaw, the same way.

    Raises:
        ShapeError: Not a real number.
        DegenerateInputError: Non-finite values.
    """
    a = _finite_scalar("agent_yaw_rad", agent_yaw_rad)
    g = _finite_scalar("goal_yaw_rad", goal_yaw_rad)
    diff = math.degrees(abs(a - g)) % 360.0
    return min(diff, 360.0 - diff)


def success(stopped: bool, position_error_m: float, *, success_distance_m: float) -> bool:
    """Whether the agent called STOP strictly within ``success_distance_m`` of the goal.

    Args:
        stopped: The episode ended with the agent's STOP action (not a time-out).
        position_error_m: ``eps_pos`` of the final pose (metres).
        success_distance_m: The task's threshold (the paper: 1.0 m; habitat-lab's
            ImageNav config silently uses 0.2 m, hence no default).

    Raises:
        ConfigError: ``success_distance_m`` is not finite and > 0.
        ShapeError: ``stopped`` is not a bool.
        DegenerateInputError: ``position_error_m`` is negative or not finite.
    """
    if not isinstance(stopped, (bool, np.bool_)):
        raise ShapeError("stopped", "a bool", type(stopped).__name__)
    if isinstance(success_distance_m, bool) or not (
        isinstance(success_distance_m, (int, float, np.integer, np.floating))
        and math.isfinite(success_distance_m)
        and success_distance_m > 0
    ):
        raise ConfigError(f"success_distance_m must be finite and > 0, got {success_distance_m!r}")
    err = _finite_scalar("position_error_m", position_error_m)
    if err < 0:
        raise DegenerateInputError(f"position_error_m: must be >= 0, got {err}")
    return bool(stopped) and err < float(success_distance_m)


def spl(success: bool, shortest_path_m: float, path_length_m: float) -> float:
    """Success weighted by path length: ``S * l / max(l, p)`` (Anderson et al. 2018).

    Args:
        success: The episode's success (see :func:`success`).
        shortest_path_m: ``l``, the geodesic start-to-goal distance (metres, >= 0).
        path_length_m: ``p``, the summed Euclidean lengths of the agent's steps (metres, >= 0).

    Returns:
        A value in [0, 1]. When ``l = p = 0`` (the start is the goal and the
        agent did not move) the ratio is defined as 1, so the result is ``S``;
        ``l = 0 < p`` gives 0 by the formula.

    Raises:
        ShapeError: ``success`` is not a bool.
        DegenerateInputError: A length is negative or not finite.
    """
    if not isinstance(success, (bool, np.bool_)):
        raise ShapeError("success", "a bool", type(success).__name__)
    shortest = _finite_scalar("shortest_path_m", shortest_path_m)
    length = _finite_scalar("path_length_m", path_length_m)
    for name, value in (("shortest_path_m", shortest), ("path_length_m", length)):
        if value < 0:
            raise DegenerateInputError(f"{name}: must be >= 0, got {value}")
    if not success:
        return 0.0
    denom = max(shortest, length)
    return 1.0 if denom == 0.0 else shortest / denom
