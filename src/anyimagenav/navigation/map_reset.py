"""Map reset: rebuild the occupancy map when it cuts the robot off from its own path.

Under drifting odometry a wall seen again from a drifted pose is mapped beside
where it was, and over a doorway the robot drove through; with depth noise,
specks pile up the same way. The map then holds the robot in a pocket of free
space although it came in from outside, no frontier is reachable, and the agent
would stop with "nothing to explore" with most of its step budget left.

:class:`MapReset` keeps the places the robot has driven through. When no
frontier is left and at least ``cut_off_share`` of those places (farther than
``min_distance_m``) cannot be reached on the current free grid, the map is
contradicted by the robot's own motion: it forgets the map beyond
``keep_radius_m`` (ROS move_base's "aggressive reset" recovery,
:meth:`~anyimagenav.mapping.OccupancyMap.forget_outside`) and exploration
starts again from the frames that follow, which are consistent with the
current pose. At most ``max_resets`` per episode.

A map that agrees with the path (exact odometry and depth) never triggers it:
the robot can always drive back to where it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.navigation._checks import check_count, check_positive
from anyimagenav.navigation.costmap import Costmap
from anyimagenav.navigation.events import Event, EventKind
from anyimagenav.navigation.target import nearest_true

__all__ = ["MapReset", "MapResetConfig"]


@dataclass(frozen=True, slots=True)
class MapResetConfig:
    """When and how much of the map :class:`MapReset` forgets."""

    max_resets: int = 2
    """Resets per episode; 0 disables them."""
    cut_off_share: float = 0.3
    """Reset when at least this share of the places the robot has driven through
    (those farther than ``min_distance_m``) is unreachable on the free grid."""
    keep_radius_m: float = 1.0
    """The map within this distance of the robot is kept (what it sees now)."""
    path_spacing_m: float = 0.25
    """A place is remembered when it lies this far from the last one."""
    min_distance_m: float = 1.0
    """Places nearer the robot than this do not count (its own surroundings)."""
    snap_radius_m: float = 0.3
    """When the robot's own cell is not free (it hugs a wall), the reachable region
    starts at the nearest free cell within this distance."""

    def __post_init__(self) -> None:
        check_count("MapResetConfig", "max_resets", self.max_resets, minimum=0)
        if not 0.0 < self.cut_off_share <= 1.0:
            raise ConfigError(
                f"MapResetConfig.cut_off_share must be in (0, 1], got {self.cut_off_share!r}"
            )
        for name in ("keep_radius_m", "path_spacing_m", "min_distance_m", "snap_radius_m"):
            check_positive(
                "MapResetConfig", name, getattr(self, name), zero_ok=name != "path_spacing_m"
            )


class MapReset:
    """Remembers the robot's path and resets the map when the map cuts it off.

    Args:
        config: Thresholds and the per-episode limit.

    Example:
        >>> reset = MapReset(MapResetConfig())
        >>> reset.note_position(np.zeros(2)); reset.note_position(np.array([0.1, 0.0]))
        >>> len(reset.path)
        1
    """

    def __init__(self, config: MapResetConfig | None = None) -> None:
        self.config = config if config is not None else MapResetConfig()
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.resets = 0
        """Map resets made in this episode."""
        self.path: list[tuple[float, float]] = []
        """Places driven through since the episode (or the last reset) began, world (x, y)."""

    def note_position(self, xy: NDArray[np.float64]) -> None:
        """Remember where the robot stands (kept when ``path_spacing_m`` from the last place)."""
        p = (float(xy[0]), float(xy[1]))
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return
        if not self.path or math.dist(self.path[-1], p) >= self.config.path_spacing_m:
            self.path.append(p)

    def cut_off_share(
        self, free: NDArray[np.bool_], occupancy: OccupancyMap, xy: NDArray[np.float64]
    ) -> float:
        """Share of the remembered places (beyond ``min_distance_m``) that ``free`` does not
        connect to the robot at ``xy`` (0 when there are none; 1 when the robot stands on
        no free cell and none is within ``snap_radius_m``).

        Args:
            free: (rows, cols) bool, the cells the planner may use (``Costmap.free_grid``).
            occupancy: The map whose grid ``free`` is on.
            xy: (2,) where the robot stands.
        """
        cfg = self.config
        far = [p for p in self.path if math.dist(p, (xy[0], xy[1])) >= cfg.min_distance_m]
        if not far or not occupancy.has_grid:
            return 0.0
        spec = occupancy.spec
        from scipy import ndimage

        start = nearest_true(free, spec, np.asarray(xy, dtype=np.float64), cfg.snap_radius_m)
        if start is None:
            return 1.0
        labels, _ = ndimage.label(free)
        rc = spec.world_to_cell(start)
        label = labels[rc[0], rc[1]]
        cells = spec.world_to_cell(np.asarray(far, dtype=np.float64))
        inside = spec.contains(cells)
        reached = np.zeros(len(far), dtype=bool)
        reached[inside] = labels[cells[inside, 0], cells[inside, 1]] == label
        return float(1.0 - reached.mean())

    def maybe_reset(self, costmap: Costmap, xy: NDArray[np.float64], notes: list[Event]) -> bool:
        """Reset the map if it cuts the robot off from its path (call when no frontier is left).

        Returns:
            Whether the map was reset (then exploration can start again).
        """
        cfg = self.config
        if self.resets >= cfg.max_resets:
            return False
        occupancy = costmap.occupancy
        share = self.cut_off_share(costmap.free_grid(), occupancy, xy)
        if share < cfg.cut_off_share:
            return False
        occupancy.forget_outside(xy, cfg.keep_radius_m)
        costmap.blocked.clear()
        self.resets += 1
        notes.append(
            Event(
                EventKind.MAP_RESET,
                f"map reset {self.resets}/{cfg.max_resets}: {share:.0%} of the path driven "
                f"({len(self.path)} places) unreachable on the map; kept {cfg.keep_radius_m:g} m "
                "around the robot",
            )
        )
        self.path = [(float(xy[0]), float(xy[1]))]
        return True
