"""The paper's occlusion-aware, clearance-aware FMM local policy (Eq. 6).

Per call:

1. Clearance of every cell: the Euclidean distance transform (EDT) to the
   nearest obstacle cell. Cells are squares, so the distance from a cell
   centre to the *edge* of an obstacle cell is used: ``EDT_centres - cell_m/2``
   (a 7-cell gap, 0.35 m wide, then has 0.175 m clearance at its centre,
   which is below ``r_agent = 0.18``, as it should be).
2. Hard exclusion: cells with clearance below ``r_agent`` are removed from the
   motion domain and from the candidate set ("the agent cannot physically
   traverse a gap narrower than its own body").
3. The FMM geodesic distance ``d`` to the goal region (the target cell dilated
   by ``goal_radius_m``) through the remaining cells.
4. Candidates: cells on a ring of radius ``step_m`` around the agent (SemExp's
   5-cell ring at 5 cm), plus goal cells inside it. With ``require_progress``
   only candidates with ``d(c) < d(agent)`` compete, so the clearance bonus
   can never pull the agent backwards or make it oscillate (the paper leaves
   the candidate set open; without this, ``w_obs = 1 m`` outweighs the 0.25 m
   of progress a ring can offer).
5. Eq. 6: ``d~(c) = d(c) - w_obs * min(EDT(c), r_safe) / r_safe``; the argmin
   is the short-term waypoint, turned into a discrete action.

Speed: the EDT and the FMM run on a window around the start and the target
(``window_margin_m``), and the FMM first marches only a narrow band from the
goal (``narrow_band_factor``); both are widened to the full map only when no
path is found. The returned ``distance_field`` lives on ``PlanResult.spec``
(the window) and is ``inf`` beyond the band.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.planning.fmm import (
    GridKind,
    _check_inputs,
    _disk_cells,
    _failure,
    _inside,
    _paint_disk,
    _rollout,
    geodesic_distance_field,
    ring_offsets,
)
from anyimagenav.planning.result import PlanResult, PlanStatus

__all__ = [
    "SafeFMMPlanner",
    "SafeFMMPlannerConfig",
    "clearance_adjusted_cost",
    "clearance_m",
]


@dataclass(frozen=True, slots=True)
class SafeFMMPlannerConfig:
    """Settings of :class:`SafeFMMPlanner` (paper Eq. 6 and SemExp-compatible defaults)."""

    agent_radius_m: float = 0.18
    """Hard exclusion: cells closer than this to an obstacle are never waypoints (r_agent)."""
    safe_radius_m: float = 0.5
    """Clearance beyond this earns the full bonus (Eq. 6, r_safe)."""
    obstacle_weight: float = 1.0
    """w_obs in Eq. 6, in metres of geodesic distance."""
    step_m: float = 0.25
    """Radius of the candidate ring around the agent (SemExp: 5 cells of 5 cm)."""
    goal_radius_m: float = 0.5
    """The target is dilated by this into the goal region (SemExp: 10 cells)."""
    stop_distance_m: float = 0.25
    """``reached`` when the geodesic distance to the goal region is at most this (SemExp: 5 cells)."""
    turn_angle_deg: float = 30.0
    """The agent's turn increment; it moves forward when within half of it of the waypoint."""
    require_progress: bool = True
    """Only candidates closer (geodesically) to the goal than the agent compete in Eq. 6."""
    window_margin_m: float | None = 2.0
    """Plan on the start/target bounding box grown by this (None: always the full map)."""
    narrow_band_factor: float | None = 1.5
    """First try marching only ``factor * euclidean + step + 2 m`` from the goal (None: no limit)."""
    time_budget_s: float | None = None
    """Report TIMEOUT (with the result still filled in) when planning takes longer."""
    max_path_steps: int = 2000
    """Cap on the rolled-out path's waypoint count."""
    squeeze_m: float = 0.05
    """When no path keeps ``agent_radius_m`` of clearance (no valid path, or the start
    or goal region has none), plan once more with the hard exclusion ``squeeze_m``
    smaller (beyond the paper; 0: never). An obstacle grid overstates obstacles by up
    to a cell (a surface anywhere in a cell fills all of it, and clearance is taken to
    the cell's edge), so a doorway or gap the body fits through with a few
    centimetres to spare can look closed on it, and a robot that stands in such a
    place (it got there, so it fits) then has no path at all. The wider-clearance
    path is always preferred: the fallback runs only when there is none, and its
    result says so (``diagnostics["squeezed"]``). That plan's clearance bonus is
    capped at ``step_m`` (w_obs = min(obstacle_weight, step_m)), so one ring step of
    progress always outweighs it: with the full bonus the open floor in front of a
    narrow gap outscores the gap and the robot hovers there. Obstacle grids only (a
    traversable grid's inflation cannot be undone). Measured in a room split by a wall
    with one gap (``box_room``, clean depth, two starts): without it no gap narrower
    than 0.50 m is passed; with it 0.40 and 0.45 m are, 0.38 m is not."""

    def __post_init__(self) -> None:
        if not 0 < self.agent_radius_m < self.safe_radius_m:
            raise ConfigError("SafeFMMPlannerConfig: need 0 < agent_radius_m < safe_radius_m")
        for name in ("obstacle_weight", "goal_radius_m", "stop_distance_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"SafeFMMPlannerConfig.{name} must be finite and >= 0, got {v}")
        if not (math.isfinite(self.step_m) and self.step_m > 0):
            raise ConfigError("SafeFMMPlannerConfig.step_m must be finite and > 0")
        if not 0 < self.turn_angle_deg < 180:
            raise ConfigError("SafeFMMPlannerConfig.turn_angle_deg must be in (0, 180)")
        if self.window_margin_m is not None and not (
            math.isfinite(self.window_margin_m) and self.window_margin_m >= 0
        ):
            raise ConfigError("SafeFMMPlannerConfig.window_margin_m must be >= 0 or None")
        if self.narrow_band_factor is not None and not self.narrow_band_factor >= 1:
            raise ConfigError("SafeFMMPlannerConfig.narrow_band_factor must be >= 1 or None")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ConfigError("SafeFMMPlannerConfig.time_budget_s must be > 0 or None")
        if self.max_path_steps < 1:
            raise ConfigError("SafeFMMPlannerConfig.max_path_steps must be >= 1")
        if not (math.isfinite(self.squeeze_m) and 0 <= self.squeeze_m < self.agent_radius_m):
            raise ConfigError(
                "SafeFMMPlannerConfig.squeeze_m must be >= 0 and below agent_radius_m, "
                f"got {self.squeeze_m!r}"
            )


_SQUEEZABLE = frozenset(
    {PlanStatus.NO_VALID_PATH, PlanStatus.START_OCCUPIED, PlanStatus.GOAL_OCCUPIED}
)
"""The failures the ``squeeze_m`` fallback retries."""


def clearance_m(obstacles: NDArray[np.bool_], cell_m: float) -> NDArray[np.float64]:
    """Distance (metres) from each cell centre to the nearest obstacle cell's edge.

    Args:
        obstacles: (rows, cols) bool.
        cell_m: Cell size in metres.

    Returns:
        (rows, cols) float64: 0 on obstacle cells, ``EDT_centres * cell_m - cell_m / 2``
        elsewhere, ``inf`` everywhere when there is no obstacle.
    """
    if not obstacles.any():
        return np.full(obstacles.shape, np.inf)
    from scipy import ndimage

    edt = np.asarray(ndimage.distance_transform_edt(~obstacles), dtype=np.float64) * cell_m
    return np.where(obstacles, 0.0, edt - 0.5 * cell_m)


def clearance_adjusted_cost(
    d: NDArray[np.float64] | float,
    clearance: NDArray[np.float64] | float,
    obstacle_weight: float,
    safe_radius_m: float,
) -> NDArray[np.float64]:
    """Eq. 6: ``d~ = d - w_obs * min(EDT, r_safe) / r_safe`` (elementwise)."""
    c = np.minimum(np.asarray(clearance, dtype=np.float64), safe_radius_m) / safe_radius_m
    return np.asarray(np.asarray(d, dtype=np.float64) - obstacle_weight * c)


class SafeFMMPlanner:
    """Clearance-aware FMM local policy (paper Eq. 6); see the module docstring.

    Example:
        >>> planner = SafeFMMPlanner()
        >>> res = planner.plan(occ.obstacles, occ.spec, xy, yaw, frontier_xy)  # doctest: +SKIP
        >>> res.status, res.action                                              # doctest: +SKIP
    """

    def __init__(self, config: SafeFMMPlannerConfig | None = None) -> None:
        self.config = config if config is not None else SafeFMMPlannerConfig()

    # ------------------------------------------------------------------ helpers
    def _clearance(
        self, obstacles: NDArray[np.bool_], cell_m: float, grid_kind: GridKind
    ) -> NDArray[np.float64]:
        clear = clearance_m(obstacles, cell_m)
        if grid_kind == "traversable":
            # The traversable grid is already inflated by r_agent: add it back.
            clear = np.where(obstacles, 0.0, clear + self.config.agent_radius_m)
        return clear

    def distance_from(
        self,
        grid: NDArray[np.bool_],
        spec: GridSpec,
        xy: ArrayLike,
        *,
        grid_kind: GridKind = "obstacles",
        max_distance_m: float | None = None,
        region: NDArray[np.bool_] | None = None,
        region_margin_m: float = 1.0,
        downsample: int = 1,
    ) -> NDArray[np.float64]:
        """Geodesic distance (metres) from ``xy`` to every cell through non-excluded cells.

        This is the frontier scorer's ``D``: the same domain the planner moves in.
        The start's own exclusion disk (radius ``agent_radius_m``) is opened so an
        agent standing close to a wall still gets finite distances.

        Args:
            grid: (rows, cols) bool obstacles (or traversable, see ``grid_kind``).
            spec: Grid of ``grid``.
            xy: (2,) world (x, y) of the source (the agent).
            grid_kind: What ``grid`` holds.
            max_distance_m: Stop marching beyond this (cells farther are ``inf``).
            region: (rows, cols) bool; if given, march only inside the bounding box
                of ``region`` and the source grown by ``region_margin_m`` (cells
                outside are ``inf``). Pass the explored area: frontier waypoints lie
                in it, and the box is much smaller than the map early on.
            region_margin_m: Margin around ``region``'s bounding box.
            downsample: March on cells ``downsample`` times larger (a coarse cell is
                free if any of its cells is; the hard-exclusion band is >= 3 cells
                wide at the defaults, so no wall is bridged at 2). Distances are
                then accurate to about ``downsample * cell_m``; ~4x faster at 2.

        Returns:
            (rows, cols) float64 metres, ``inf`` where unreachable (or outside the box).
        """
        obstacles, _start, _, start_rc, _ = _check_inputs(grid, spec, xy, 0.0, xy, grid_kind)
        cfg = self.config
        r0, r1, c0, c1 = 0, spec.rows, 0, spec.cols
        if region is not None:
            if not isinstance(region, np.ndarray) or region.shape != spec.shape:
                raise ShapeError(
                    "region",
                    f"a bool array of shape {spec.shape}",
                    getattr(region, "shape", region),
                )
            if not (math.isfinite(region_margin_m) and region_margin_m >= 0):
                raise ConfigError(f"region_margin_m must be finite and >= 0, got {region_margin_m}")
            rows = np.flatnonzero(region.any(axis=1))
            cols = np.flatnonzero(region.any(axis=0))
            pad = math.ceil((region_margin_m + cfg.agent_radius_m) / spec.cell_m) + 1
            lo_r = min(int(start_rc[0]), int(rows[0]) if rows.size else int(start_rc[0]))
            hi_r = max(int(start_rc[0]), int(rows[-1]) if rows.size else int(start_rc[0]))
            lo_c = min(int(start_rc[1]), int(cols[0]) if cols.size else int(start_rc[1]))
            hi_c = max(int(start_rc[1]), int(cols[-1]) if cols.size else int(start_rc[1]))
            r0, r1 = max(0, lo_r - pad), min(spec.rows, hi_r + pad + 1)
            c0, c1 = max(0, lo_c - pad), min(spec.cols, hi_c + pad + 1)
        obst = obstacles[r0:r1, c0:c1]
        s_rc = start_rc - np.array([r0, c0])
        safe = (self._clearance(obst, spec.cell_m, grid_kind) >= cfg.agent_radius_m) & ~obst
        _paint_disk(safe, s_rc, cfg.agent_radius_m / spec.cell_m, value=True, keep=~obst)
        if isinstance(downsample, bool) or not isinstance(downsample, numbers.Integral):
            raise ConfigError(f"downsample must be a whole number >= 1, got {downsample!r}")
        if downsample < 1:
            raise ConfigError(f"downsample must be >= 1, got {downsample}")
        if downsample == 1:
            src = np.zeros(obst.shape, dtype=bool)
            src[s_rc[0], s_rc[1]] = True
            sub = geodesic_distance_field(safe, src, spec.cell_m, max_distance=max_distance_m)
        else:
            f = downsample
            h, w = obst.shape
            hp, wp = -(-h // f) * f, -(-w // f) * f
            padded = np.zeros((hp, wp), dtype=bool)
            padded[:h, :w] = safe
            coarse = np.asarray(padded.reshape(hp // f, f, wp // f, f).any(axis=(1, 3)))
            src = np.zeros(coarse.shape, dtype=bool)
            src[s_rc[0] // f, s_rc[1] // f] = True
            dc = geodesic_distance_field(coarse, src, spec.cell_m * f, max_distance=max_distance_m)
            sub = np.repeat(np.repeat(dc, f, axis=0), f, axis=1)[:h, :w]
            sub = np.where(safe, sub, np.inf)
        if (r0, r1, c0, c1) == (0, spec.rows, 0, spec.cols):
            return sub
        out = np.full(spec.shape, np.inf)
        out[r0:r1, c0:c1] = sub
        return out

    def plan(
        self,
        grid: NDArray[np.bool_],
        spec: GridSpec,
        start_xy: ArrayLike,
        start_yaw_rad: float,
        target_xy: ArrayLike,
        *,
        grid_kind: GridKind = "obstacles",
        geodesic_hint_m: float | None = None,
    ) -> PlanResult:
        """Plan one step from ``start_xy`` toward ``target_xy`` (Eq. 6).

        Args:
            grid: (rows, cols) bool on ``spec``: obstacles (True = blocked; unknown
                cells False, e.g. ``OccupancyMap.obstacles``) or, with
                ``grid_kind="traversable"``, True = free (already inflated by r_agent).
            spec: The grid's :class:`GridSpec`.
            start_xy: (2,) agent world (x, y) in metres.
            start_yaw_rad: Agent heading, counter-clockwise from +X.
            target_xy: (2,) target world (x, y) in metres.
            grid_kind: What ``grid`` holds.
            geodesic_hint_m: An estimate of the start-target geodesic distance, e.g.
                the frontier's ``distance_m`` from :meth:`distance_from`. Every path
                no longer than ``L = hint + max(1 m, 10 %)`` lies in the ellipse
                ``|c - start| + |c - target| <= L``, so the first attempt marches
                only there (typically 5-10x fewer cells); a failed attempt is
                retried on the full map. Non-finite hints are ignored.

        Returns:
            A :class:`PlanResult`; never None, never an exception for an unreachable target.

        Raises:
            ShapeError: ``grid`` is not a 2-D bool array of ``spec.shape``.
            DegenerateInputError: Non-finite ``start_xy``/``start_yaw_rad``/``target_xy``,
                or either point outside the map.
        """
        t0 = time.perf_counter()
        cfg = self.config
        obstacles, start, _target, start_rc, target_rc = _check_inputs(
            grid, spec, start_xy, start_yaw_rad, target_xy, grid_kind
        )
        if obstacles[start_rc[0], start_rc[1]]:
            return _failure(PlanStatus.START_OCCUPIED, start, start_yaw_rad, "start is an obstacle")
        hint = None
        if geodesic_hint_m is not None and math.isfinite(geodesic_hint_m) and geodesic_hint_m >= 0:
            hint = float(geodesic_hint_m)
        result = self._plan_window(
            obstacles,
            spec,
            start,
            start_yaw_rad,
            start_rc,
            target_rc,
            grid_kind,
            t0,
            full=False,
            hint=hint,
        )
        limited = result.diagnostics.get("windowed") or result.diagnostics.get("narrow_band")
        if result.status in (PlanStatus.NO_VALID_PATH, PlanStatus.START_OCCUPIED) and limited:
            result = self._plan_window(
                obstacles, spec, start, start_yaw_rad, start_rc, target_rc, grid_kind, t0, full=True
            )
        if cfg.squeeze_m > 0 and grid_kind == "obstacles" and result.status in _SQUEEZABLE:
            tight = SafeFMMPlanner(
                dataclasses.replace(
                    cfg,
                    agent_radius_m=cfg.agent_radius_m - cfg.squeeze_m,
                    squeeze_m=0.0,
                    obstacle_weight=min(cfg.obstacle_weight, cfg.step_m),
                )
            )
            squeezed = tight._plan_window(
                obstacles, spec, start, start_yaw_rad, start_rc, target_rc, grid_kind, t0, full=True
            )
            if squeezed.ok:
                result = dataclasses.replace(
                    squeezed,
                    diagnostics={**squeezed.diagnostics, "squeezed": 1.0},
                    message=(
                        f"{result.status.value} with {cfg.agent_radius_m:g} m clearance; "
                        f"planned with {tight.config.agent_radius_m:g} m"
                    ),
                )
        elapsed = time.perf_counter() - t0
        diag = dict(result.diagnostics)
        diag["plan_ms"] = elapsed * 1e3
        result = dataclasses.replace(result, diagnostics=diag)
        if cfg.time_budget_s is not None and elapsed > cfg.time_budget_s:
            result = dataclasses.replace(
                result,
                status=PlanStatus.TIMEOUT,
                message=f"planning took {elapsed * 1e3:.1f} ms > budget "
                f"{cfg.time_budget_s * 1e3:.1f} ms ({result.status.value})",
            )
        return result

    def _plan_window(
        self,
        obstacles: NDArray[np.bool_],
        spec: GridSpec,
        start: NDArray[np.float64],
        start_yaw_rad: float,
        start_rc: NDArray[np.int64],
        target_rc: NDArray[np.int64],
        grid_kind: GridKind,
        t0: float,
        *,
        full: bool,
        hint: float | None = None,
    ) -> PlanResult:
        cfg = self.config
        cell = spec.cell_m
        windowed = False
        r0, r1, c0, c1 = 0, spec.rows, 0, spec.cols
        ellipse_len = None
        if not full and hint is not None:
            # Focal distance from the goal region's edge: the path ends there.
            foc = float(np.hypot(*(start_rc - target_rc))) * cell
            ellipse_len = max(hint, foc) + max(1.0, 0.1 * hint) + cfg.goal_radius_m
            a = ellipse_len / 2.0
            pad = math.ceil((a - foc / 2.0 + cfg.safe_radius_m) / cell) + 1
            half_b = math.ceil(math.sqrt(max(a * a - foc * foc / 4.0, 0.0)) / cell)
            pad = max(pad, half_b + math.ceil(cfg.safe_radius_m / cell) + 1)
            r0 = max(0, int(min(start_rc[0], target_rc[0])) - pad)
            r1 = min(spec.rows, int(max(start_rc[0], target_rc[0])) + pad + 1)
            c0 = max(0, int(min(start_rc[1], target_rc[1])) - pad)
            c1 = min(spec.cols, int(max(start_rc[1], target_rc[1])) + pad + 1)
            windowed = (r1 - r0, c1 - c0) != spec.shape
        elif not full and cfg.window_margin_m is not None:
            pad = (
                math.ceil((cfg.window_margin_m + cfg.safe_radius_m + cfg.goal_radius_m) / cell) + 1
            )
            r0 = max(0, int(min(start_rc[0], target_rc[0])) - pad)
            r1 = min(spec.rows, int(max(start_rc[0], target_rc[0])) + pad + 1)
            c0 = max(0, int(min(start_rc[1], target_rc[1])) - pad)
            c1 = min(spec.cols, int(max(start_rc[1], target_rc[1])) + pad + 1)
            windowed = (r1 - r0, c1 - c0) != spec.shape
        wspec = spec.grown(-r0, -(spec.rows - r1), -c0, -(spec.cols - c1))
        obst = obstacles[r0:r1, c0:c1]
        s_rc = start_rc - np.array([r0, c0])
        g_rc = target_rc - np.array([r0, c0])

        clear = self._clearance(obst, cell, grid_kind)
        safe = (clear >= cfg.agent_radius_m) & ~obst
        if ellipse_len is not None:
            rr = np.arange(wspec.rows)[:, None]
            cc = np.arange(wspec.cols)[None, :]
            d_s = np.hypot(rr - s_rc[0], cc - s_rc[1])
            d_g = np.hypot(rr - g_rc[0], cc - g_rc[1])
            safe &= (d_s + d_g) * cell <= ellipse_len
        goal = _disk_cells(wspec.shape, g_rc, cfg.goal_radius_m / cell) & safe
        if not goal.any():
            return _failure(
                PlanStatus.GOAL_OCCUPIED,
                start,
                start_yaw_rad,
                f"no cell within {cfg.goal_radius_m} m of the target has "
                f"{cfg.agent_radius_m} m clearance",
            )
        narrow = None
        if ellipse_len is not None:
            narrow = ellipse_len
        elif not full and cfg.narrow_band_factor is not None:
            # March only as far as a path to the start plausibly needs; the
            # full retry in plan() covers longer detours.
            euclid = float(np.hypot(*(s_rc - g_rc))) * cell
            narrow = cfg.narrow_band_factor * euclid + cfg.step_m + 2.0
        dist = geodesic_distance_field(safe, goal, cell, max_distance=narrow)
        fmm_ms = (time.perf_counter() - t0) * 1e3
        bonus = cfg.obstacle_weight * np.minimum(clear, cfg.safe_radius_m) / cfg.safe_radius_m
        cost = dist - bonus  # Eq. 6 on every cell; inf stays inf
        step_cells = max(1, round(cfg.step_m / cell))
        ring = ring_offsets(step_cells)
        inner = _disk_offsets(step_cells)
        shape = wspec.shape

        def choose(rc: NDArray[np.int64]) -> NDArray[np.int64] | None:
            cand = rc[None, :] + ring
            near = rc[None, :] + inner
            near = near[_inside(near, shape)]
            near = near[goal[near[:, 0], near[:, 1]]]  # goal cells inside the ring
            cand = np.concatenate([cand[_inside(cand, shape)], near])
            if cand.shape[0] == 0:
                return None
            d = dist[cand[:, 0], cand[:, 1]]
            ok = np.isfinite(d)  # hard exclusion: excluded cells have d = inf
            if not ok.any():
                return None
            cand, d = cand[ok], d[ok]
            if cfg.require_progress:
                here = float(dist[rc[0], rc[1]])
                if math.isfinite(here):
                    prog = d < here - 1e-9
                    if prog.any():
                        cand, d = cand[prog], d[prog]
            c = cost[cand[:, 0], cand[:, 1]]
            return np.asarray(cand[int(np.argmin(c))], dtype=np.int64)

        no_cand = (
            PlanStatus.START_OCCUPIED
            if clear[s_rc[0], s_rc[1]] < cfg.agent_radius_m
            else PlanStatus.NO_VALID_PATH
        )
        result = _rollout(
            choose,
            dist,
            wspec,
            start,
            s_rc,
            start_yaw_rad,
            cfg.stop_distance_m,
            math.radians(cfg.turn_angle_deg) / 2.0,
            cfg.max_path_steps,
            fmm_ms,
            no_candidate_status=no_cand,
            goal=goal,
        )
        diag = dict(result.diagnostics)
        diag["windowed"] = float(windowed)
        diag["narrow_band"] = float(narrow is not None)
        diag["ellipse"] = float(ellipse_len is not None)
        diag["domain_cells"] = float(safe.sum())
        diag["window_cells"] = float(wspec.rows * wspec.cols)
        return dataclasses.replace(result, diagnostics=diag)


def _disk_offsets(radius_cells: int) -> NDArray[np.int64]:
    off = np.arange(-radius_cells, radius_cells + 1)
    dr, dc = np.meshgrid(off, off, indexing="ij")
    keep = dr**2 + dc**2 <= radius_cells**2
    return np.stack([dr[keep], dc[keep]], axis=1).astype(np.int64)
