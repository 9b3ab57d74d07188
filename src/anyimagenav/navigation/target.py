"""Goal target placement: where to drive for a goal pose estimate.

A localized goal pose can land inside an obstacle (the goal photo was taken
against a wall, or the estimate is a few centimetres off). The target is then
moved onto the nearest seen free cell with a margin, within a radius, or the
estimate is refused.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, DegenerateInputError, MapBoundsError
from anyimagenav.geometry.transforms import camera_yaw_pitch
from anyimagenav.localization.localizer import LocalizationResult
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.navigation._checks import check_positive
from anyimagenav.navigation.costmap import Costmap
from anyimagenav.navigation.events import Event, EventKind

__all__ = [
    "GoalEstimate",
    "PlacementStatus",
    "TargetPlacement",
    "TargetPlacementConfig",
    "distance_from_explored_m",
    "goal_estimate",
    "heading_of",
    "nearest_true",
    "place_target",
]


@dataclass(frozen=True, slots=True)
class TargetPlacementConfig:
    """How a goal position is moved out of obstacles."""

    snap_radius_m: float = 0.5
    """An estimate inside an obstacle is moved to the nearest traversable cell within this, or rejected."""
    margin_cells: int = 2
    """Cells of free margin kept around the snapped target (beyond the body radius
    the free grid already excludes), so the body fits despite the discretisation."""
    max_distance_from_explored_m: float = 10.0
    """An estimate farther than this from the explored area's bounding box is
    implausible (a goal photo is registered against what the agent has seen, so its
    camera stands near it) and is refused instead of growing the map toward it."""

    def __post_init__(self) -> None:
        check_positive("TargetPlacementConfig", "snap_radius_m", self.snap_radius_m, zero_ok=True)
        check_positive(
            "TargetPlacementConfig",
            "max_distance_from_explored_m",
            self.max_distance_from_explored_m,
        )
        if self.margin_cells < 0:
            raise ConfigError("TargetPlacementConfig.margin_cells must be >= 0")


class PlacementStatus(enum.Enum):
    """Outcome of :func:`place_target`."""

    FREE = "free"
    """The goal position is on a free cell: drive there."""
    SNAPPED = "snapped"
    """Moved onto the nearest seen free cell within the snap radius."""
    NO_FREE_CELL = "no_free_cell"
    """Inside an obstacle with no seen free cell near: refuse the estimate."""


@dataclass(frozen=True, slots=True, eq=False)
class TargetPlacement:
    """Where to drive for a goal position."""

    status: PlacementStatus
    """What happened."""
    target_xy: NDArray[np.float64] | None
    """(2,) the target (None for ``NO_FREE_CELL``)."""
    snapped_m: float = 0.0
    """How far the target was moved (0 unless ``SNAPPED``)."""


def nearest_true(
    mask: NDArray[np.bool_], spec: GridSpec, xy: NDArray[np.float64], radius_m: float
) -> NDArray[np.float64] | None:
    """World centre of the True cell of ``mask`` nearest to ``xy`` within ``radius_m`` (None if none)."""
    r = math.ceil(radius_m / spec.cell_m)
    rc = spec.world_to_cell(xy)
    r0, r1 = max(rc[0] - r, 0), min(rc[0] + r + 1, spec.rows)
    c0, c1 = max(rc[1] - r, 0), min(rc[1] + r + 1, spec.cols)
    if r0 >= r1 or c0 >= c1:
        return None
    rr, cc = np.mgrid[r0:r1, c0:c1]
    cx = spec.origin_xy_m[0] + (cc + 0.5) * spec.cell_m
    cy = spec.origin_xy_m[1] + (rr + 0.5) * spec.cell_m
    d2 = (cx - xy[0]) ** 2 + (cy - xy[1]) ** 2
    ok = mask[r0:r1, c0:c1] & (d2 <= radius_m**2)
    if not ok.any():
        return None
    i = int(np.argmin(np.where(ok, d2, np.inf)))
    return np.array([cx.flat[i], cy.flat[i]], dtype=np.float64)


def distance_from_explored_m(
    xy: NDArray[np.float64], explored: NDArray[np.bool_], spec: GridSpec
) -> float:
    """Distance (m) from a point to the bounding box of the explored cells (0 inside it).

    Args:
        xy: (2,) world point.
        explored: (rows, cols) cells seen so far.
        spec: Their grid.

    Returns:
        The distance; 0 when nothing is explored yet (no evidence either way).
    """
    rows = np.flatnonzero(explored.any(axis=1))
    if rows.size == 0:
        return 0.0
    cols = np.flatnonzero(explored.any(axis=0))
    ox, oy = spec.origin_xy_m
    c = spec.cell_m
    x0, x1 = ox + cols[0] * c, ox + (cols[-1] + 1) * c
    y0, y1 = oy + rows[0] * c, oy + (rows[-1] + 1) * c
    dx = max(x0 - float(xy[0]), 0.0, float(xy[0]) - x1)
    dy = max(y0 - float(xy[1]), 0.0, float(xy[1]) - y1)
    return float(math.hypot(dx, dy))


def place_target(
    goal_xy: NDArray[np.float64],
    free: NDArray[np.bool_],
    explored: NDArray[np.bool_],
    spec: GridSpec,
    config: TargetPlacementConfig | None = None,
) -> TargetPlacement:
    """Place the drive target for a goal position.

    Args:
        goal_xy: (2,) estimated goal position, world frame (m).
        free: (rows, cols) cells the body may stand on.
        explored: (rows, cols) cells seen so far (unknown cells behind a wall are
            "free" to a planner, so a snapped target must be seen).
        spec: The grid of both masks.
        config: Snap radius and margin.

    Returns:
        ``FREE`` with ``goal_xy``, ``SNAPPED`` with the new target, or ``NO_FREE_CELL``.
    """
    cfg = config if config is not None else TargetPlacementConfig()
    goal_xy = np.asarray(goal_xy, dtype=np.float64)
    rc = spec.world_to_cell(goal_xy)
    if spec.contains(rc[None])[0] and free[rc[0], rc[1]]:
        return TargetPlacement(PlacementStatus.FREE, goal_xy.copy())
    from scipy import ndimage

    margin = (
        ndimage.binary_erosion(free, structure=np.ones((3, 3), bool), iterations=cfg.margin_cells)
        if cfg.margin_cells > 0
        else np.array(free, dtype=bool)
    )
    margin &= explored
    found = nearest_true(margin, spec, goal_xy, cfg.snap_radius_m)
    if found is None:
        return TargetPlacement(PlacementStatus.NO_FREE_CELL, None)
    return TargetPlacement(PlacementStatus.SNAPPED, found, float(np.hypot(*(found - goal_xy))))


@dataclass(frozen=True, slots=True, eq=False)
class GoalEstimate:
    """The goal pose the agent is driving to."""

    world_from_cam: NDArray[np.float64]
    """(4, 4) estimated goal camera pose ``T_g*``."""
    target_xy: NDArray[np.float64]
    """(2,) where the agent drives: the estimate's position, or the nearest reachable cell."""
    yaw_rad: float
    """Estimated goal heading."""
    s_conf: float
    """S_conf of the verification that led to it."""
    step: int
    """Step at which it was obtained."""
    snapped_m: float
    """How far ``target_xy`` was moved out of an obstacle (0 if not)."""
    result: LocalizationResult
    """The localizer's full result (quality report included)."""

    def with_heading_of(self, world_from_cam: NDArray[np.float64]) -> GoalEstimate:
        """This estimate with the orientation of ``world_from_cam`` (a (4, 4) pose whose
        heading a later registration found); position and target stay."""
        pose = np.array(self.world_from_cam, dtype=np.float64)
        pose[:3, :3] = np.asarray(world_from_cam, dtype=np.float64)[:3, :3]
        return dataclasses.replace(self, world_from_cam=pose, yaw_rad=heading_of(pose))

    def event(self, *, replaced: bool) -> Event:
        """The diagnostic note for pursuing this estimate (new, or refining the last one)."""
        kind = EventKind.ESTIMATE_REFINED if replaced else EventKind.ESTIMATE_NEW
        x, y = float(self.target_xy[0]), float(self.target_xy[1])
        return Event(
            kind,
            f"{'refined' if replaced else 'new'} estimate at ({x:.3f}, {y:.3f}), "
            f"yaw {math.degrees(self.yaw_rad):.1f} deg, S_conf {self.s_conf:.3f}",
        )


