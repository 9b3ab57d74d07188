"""Frontier extraction: where explored free space meets unexplored traversable space.

A *frontier cell* is explored and traversable and has an 8-neighbour that is
unexplored and traversable (unknown cells are optimistic, as in
:class:`~anyimagenav.mapping.OccupancyMap`). Frontier cells are grouped into
8-connected segments; segments shorter than ``min_size_m`` are dropped (sensor
speckle). Each kept segment gets

- a waypoint: the segment cell nearest its centroid (among the reachable
  ones when a distance field is given), so it is on the traversable, explored
  side and, with a field, reachable;
- ``E``, the information gain of Eq. 5: the unexplored fraction of the cells
  within ``info_radius_m`` of the waypoint;
- ``S``, the relevance of Eq. 5: the max (or mean) of the relevance map ``G``
  within ``relevance_radius_m`` of the waypoint;
- the geodesic distance ``D`` at the waypoint when a distance field is given.

No frontier is a normal result: an empty list.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.mapping.occupancy import disk_mask

__all__ = [
    "Frontier",
    "FrontierConfig",
    "extract_frontiers",
    "frontier_cells",
    "heading_deviation_deg",
]


@dataclass(frozen=True, slots=True)
class FrontierConfig:
    """Settings of :func:`extract_frontiers`."""

    min_size_m: float = 0.5
    """Segments with fewer than ``min_size_m / cell_m`` cells are dropped (10 at 5 cm:
    the 8 cells around a one-cell hole in the explored area are speckle)."""
    info_radius_m: float = 1.0
    """Radius of the disk over which ``E`` (unexplored ratio) is measured."""
    relevance_radius_m: float = 0.25
    """Radius of the disk over which ``S`` is read from the relevance map."""
    relevance_stat: Literal["max", "mean"] = "max"
    """How ``S`` summarises ``G`` in that disk (VLFM reads the max near the frontier)."""

    def __post_init__(self) -> None:
        for name in ("min_size_m", "info_radius_m", "relevance_radius_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"FrontierConfig.{name} must be finite and >= 0, got {v}")
        if self.relevance_stat not in ("max", "mean"):
            raise ConfigError(f"FrontierConfig.relevance_stat: unknown {self.relevance_stat!r}")


@dataclass(frozen=True, slots=True, eq=False)
class Frontier:
    """One frontier segment and its Eq. 5 inputs."""

    waypoint_xy: NDArray[np.float64]
    """(2,) world (x, y) of the waypoint (a frontier cell centre)."""
    waypoint_rc: tuple[int, int]
    """(row, col) of the waypoint cell."""
    cells_rc: NDArray[np.int64]
    """(K, 2) the segment's cells."""
    centroid_xy: NDArray[np.float64]
    """(2,) world (x, y) of the segment's centroid."""
    info_gain: float
    """``E``: unexplored fraction within ``info_radius_m`` of the waypoint, in [0, 1]."""
    relevance: float
    """``S``: relevance of ``G`` near the waypoint (0 without a relevance map)."""
    distance_m: float
    """Geodesic distance from the agent to the waypoint (``inf`` unreachable, ``nan`` unknown)."""

    @property
    def size_cells(self) -> int:
        """Number of cells in the segment."""
        return int(self.cells_rc.shape[0])

    @property
    def reachable(self) -> bool:
        """False only when a distance field said the waypoint is unreachable."""
        return not math.isinf(self.distance_m)


def _check_grid(name: str, value: object, shape: tuple[int, int] | None) -> NDArray[np.bool_]:
    if not isinstance(value, np.ndarray) or value.ndim != 2 or value.dtype != np.bool_:
        raise ShapeError(name, "a (rows, cols) bool array", getattr(value, "shape", value))
    if shape is not None and value.shape != shape:
        raise ShapeError(name, f"shape {shape}", value.shape)
    return value


