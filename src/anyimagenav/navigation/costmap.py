"""The blocked-cell layer and the costmap the local planner sees.

Depth misses some obstacles (glass, thin legs, low clutter). After a collision
the cell in front of the body is marked blocked (nav2's collision layer);
:class:`Costmap` combines the occupancy map with those marks into the
obstacle grid the planner plans on and the free grid the last meter drives on,
and plans with the configured local planner.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from anyimagenav.mapping.grid import GridSpec
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.navigation.events import Event, EventKind
from anyimagenav.navigation.stuck import ForwardSample
from anyimagenav.planning.fmm import FMMPlanner
from anyimagenav.planning.result import PlanResult
from anyimagenav.planning.safe_fmm import SafeFMMPlanner

__all__ = ["BlockedCells", "Costmap", "disk_mask"]


def disk_mask(
    spec: GridSpec, centres_xy: list[tuple[float, float]], radius_m: float
) -> NDArray[np.bool_]:
    """(rows, cols) bool: cells whose centre lies within ``radius_m`` of any centre."""
    mask = np.zeros(spec.shape, bool)
    r = math.ceil(radius_m / spec.cell_m)
    for bx, by in centres_xy:
        rc = spec.world_to_cell(np.array([bx, by]))
        r0, r1 = max(rc[0] - r, 0), min(rc[0] + r + 1, spec.rows)
        c0, c1 = max(rc[1] - r, 0), min(rc[1] + r + 1, spec.cols)
        if r0 >= r1 or c0 >= c1:
            continue
        rr, cc = np.mgrid[r0:r1, c0:c1]
        cx = spec.origin_xy_m[0] + (cc + 0.5) * spec.cell_m
        cy = spec.origin_xy_m[1] + (rr + 0.5) * spec.cell_m
        mask[r0:r1, c0:c1] |= (cx - bx) ** 2 + (cy - by) ** 2 <= radius_m**2
    return mask


class BlockedCells:
    """Disks marked blocked in front of the body after collisions.

    Args:
        radius_m: Radius of each blocked disk (``StuckConfig.blocked_radius_m``).
        body_radius_m: The agent's body radius: the disk is centred this plus
            ``radius_m`` ahead of the camera.
        cell_m: Map cell size; a disk within ``radius_m + cell_m`` of where the
            body stands is forgotten (the body slid there, so it was wrong).

    Example:
        >>> cells = BlockedCells(0.1, body_radius_m=0.18, cell_m=0.05)
        >>> cells.add_collision(np.zeros(2), 0.0)
        (0.28, 0.0)
    """

    def __init__(self, radius_m: float, *, body_radius_m: float, cell_m: float) -> None:
        self.radius_m = float(radius_m)
        self.body_radius_m = float(body_radius_m)
        self.cell_m = float(cell_m)
        self.centres: list[tuple[float, float]] = []
        """Centres of the blocked disks, world frame (m)."""

    def __len__(self) -> int:
        return len(self.centres)

    def clear(self) -> bool:
        """Forget every mark (nav2's "clear costmap"); returns whether there were any."""
        had = bool(self.centres)
        self.centres = []
        return had

    def add_collision(
        self, xy: NDArray[np.float64], yaw_rad: float, *, backwards: bool = False
    ) -> tuple[float, float]:
        """Mark the disk the body ran into (behind it when ``backwards``); returns its centre."""
        sign = -1.0 if backwards else 1.0
        ahead = xy + sign * (self.body_radius_m + self.radius_m) * np.array(
            [math.cos(yaw_rad), math.sin(yaw_rad)]
        )
        centre = (float(ahead[0]), float(ahead[1]))
        self.centres.append(centre)
        return centre

    def mask(
        self, spec: GridSpec, radius_m: float, agent_xy: NDArray[np.float64] | None
    ) -> NDArray[np.bool_] | None:
        """Cells within ``radius_m`` of a mark (None without marks).

        Marks the body now stands on (within ``radius_m + cell_m`` of ``agent_xy``)
        are forgotten first.
        """
        if agent_xy is not None:
            px, py = float(agent_xy[0]), float(agent_xy[1])
            keep = self.radius_m + self.cell_m
            self.centres = [b for b in self.centres if math.hypot(b[0] - px, b[1] - py) > keep]
        if not self.centres:
            return None
        return disk_mask(spec, self.centres, radius_m)


class Costmap:
    """The occupancy map plus blocked cells, and planning on them.

    Args:
        occupancy: The agent's occupancy map.
        blocked: The blocked-cell layer.
        planner: The safe planner; its distance field scores the frontiers.
        local_planner: The planner that drives (the safe one, or the plain FMM
            planner for the ablation).
    """

    def __init__(
        self,
        occupancy: OccupancyMap,
        blocked: BlockedCells,
        planner: SafeFMMPlanner,
        local_planner: SafeFMMPlanner | FMMPlanner | None = None,
    ) -> None:
        self.occupancy = occupancy
        self.blocked = blocked
        self.planner = planner
        self.local_planner = planner if local_planner is None else local_planner
        self.agent_xy: NDArray[np.float64] | None = None
        """Where the body stands this step (set by :meth:`begin_step`)."""
        self.last_plan_status: str | None = None
        """Status of the last plan made since :meth:`begin_step` (None: none)."""

    def reset(self) -> None:
        """New episode (the occupancy map is reset by its owner)."""
        self.blocked.clear()
        self.agent_xy = None
        self.last_plan_status = None

    def begin_step(
        self,
        agent_xy: NDArray[np.float64],
        yaw_rad: float = 0.0,
        moved: ForwardSample | None = None,
        notes: list[Event] | None = None,
    ) -> None:
        """A new step with the body at ``agent_xy``; a collided forward move marks a blocked cell."""
        if moved is not None and moved.collided:
            bx, by = self.blocked.add_collision(agent_xy, yaw_rad, backwards=moved.commanded_m < 0)
            if notes is not None:
                notes.append(Event(EventKind.COLLISION, f"collision: blocked ({bx:.2f}, {by:.2f})"))
        self.agent_xy = agent_xy
        self.last_plan_status = None

    def free_grid(self) -> NDArray[np.bool_]:
        """Traversable cells (obstacles dilated by the body radius), minus blocked cells."""
        free: NDArray[np.bool_] = np.array(self.occupancy.traversable, dtype=bool)
        blocked = self.blocked.mask(
            self.occupancy.spec, self.blocked.body_radius_m + self.blocked.radius_m, self.agent_xy
        )
        if blocked is not None:
            free &= ~blocked
        return free

    def obstacle_grid(self) -> NDArray[np.bool_]:
        """Obstacles for the planner: the map's plus disks where the body collided."""
        obst: NDArray[np.bool_] = np.array(self.occupancy.obstacles, dtype=bool)
        blocked = self.blocked.mask(self.occupancy.spec, self.blocked.radius_m, self.agent_xy)
        if blocked is not None:
            obst |= blocked
        return obst

    def line_free(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        """Whether the straight segment a-b stays on free cells (the start cell may not)."""
        spec = self.occupancy.spec
        free = self.free_grid()
        n = max(2, math.ceil(float(np.hypot(*(b - a))) / (0.5 * spec.cell_m)) + 1)
        pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
        cells = spec.world_to_cell(pts)
        inside = spec.contains(cells)
        if not inside.all():
            return False
        ok = free[cells[:, 0], cells[:, 1]]
        # The start cell may lie in the inflated zone when the agent hugs a wall.
        return bool(ok[1:].all()) if n > 2 else bool(ok.all())

    def plan(
        self,
        xy: NDArray[np.float64],
        yaw_rad: float,
        target_xy: NDArray[np.float64],
        notes: list[Event],
    ) -> PlanResult | None:
        """Plan with the local planner (the map grows to hold both points).

        Returns:
            The planner's result, or None when it raised (noted in ``notes``).
        """
        try:
            self.occupancy.ensure_contains(np.stack([xy, target_xy]), 1.0)
            res = self.local_planner.plan(
                self.obstacle_grid(), self.occupancy.spec, xy, yaw_rad, target_xy
            )
        except Exception as exc:  # out-of-map or malformed target: treat as no path
            notes.append(Event(EventKind.PLANNER_ERROR, f"planner error: {exc!r}"))
            return None
        self.last_plan_status = res.status.value
        return res
