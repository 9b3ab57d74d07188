"""Geodesic distance fields (scikit-fmm) and SemExp's plain FMM planner.

:func:`geodesic_distance_field` wraps ``skfmm.distance`` on a masked array and
validates its input first: scikit-fmm answers a fully masked array, a masked
source, NaN and a zero speed with the same misleading ``ValueError`` ("no zero
contour"). Unreachable cells come back *masked*; they are filled with ``inf``.

:class:`FMMPlanner` reproduces SemExp's local policy (Chaplot et al. 2020,
``fmm_planner.py``) as the ablation baseline of Eq. 6: obstacles dilated by
3 cells, the target dilated by 10 cells, candidate waypoints on a ring of
radius 5 cells around the agent, the argmin of the geodesic distance, STOP
within 5 cells of the dilated target. Distances here are in metres
(``dx = cell_m``); the argmin is the same as SemExp's cell units.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_array, as_finite_float
from anyimagenav.actions import DiscreteAction
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.mapping.occupancy import disk_structure
from anyimagenav.planning.result import PlanResult, PlanStatus

__all__ = [
    "FMMPlanner",
    "FMMPlannerConfig",
    "GridKind",
    "action_toward",
    "geodesic_distance_field",
    "ring_offsets",
]

GridKind = Literal["obstacles", "traversable"]
"""What the planner's grid argument holds: True = obstacle, or True = traversable."""


def geodesic_distance_field(
    free: NDArray[np.bool_],
    sources: NDArray[np.bool_],
    cell_m: float = 1.0,
    *,
    max_distance: float | None = None,
) -> NDArray[np.float64]:
    """Geodesic distance from ``sources`` through ``free`` cells (Fast Marching).

    Args:
        free: (rows, cols) bool, True where motion is allowed.
        sources: (rows, cols) bool, True at the zero-distance cells. Sources on
            non-free cells are ignored.
        cell_m: Cell size; distances come out in the same unit.
        max_distance: Stop marching beyond this distance (scikit-fmm's narrow
            band); farther cells are ``inf``. None marches the whole grid.

    Returns:
        (rows, cols) float64 distances; ``inf`` on non-free and unreachable cells,
        and everywhere when no source lies on a free cell (a defined result).

    Raises:
        ShapeError: Arrays not 2-D bool of the same shape.
        ConfigError: ``cell_m`` or ``max_distance`` not positive and finite.
        MissingDependencyError: scikit-fmm is not installed.
    """
    free = _as_bool_grid("free", free)
    sources = _as_bool_grid("sources", sources)
    if sources.shape != free.shape:
        raise ShapeError("sources", f"shape {free.shape} (same as free)", sources.shape)
    if not (math.isfinite(cell_m) and cell_m > 0):
        raise ConfigError(f"cell_m must be finite and > 0, got {cell_m}")
    if max_distance is not None and not (math.isfinite(max_distance) and max_distance > 0):
        raise ConfigError(f"max_distance must be finite and > 0, got {max_distance}")
    out = np.full(free.shape, np.inf)
    src = sources & free
    if not src.any():
        return out
    if not (free & ~src).any():  # every free cell is a source: nothing to march
        out[src] = 0.0
        return out
    skfmm = require("skfmm", extra="planning", purpose="Geodesic distance fields (FMM)")
    phi = np.ma.MaskedArray(np.where(src, 0.0, 1.0), mask=~free)
    kwargs: dict[str, float] = {}
    if max_distance is not None:
        kwargs["narrow"] = float(max_distance)
    dist = skfmm.distance(phi, dx=float(cell_m), **kwargs)
    # Unreachable cells (and, with a narrow band, cells beyond it) come back masked.
    blocked = np.ma.getmaskarray(dist) | ~free
    out = np.where(blocked, np.inf, np.ma.getdata(dist)).astype(np.float64, copy=False)
    out[src] = 0.0
    return out


def ring_offsets(radius_cells: int) -> NDArray[np.int64]:
    """(K, 2) integer (drow, dcol) offsets with ``radius - 1 < |offset| <= radius`` (SemExp's ring)."""
    if radius_cells < 1:
        raise ConfigError(f"ring radius must be >= 1 cell, got {radius_cells}")
    off = np.arange(-radius_cells, radius_cells + 1)
    dr, dc = np.meshgrid(off, off, indexing="ij")
    r2 = dr**2 + dc**2
    keep = (r2 <= radius_cells**2) & (r2 > (radius_cells - 1) ** 2)
    return np.stack([dr[keep], dc[keep]], axis=1).astype(np.int64)