def heading_of(world_from_cam: NDArray[np.float64]) -> float:
    """Heading (yaw, radians) of a camera pose, also for a vertical optical axis.

    Looking straight up or down the optical axis has no yaw; the camera's x axis
    (image right) is the heading turned by -90 degrees, so the heading is its
    yaw + 90 degrees.
    """
    try:
        return camera_yaw_pitch(world_from_cam)[0]
    except DegenerateInputError:
        x = world_from_cam[:3, 0]
        return math.atan2(float(x[1]), float(x[0])) + math.pi / 2


def goal_estimate(
    localization: LocalizationResult,
    s_conf: float,
    step: int,
    costmap: Costmap,
    notes: list[Event],
    config: TargetPlacementConfig | None = None,
    *,
    refused: Callable[[NDArray[np.float64]], bool] | None = None,
) -> GoalEstimate | None:
    """A :class:`GoalEstimate` from an accepted localization, or None (noted) when refused.

    Refused: a non-finite pose, a target ``refused`` says no to (e.g. it failed
    an arrival check before; asked of the target after snapping, the place the
    arrival check stood on), or inside an obstacle with no free cell near.

    Args:
        localization: An accepted localization (``goal_world_from_cam`` set).
        s_conf: The verification's S_conf.
        step: The step index.
        costmap: Free space (the map grows to hold the goal).
        notes: Diagnostic events are appended here.
        config: Snap radius and margin.
        refused: Targets (2,) not to accept, asked after snapping.
    """
    cfg = config if config is not None else TargetPlacementConfig()
    pose = localization.goal_world_from_cam
    if pose is None or not np.all(np.isfinite(pose)):
        notes.append(Event(EventKind.ESTIMATE_REJECTED, "estimate rejected: non-finite pose"))
        return None
    goal_xy = pose[:2, 3].copy()
    occ = costmap.occupancy
    far = distance_from_explored_m(goal_xy, occ.explored, occ.spec) if occ.has_grid else 0.0
    if far > cfg.max_distance_from_explored_m:
        notes.append(
            Event(
                EventKind.ESTIMATE_REJECTED,
                f"estimate rejected: {far:.3g} m from the explored area "
                f"(> max_distance_from_explored_m = {cfg.max_distance_from_explored_m:g})",
            )
        )
        return None
    try:
        occ.ensure_contains(goal_xy, 1.0)
    except MapBoundsError as exc:
        notes.append(Event(EventKind.ESTIMATE_REJECTED, f"estimate rejected: {exc}"))
        return None
    spot = place_target(goal_xy, costmap.free_grid(), occ.explored, occ.spec, cfg)
    if spot.target_xy is None:
        msg = (
            f"estimate rejected: inside an obstacle, no reachable cell within {cfg.snap_radius_m} m"
        )
        notes.append(Event(EventKind.ESTIMATE_REJECTED, msg))
        return None
    # Arrival checks remember the target they stood on, so the target is what is
    # compared: a pose inside furniture snaps out by more than the refusal radius.
    if refused is not None and refused(spot.target_xy):
        notes.append(
            Event(EventKind.ESTIMATE_REJECTED, "estimate rejected: failed the arrival check before")
        )
        return None
    if spot.status is PlacementStatus.SNAPPED:
        msg = f"estimate snapped {spot.snapped_m:.2f} m out of an obstacle"
        notes.append(Event(EventKind.ESTIMATE_SNAPPED, msg))
    return GoalEstimate(
        world_from_cam=pose,
        target_xy=spot.target_xy,
        yaw_rad=heading_of(pose),
        s_conf=float(s_conf),
        step=step,
        snapped_m=spot.snapped_m,
        result=localization,
    )