def frontier_cells(
    explored: NDArray[np.bool_], traversable: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """(rows, cols) bool: explored traversable cells 8-adjacent to unexplored traversable ones."""
    explored = _check_grid("explored", explored, None)
    traversable = _check_grid("traversable", traversable, explored.shape)
    from scipy import ndimage

    open_unknown = ~explored & traversable
    near_unknown = ndimage.binary_dilation(open_unknown, structure=np.ones((3, 3), bool))
    return np.asarray(explored & traversable & near_unknown)


def extract_frontiers(
    explored: NDArray[np.bool_],
    traversable: NDArray[np.bool_],
    spec: GridSpec,
    *,
    relevance: NDArray[np.floating] | None = None,
    distance_field: NDArray[np.floating] | None = None,
    config: FrontierConfig | None = None,
) -> list[Frontier]:
    """Frontier segments with waypoints, ``E``, ``S`` and ``D`` (module docstring).

    Args:
        explored: (rows, cols) bool explored area.
        traversable: (rows, cols) bool traversable grid (unknown = traversable).
        spec: Grid of all arrays.
        relevance: (rows, cols) relevance map ``G`` (e.g. ``RelevanceMap.value``).
        distance_field: (rows, cols) geodesic metres from the agent (inf =
            unreachable), e.g. ``SafeFMMPlanner.distance_from``.
        config: Settings.

    Returns:
        Frontiers in a deterministic order (by segment label); possibly empty.

    Raises:
        ShapeError: An array does not match ``spec.shape`` or is not the right dtype.
    """
    cfg = config if config is not None else FrontierConfig()
    explored = _check_grid("explored", explored, spec.shape)
    traversable = _check_grid("traversable", traversable, spec.shape)
    rel = None
    if relevance is not None:
        rel = as_array("relevance", relevance, spec.shape)
    dist = None
    if distance_field is not None:
        dist = as_array("distance_field", distance_field, spec.shape, finite=False)
        if np.isnan(dist).any():
            raise ShapeError("distance_field", "no NaN (inf marks unreachable cells)", "NaN")
    from scipy import ndimage

    # Frontier cells are explored: work on the explored area's bounding box (+1 cell).
    rows_any = np.flatnonzero(explored.any(axis=1))
    if rows_any.size == 0:
        return []
    cols_any = np.flatnonzero(explored.any(axis=0))
    r0, r1 = max(0, int(rows_any[0]) - 1), min(spec.rows, int(rows_any[-1]) + 2)
    c0, c1 = max(0, int(cols_any[0]) - 1), min(spec.cols, int(cols_any[-1]) + 2)
    # The +1 ring is unexplored, so the crop's frontier cells are exactly the map's.
    fr = frontier_cells(explored[r0:r1, c0:c1], traversable[r0:r1, c0:c1])
    if not fr.any():
        return []
    labels, n = ndimage.label(fr, structure=np.ones((3, 3), bool))
    min_cells = max(1, math.ceil(cfg.min_size_m / spec.cell_m - 1e-9))
    rows, cols = np.nonzero(labels)
    labels_rc = labels[rows, cols]
    rows, cols = rows + r0, cols + c0
    lab = labels_rc
    order = np.argsort(lab, kind="stable")
    rows, cols, lab = rows[order], cols[order], lab[order]
    bounds = np.searchsorted(lab, np.arange(1, n + 2))
    out: list[Frontier] = []
    for k in range(n):
        a, b = bounds[k], bounds[k + 1]
        if b - a < min_cells:
            continue
        rc = np.stack([rows[a:b], cols[a:b]], axis=1).astype(np.int64)
        centroid_rc = rc.mean(axis=0)
        pick = rc
        if dist is not None:
            finite = np.isfinite(dist[rc[:, 0], rc[:, 1]])
            if finite.any():
                pick = rc[finite]
        j = int(np.argmin(((pick - centroid_rc) ** 2).sum(axis=1)))
        w_rc = pick[j]
        w_xy = spec.cell_to_world(w_rc)
        out.append(
            Frontier(
                waypoint_xy=w_xy,
                waypoint_rc=(int(w_rc[0]), int(w_rc[1])),
                cells_rc=rc,
                centroid_xy=spec.cell_to_world(centroid_rc),
                info_gain=_disk_stat(~explored, spec, w_xy, cfg.info_radius_m, "mean"),
                relevance=0.0
                if rel is None
                else _disk_stat(rel, spec, w_xy, cfg.relevance_radius_m, cfg.relevance_stat),
                distance_m=math.nan if dist is None else float(dist[w_rc[0], w_rc[1]]),
            )
        )
    return out


def _disk_stat(
    arr: NDArray[np.generic], spec: GridSpec, xy: NDArray[np.float64], radius_m: float, stat: str
) -> float:
    win = disk_mask(spec, xy, max(radius_m, 1e-9))
    if win is None:
        return 0.0
    (r0, r1, c0, c1), m = win
    vals = np.asarray(arr[r0:r1, c0:c1], dtype=np.float64)[m]
    if vals.size == 0:
        return 0.0
    return float(vals.max() if stat == "max" else vals.mean())


def heading_deviation_deg(
    agent_xy: ArrayLike, agent_yaw_rad: float, points_xy: ArrayLike | Sequence[Frontier]
) -> NDArray[np.float64]:
    """Absolute angle A in [0, 180] degrees between the heading and each point's bearing (Eq. 5).

    Args:
        agent_xy: (2,) agent world (x, y).
        agent_yaw_rad: Heading, counter-clockwise from +X.
        points_xy: (N, 2) points, or frontiers (their waypoints are used).

    Returns:
        (N,) degrees; a point on the agent itself has deviation 0.
    """
    a = as_array("agent_xy", agent_xy, (2,))
    if not math.isfinite(agent_yaw_rad):
        raise ShapeError("agent_yaw_rad", "a finite angle", agent_yaw_rad)
    if isinstance(points_xy, Sequence) and len(points_xy) and isinstance(points_xy[0], Frontier):
        pts = np.stack([f.waypoint_xy for f in points_xy])  # type: ignore[union-attr]
    elif isinstance(points_xy, Sequence) and len(points_xy) == 0:
        return np.zeros(0)
    else:
        pts = as_array("points_xy", points_xy, (None, 2))
    d = pts - a
    bearing = np.arctan2(d[:, 1], d[:, 0])
    err = (bearing - agent_yaw_rad + math.pi) % (2 * math.pi) - math.pi
    err = np.where(np.hypot(d[:, 0], d[:, 1]) < 1e-12, 0.0, err)
    return np.asarray(np.degrees(np.abs(err)))