def action_toward(
    start_xy: NDArray[np.float64],
    start_yaw_rad: float,
    waypoint_xy: NDArray[np.float64],
    turn_threshold_rad: float,
) -> DiscreteAction:
    """MOVE_FORWARD when the waypoint lies within the threshold of the heading, else a turn.

    Yaw is counter-clockwise from +X, so a positive bearing error is a left turn.
    """
    delta = waypoint_xy - start_xy
    if float(np.hypot(delta[0], delta[1])) < 1e-9:
        return DiscreteAction.TURN_LEFT
    bearing = math.atan2(float(delta[1]), float(delta[0]))
    err = (bearing - start_yaw_rad + math.pi) % (2 * math.pi) - math.pi
    if abs(err) <= turn_threshold_rad:
        return DiscreteAction.MOVE_FORWARD
    return DiscreteAction.TURN_LEFT if err > 0 else DiscreteAction.TURN_RIGHT


@dataclass(frozen=True, slots=True)
class FMMPlannerConfig:
    """Settings of :class:`FMMPlanner` (SemExp's defaults at 5 cm cells)."""

    obstacle_dilation_cells: int = 3
    """Obstacles are dilated by a disk of this radius (SemExp: ``disk(3)``)."""
    step_cells: int = 5
    """Radius of the candidate ring around the agent (SemExp: 5 cells)."""
    goal_dilation_cells: int = 10
    """The target cell is dilated by a disk of this radius (SemExp: 10 cells)."""
    stop_cells: float = 5.0
    """STOP when the geodesic distance to the dilated goal is below this (SemExp: 5 cells)."""
    turn_angle_deg: float = 30.0
    """The agent's turn increment; it moves forward when within half of it of the waypoint."""
    clear_start_cells: int = 1
    """Cells within this radius of the start are freed before planning (SemExp frees 3x3)."""
    max_path_steps: int = 2000
    """Cap on the rolled-out path's waypoint count."""

    def __post_init__(self) -> None:
        if self.obstacle_dilation_cells < 0 or self.goal_dilation_cells < 0:
            raise ConfigError("FMMPlannerConfig: dilations must be >= 0")
        if self.step_cells < 1:
            raise ConfigError("FMMPlannerConfig.step_cells must be >= 1")
        if not (math.isfinite(self.stop_cells) and self.stop_cells >= 0):
            raise ConfigError("FMMPlannerConfig.stop_cells must be finite and >= 0")
        if not 0 < self.turn_angle_deg < 180:
            raise ConfigError("FMMPlannerConfig.turn_angle_deg must be in (0, 180)")
        if self.clear_start_cells < 0 or self.max_path_steps < 1:
            raise ConfigError("FMMPlannerConfig: clear_start_cells >= 0, max_path_steps >= 1")


class FMMPlanner:
    """SemExp's plain FMM local policy: argmin of the geodesic distance on a 5-cell ring.

    It ignores clearance beyond the fixed obstacle dilation, so it will squeeze
    through any gap the dilation leaves open; :class:`SafeFMMPlanner` is the
    paper's clearance-aware version (Eq. 6).
    """

    def __init__(self, config: FMMPlannerConfig | None = None) -> None:
        self.config = config if config is not None else FMMPlannerConfig()

    def plan(
        self,
        grid: NDArray[np.bool_],
        spec: GridSpec,
        start_xy: ArrayLike,
        start_yaw_rad: float,
        target_xy: ArrayLike,
        *,
        grid_kind: GridKind = "obstacles",
    ) -> PlanResult:
        """Plan one step from ``start_xy`` toward ``target_xy``.

        Args:
            grid: (rows, cols) bool on ``spec``: obstacles (True = blocked; unknown
                cells should be False) or, with ``grid_kind="traversable"``, True = free.
            spec: The grid's :class:`GridSpec`.
            start_xy: (2,) agent world (x, y) in metres.
            start_yaw_rad: Agent heading, counter-clockwise from +X.
            target_xy: (2,) target world (x, y) in metres.
            grid_kind: What ``grid`` holds.

        Returns:
            A :class:`PlanResult`; unreachable targets give a status, not an exception.

        Raises:
            ShapeError: ``grid`` is not a 2-D bool array of ``spec.shape``.
            DegenerateInputError: Non-finite ``start_xy``/``start_yaw_rad``/``target_xy``
                or a point outside the map.
        """
        t0 = time.perf_counter()
        cfg = self.config
        obstacles, start, _target, start_rc, target_rc = _check_inputs(
            grid, spec, start_xy, start_yaw_rad, target_xy, grid_kind
        )
        from scipy import ndimage

        if cfg.obstacle_dilation_cells > 0 and obstacles.any():
            blocked = ndimage.binary_dilation(
                obstacles, structure=disk_structure(cfg.obstacle_dilation_cells)
            )
        else:
            blocked = obstacles.copy()
        free = ~blocked
        if obstacles[start_rc[0], start_rc[1]]:
            return _failure(PlanStatus.START_OCCUPIED, start, start_yaw_rad, "start is an obstacle")
        _paint_disk(free, start_rc, cfg.clear_start_cells, value=True, keep=~obstacles)
        goal = _disk_cells(spec.shape, target_rc, cfg.goal_dilation_cells) & free
        if not goal.any():
            return _failure(
                PlanStatus.GOAL_OCCUPIED, start, start_yaw_rad, "no free cell near the target"
            )
        dist = geodesic_distance_field(free, goal, spec.cell_m)
        fmm_ms = (time.perf_counter() - t0) * 1e3
        ring = ring_offsets(cfg.step_cells)
        stop_m = cfg.stop_cells * spec.cell_m
        turn_thr = math.radians(cfg.turn_angle_deg) / 2.0

        def choose(rc: NDArray[np.int64]) -> NDArray[np.int64] | None:
            cand = rc[None, :] + ring
            inside = _inside(cand, spec.shape)
            cand = cand[inside]
            if cand.shape[0] == 0:
                return None
            d = dist[cand[:, 0], cand[:, 1]]
            k = int(np.argmin(d))
            if not math.isfinite(float(d[k])):
                return None
            return np.asarray(cand[k], dtype=np.int64)

        return _rollout(
            choose,
            dist,
            spec,
            start,
            start_rc,
            start_yaw_rad,
            stop_m,
            turn_thr,
            cfg.max_path_steps,
            fmm_ms,
            goal=goal,
        )


# ---------------------------------------------------------------------- shared helpers
def _as_bool_grid(name: str, value: object) -> NDArray[np.bool_]:
    if not isinstance(value, np.ndarray) or value.ndim != 2 or min(value.shape) == 0:
        raise ShapeError(
            name, "a non-empty (rows, cols) bool array", getattr(value, "shape", value)
        )
    if value.dtype != np.bool_:
        raise ShapeError(name, "dtype bool", value.dtype)
    return value


def _check_inputs(
    grid: object,
    spec: GridSpec,
    start_xy: ArrayLike,
    start_yaw_rad: float,
    target_xy: ArrayLike,
    grid_kind: str,
) -> tuple[
    NDArray[np.bool_],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.int64],
]:
    if not isinstance(spec, GridSpec):
        raise ShapeError("spec", "a GridSpec", type(spec).__name__)
    arr = _as_bool_grid("grid", grid)
    if arr.shape != spec.shape:
        raise ShapeError("grid", f"shape {spec.shape} (from spec)", arr.shape)
    if grid_kind == "obstacles":
        obstacles = arr
    elif grid_kind == "traversable":
        obstacles = ~arr
    else:
        raise ConfigError(f"grid_kind must be 'obstacles' or 'traversable', got {grid_kind!r}")
    start = as_array("start_xy", start_xy, (2,))
    target = as_array("target_xy", target_xy, (2,))
    as_finite_float("start_yaw_rad", start_yaw_rad)  # a number, finite
    start_rc = spec.world_to_cell(start)
    target_rc = spec.world_to_cell(target)
    x0, x1, y0, y1 = spec.bounds_xy_m
    for name, rc, xy in (("start_xy", start_rc, start), ("target_xy", target_rc, target)):
        if not bool(spec.contains(rc)):
            raise DegenerateInputError(
                f"{name}: ({xy[0]:.3f}, {xy[1]:.3f}) lies outside the map "
                f"x in [{x0:.3f}, {x1:.3f}), y in [{y0:.3f}, {y1:.3f})"
            )
    return obstacles, start, target, start_rc, target_rc


def _inside(cells: NDArray[np.int64], shape: tuple[int, int]) -> NDArray[np.bool_]:
    return np.asarray(
        (cells[:, 0] >= 0)
        & (cells[:, 0] < shape[0])
        & (cells[:, 1] >= 0)
        & (cells[:, 1] < shape[1])
    )


def _disk_cells(
    shape: tuple[int, int], rc: NDArray[np.int64], radius_cells: float
) -> NDArray[np.bool_]:
    out = np.zeros(shape, dtype=bool)
    _paint_disk(out, rc, radius_cells, value=True)
    return out


def _paint_disk(
    arr: NDArray[np.bool_],
    rc: NDArray[np.int64],
    radius_cells: float,
    *,
    value: bool,
    keep: NDArray[np.bool_] | None = None,
) -> None:
    """Set cells within ``radius_cells`` of ``rc`` to ``value`` (only where ``keep``)."""
    disk = disk_structure(radius_cells)
    n = disk.shape[0] // 2
    r, c = int(rc[0]), int(rc[1])
    r0, r1 = max(0, r - n), min(arr.shape[0], r + n + 1)
    c0, c1 = max(0, c - n), min(arr.shape[1], c + n + 1)
    sub = disk[r0 - (r - n) : r1 - (r - n), c0 - (c - n) : c1 - (c - n)]
    if keep is not None:
        sub = sub & keep[r0:r1, c0:c1]
    arr[r0:r1, c0:c1][sub] = value


def _failure(
    status: PlanStatus,
    start: NDArray[np.float64],
    start_yaw_rad: float,
    message: str,
    *,
    distance_field: NDArray[np.float64] | None = None,
    spec: GridSpec | None = None,
) -> PlanResult:
    return PlanResult(
        status=status,
        waypoint_xy=start.copy(),
        path_xy=start[None, :].copy(),
        cost_m=math.inf,
        action=DiscreteAction.TURN_LEFT,
        reached=False,
        distance_field=distance_field,
        spec=spec,
        message=message,
    )


def _rollout(
    choose: object,
    dist: NDArray[np.float64],
    spec: GridSpec,
    start: NDArray[np.float64],
    start_rc: NDArray[np.int64],
    start_yaw_rad: float,
    stop_m: float,
    turn_threshold_rad: float,
    max_steps: int,
    fmm_ms: float,
    *,
    no_candidate_status: PlanStatus = PlanStatus.NO_VALID_PATH,
    goal: NDArray[np.bool_] | None = None,
) -> PlanResult:
    """Shared tail of both planners: reached check, first waypoint, path roll-out.

    When the start lies outside the motion domain (its distance is inf), the
    reached check falls back to the Euclidean distance to the nearest ``goal`` cell.
    """
    from collections.abc import Callable

    pick: Callable[[NDArray[np.int64]], NDArray[np.int64] | None] = choose  # type: ignore[assignment]
    d_start = float(dist[start_rc[0], start_rc[1]])
    d_reach = d_start
    if not math.isfinite(d_start) and goal is not None and goal.any():
        g = np.argwhere(goal)
        d_reach = float(np.sqrt(((g - start_rc[None, :]) ** 2).sum(axis=1).min())) * spec.cell_m
    if d_reach <= stop_m:
        return PlanResult(
            status=PlanStatus.OK,
            waypoint_xy=start.copy(),
            path_xy=start[None, :].copy(),
            cost_m=d_reach,
            action=DiscreteAction.STOP,
            reached=True,
            distance_field=dist,
            spec=spec,
            message="reached",
            diagnostics={"fmm_ms": fmm_ms},
        )
    first = pick(start_rc)
    if first is None:
        return _failure(
            no_candidate_status,
            start,
            start_yaw_rad,
            "no candidate waypoint reaches the target",
            distance_field=dist,
            spec=spec,
        )
    path = [start_rc, first]
    seen = {(int(start_rc[0]), int(start_rc[1])), (int(first[0]), int(first[1]))}
    cur = first
    while len(path) <= max_steps and float(dist[cur[0], cur[1]]) > stop_m:
        nxt = pick(cur)
        if nxt is None or (int(nxt[0]), int(nxt[1])) in seen:
            break
        seen.add((int(nxt[0]), int(nxt[1])))
        path.append(nxt)
        cur = nxt
    path_rc = np.stack(path)
    path_xy = spec.cell_to_world(path_rc)
    path_xy[0] = start
    waypoint = spec.cell_to_world(first)
    cost = d_start
    if not math.isfinite(cost):
        cost = float(dist[first[0], first[1]]) + float(np.hypot(*(waypoint - start)))
    return PlanResult(
        status=PlanStatus.OK,
        waypoint_xy=waypoint,
        path_xy=path_xy,
        cost_m=cost,
        action=action_toward(start, start_yaw_rad, waypoint, turn_threshold_rad),
        reached=False,
        distance_field=dist,
        spec=spec,
        diagnostics={"fmm_ms": fmm_ms, "path_steps": float(len(path) - 1)},
    )
