"""Occupancy, explored and traversable grids built from depth images and poses.

Each :meth:`OccupancyMap.update` lifts the depth image to world points
(:func:`anyimagenav.geometry.unproject_depth`) and

1. marks as *obstacles* the cells holding points whose height above the floor
   lies in a band (``obstacle_min_height_m`` .. ``obstacle_max_height_m``).
   VLFM uses 0.61-0.88 m, which suits its Habitat scenes' furniture tops; the
   default here is the agent's *body* band 0.1-1.0 m, which the built-in
   scenes (walls, boxes, low furniture) need: anything the body would hit.
2. marks as *explored* the field-of-view cone swept by one ray per image
   column, cast on the grid from the camera up to that column's observed
   range (capped at ``max_range_m``) and stopped at the first obstacle cell
   (obstacle shadowing).
3. *clears* obstacle evidence that this frame contradicts, as the ROS costmap's
   obstacle layer does (``clear_free_space``): in each sampled image column the
   cells between the distance where the column's view covers the whole body
   band and the column's nearest point in the band (less ``clear_margin_m``)
   are seen empty at every height the body occupies, and their hit counts are
   halved (cells hit in this frame are kept). The cells the body stands on
   (``footprint_clear_m`` around the camera) are emptied. Obstacles seen once
   through depth noise, and walls mapped where a drifting odometry placed them
   earlier, so fade when the robot looks through them or stands on them;
   without clearing they cut the robot's own free space into pieces.
4. derives the *traversable* grid: obstacles dilated by the agent radius;
   unknown (unexplored) cells count as traversable, as SemExp does, so the
   planner is optimistic about what it has not seen.

Invalid depth pixels -- 0, negative, NaN or inf -- contribute nothing: no
obstacle and no explored range (a column with no valid pixel sweeps nothing).
:class:`~anyimagenav.types.Observation` already zeroes NaN/inf/negative depth.

The map is sized from the config around the first pose (the agent may start
anywhere) and grows in whole chunks when the agent nears its border.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, MapBoundsError, ShapeError
from anyimagenav.geometry import unproject_depth
from anyimagenav.mapping.grid import GridSpec, embed
from anyimagenav.types import Observation

__all__ = ["OccupancyMap", "OccupancyMapConfig", "disk_structure"]


@dataclass(frozen=True, slots=True)
class OccupancyMapConfig:
    """Settings of :class:`OccupancyMap`."""

    cell_m: float = 0.05
    """Cell size in metres (5 cm, as SemExp)."""
    initial_size_m: float = 24.0
    """Side of the square map created around the first pose (24 m = 480 cells)."""
    grow: bool = True
    """Grow the map when the sensor range reaches its border (else clip)."""
    grow_chunk_m: float = 4.0
    """Growth granularity in metres (fewer, larger reallocations)."""
    max_extent_m: float = 250.0
    """Longest side the map may grow to (250 m = 5,000 cells: larger than any building
    of the benchmarks). A pose or point that would need more raises
    :class:`~anyimagenav.errors.MapBoundsError` instead of allocating gigabytes."""
    floor_z_m: float = 0.0
    """World z of the floor; heights are measured from it (unless ``camera_height_m``)."""
    camera_height_m: float | None = None
    """If set, the floor is taken as camera z minus this at every step (robot-centric)."""
    obstacle_min_height_m: float = 0.1
    """Lowest height above the floor that counts as an obstacle (body band, see module)."""
    obstacle_max_height_m: float = 1.0
    """Highest height above the floor that counts as an obstacle (body band)."""
    min_depth_m: float = 0.1
    """Depth below this is treated as invalid (sensor near limit)."""
    max_range_m: float = 5.0
    """Points beyond this depth add no obstacle; explored rays stop here (VLFM: 5 m)."""
    agent_radius_m: float = 0.18
    """Obstacles are dilated by this to get the traversable grid."""
    min_obstacle_hits: int = 1
    """Points a cell needs (summed over steps) before it is an obstacle."""
    pixel_stride: int | None = None
    """Use every ``pixel_stride``-th depth row and column. None: ``ceil(W / 128)``, about
    128 columns, which at 90 deg HFOV samples 5 m range every ~6 cm (one 5 cm cell)."""
    ray_step_cells: float = 0.5
    """Ray-marching step for the explored sweep, in cells."""
    clear_free_space: bool = True
    """Halve the hit counts of cells a frame sees empty across the whole body band
    (ray-traced clearing, see the module docstring). False: obstacles are only ever
    added."""
    clear_margin_m: float = 0.1
    """Cells within this of a column's nearest band point are not cleared by it."""
    footprint_clear_m: float | None = None
    """Obstacles whose cell centres lie within this of the camera are removed at each
    update: the body stands there now. None: ``agent_radius_m + cell_m``, the least
    that keeps the cell the body stands on traversable (a cell is traversable at
    ``agent_radius_m`` plus half a cell from obstacles). 0 disables. Assumes the
    camera sits over the body's centre. Only the present position counts: a wall
    seen later where the body stood long ago is kept, since the odometry the map
    was drawn with has drifted since and the present view is the one to trust."""

    @property
    def footprint_radius_m(self) -> float:
        """The resolved ``footprint_clear_m``."""
        if self.footprint_clear_m is None:
            return self.agent_radius_m + self.cell_m
        return self.footprint_clear_m

    def __post_init__(self) -> None:
        for name in (
            "cell_m",
            "initial_size_m",
            "grow_chunk_m",
            "max_extent_m",
            "max_range_m",
            "ray_step_cells",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"OccupancyMapConfig.{name} must be finite and > 0, got {v}")
        if not math.isfinite(self.floor_z_m):
            raise ConfigError(f"OccupancyMapConfig.floor_z_m must be finite, got {self.floor_z_m}")
        if self.camera_height_m is not None and not math.isfinite(self.camera_height_m):
            raise ConfigError("OccupancyMapConfig.camera_height_m must be finite or None")
        if not self.obstacle_min_height_m < self.obstacle_max_height_m:
            raise ConfigError(
                "OccupancyMapConfig: need obstacle_min_height_m < obstacle_max_height_m, got "
                f"{self.obstacle_min_height_m} and {self.obstacle_max_height_m}"
            )
        if not 0 <= self.min_depth_m < self.max_range_m:
            raise ConfigError("OccupancyMapConfig: need 0 <= min_depth_m < max_range_m")
        if not (math.isfinite(self.agent_radius_m) and self.agent_radius_m >= 0):
            raise ConfigError("OccupancyMapConfig.agent_radius_m must be finite and >= 0")
        for name in ("clear_margin_m", "footprint_clear_m"):
            v = getattr(self, name)
            if v is None:
                continue
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"OccupancyMapConfig.{name} must be finite and >= 0, got {v}")
        if self.min_obstacle_hits < 1 or (self.pixel_stride is not None and self.pixel_stride < 1):
            raise ConfigError("OccupancyMapConfig: min_obstacle_hits and pixel_stride must be >= 1")


class OccupancyMap:
    """Persistent obstacle / explored / traversable grids in the world frame.

    Args:
        config: Settings; defaults to :class:`OccupancyMapConfig`.
        spec: A fixed starting grid. Without it, the grid is created at the
            first :meth:`update`, centred on the camera.

    Example:
        >>> occ = OccupancyMap()
        >>> occ.update(observation)                     # doctest: +SKIP
        >>> occ.traversable.shape == occ.spec.shape     # doctest: +SKIP
        True
    """

    def __init__(self, config: OccupancyMapConfig | None = None, spec: GridSpec | None = None):
        self.config = config if config is not None else OccupancyMapConfig()
        if spec is not None and not math.isclose(spec.cell_m, self.config.cell_m):
            raise ConfigError(f"spec.cell_m {spec.cell_m} != config.cell_m {self.config.cell_m}")
        self._initial_spec = spec
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self._spec: GridSpec | None = self._initial_spec
        shape = self._spec.shape if self._spec is not None else (1, 1)
        self._hits = np.zeros(shape, dtype=np.int32)
        self._explored = np.zeros(shape, dtype=bool)
        self._blocked = np.zeros(shape, dtype=bool)  # obstacles dilated by the agent radius
        self._obst = np.zeros(shape, dtype=bool)  # hits >= min_obstacle_hits
        self._traversable: NDArray[np.bool_] | None = None  # cache of ~blocked
        self.last_camera_xy: NDArray[np.float64] | None = None
        """World (x, y) of the camera at the last update."""

    # ------------------------------------------------------------------ state
    @property
    def spec(self) -> GridSpec:
        """The current grid (changes when the map grows)."""
        if self._spec is None:
            raise ConfigError("OccupancyMap has no grid yet: call update() or pass spec=")
        return self._spec

    @property
    def has_grid(self) -> bool:
        """Whether the grid exists (after the first update, or a spec was given)."""
        return self._spec is not None

    @property
    def obstacles(self) -> NDArray[np.bool_]:
        """(rows, cols) bool: cells seen to hold an obstacle (a read-only view)."""
        return _readonly(self._obst)

    @property
    def explored(self) -> NDArray[np.bool_]:
        """(rows, cols) bool: cells swept by the field of view (or the agent's body)."""
        return self._explored

    @property
    def obstacle_hits(self) -> NDArray[np.int32]:
        """(rows, cols) int32: obstacle points accumulated per cell."""
        return self._hits

    @property
    def traversable(self) -> NDArray[np.bool_]:
        """(rows, cols) bool: not within ``agent_radius_m`` of an obstacle (unknown = free)."""
        # The dilation is kept up to date incrementally around obstacle cells
        # added or cleared (see update()).
        if self._traversable is None:
            self._traversable = _readonly(~self._blocked)
        return self._traversable

    @property
    def known_free(self) -> NDArray[np.bool_]:
        """(rows, cols) bool: explored and traversable."""
        return self._explored & self.traversable

    # ------------------------------------------------------------------ updates
    def ensure_contains(self, xy_m: NDArray[np.float64], margin_m: float) -> None:
        """Create or grow the grid so ``xy_m`` (N, 2) lies ``margin_m`` inside it.

        Raises:
            DegenerateInputError: Non-finite points.
            MapBoundsError: The grid would grow beyond ``config.max_extent_m`` (the map
                is left as it was).
        """
        cfg = self.config
        pts = as_array("xy_m", np.atleast_2d(np.asarray(xy_m, dtype=np.float64)), (None, 2))
        if self._spec is None:
            centre = pts.mean(axis=0)
            size = max(cfg.initial_size_m, 2 * margin_m + float(np.ptp(pts, axis=0).max()))
            if size > cfg.max_extent_m:
                raise MapBoundsError(
                    f"the first points span {size:.4g} m, beyond the map's max_extent_m = "
                    f"{cfg.max_extent_m:g} m"
                )
            self._set_spec(GridSpec.centered_at(centre, size, cfg.cell_m))
            return
        if not cfg.grow:
            return
        new = self._spec.grown_to_contain(pts, margin_m, cfg.grow_chunk_m, cfg.max_extent_m)
        if new is not self._spec:
            self._set_spec(new)

    def _set_spec(self, new: GridSpec) -> None:
        old = self._spec
        if old is None or self._hits.shape != old.shape:
            self._hits = np.zeros(new.shape, dtype=np.int32)
            self._explored = np.zeros(new.shape, dtype=bool)
            self._blocked = np.zeros(new.shape, dtype=bool)
            self._obst = np.zeros(new.shape, dtype=bool)
        else:
            self._hits = embed(self._hits, old, new, 0)  # type: ignore[assignment]
            self._explored = embed(self._explored, old, new, False)  # type: ignore[assignment]
            self._blocked = embed(self._blocked, old, new, False)  # type: ignore[assignment]
            self._obst = embed(self._obst, old, new, False)  # type: ignore[assignment]
        self._spec = new
        self._traversable = None

    def update(self, observation: Observation) -> None:
        """Fuse one RGB-D frame: obstacles, explored sweep, then invalidate traversable.

        Args:
            observation: The frame; its depth (0 = invalid) and ``world_from_cam`` are used.

        Raises:
            ShapeError: ``observation`` is not an :class:`~anyimagenav.types.Observation`.
        """
        if not isinstance(observation, Observation):
            raise ShapeError("observation", "an anyimagenav.types.Observation", type(observation))
        cfg = self.config
        pose = observation.world_from_cam
        cam_xy = pose[:2, 3].copy()
        floor_z = (
            pose[2, 3] - cfg.camera_height_m if cfg.camera_height_m is not None else cfg.floor_z_m
        )
        self.ensure_contains(cam_xy, cfg.max_range_m + 2 * cfg.cell_m)
        spec = self.spec

        pts, pix, d, height, in_range, is_obst = self._lift(observation, floor_z)
        stride = self._stride(observation)
        footprint = cfg.footprint_radius_m
        if footprint > 0:
            self._clear_footprint(cam_xy, footprint)
        hit_flat = np.zeros(0, dtype=np.int64)
        if is_obst.any():
            cells = spec.world_to_cell(pts[is_obst, :2])
            cells = cells[spec.contains(cells)]
            flat = np.unique(cells[:, 0] * spec.cols + cells[:, 1], return_counts=True)
            hit_flat = flat[0]
            rr, cc = np.divmod(flat[0], spec.cols)
            before = self._hits[rr, cc] >= cfg.min_obstacle_hits
            self._hits[rr, cc] += flat[1].astype(np.int32)
            new = ~before & (self._hits[rr, cc] >= cfg.min_obstacle_hits)
            if new.any():
                self._obst[rr[new], cc[new]] = True
                self._dilate_new(rr[new], cc[new])
                self._traversable = None
        if cfg.clear_free_space:
            self._clear_seen_free(observation, pts, pix, d, height, floor_z, hit_flat)

        # Explored sweep: one ray per image column, range = farthest valid point's
        # horizontal distance in that column (capped), shadowed by obstacle cells.
        width = observation.width
        col_range = np.zeros(width)
        if in_range.any():
            horiz = np.hypot(pts[in_range, 0] - cam_xy[0], pts[in_range, 1] - cam_xy[1])
            horiz = np.minimum(horiz, cfg.max_range_m)
            np.maximum.at(col_range, pix[in_range, 1], horiz)
        # Columns skipped by the stride inherit their left neighbour's range.
        if stride > 1:
            col_range = col_range[(np.arange(width) // stride) * stride]
        k = observation.intrinsics
        rays_cam = np.stack(
            [(np.arange(width) + 0.5 - k.cx) / k.fx, np.zeros(width), np.ones(width)], axis=1
        )
        dirs = (rays_cam @ pose[:3, :3].T)[:, :2]
        norm = np.linalg.norm(dirs, axis=1)
        use = (norm > 1e-6) & (col_range > 0)
        if use.any():
            sweep_explored(
                self._explored,
                self.obstacles,
                spec,
                cam_xy,
                dirs[use] / norm[use, None],
                col_range[use],
                cfg.ray_step_cells * cfg.cell_m,
            )
        self.mark_explored_disk(cam_xy, max(cfg.agent_radius_m, cfg.cell_m))
        self.last_camera_xy = cam_xy

    def _lift(
        self, observation: Observation, floor_z: float
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.intp],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
    ]:
        """The frame's sampled points, pixels, depths, heights, valid and band masks."""
        cfg = self.config
        depth = observation.depth_m
        pts, pix = unproject_depth(
            depth, observation.intrinsics, observation.world_from_cam,
            stride=self._stride(observation),
        )  # fmt: skip
        d = depth[pix[:, 0], pix[:, 1]].astype(np.float64)
        in_range = d >= cfg.min_depth_m
        height = pts[:, 2] - floor_z
        is_obst = (
            in_range
            & (d <= cfg.max_range_m)
            & (height >= cfg.obstacle_min_height_m)
            & (height <= cfg.obstacle_max_height_m)
        )
        return pts, pix, d, height, in_range, is_obst

    def _stride(self, observation: Observation) -> int:
        """Depth pixels sampled every this many rows and columns (``pixel_stride``)."""
        return self.config.pixel_stride or max(1, math.ceil(observation.width / 128))

    def band_points(self, observation: Observation) -> NDArray[np.float64]:
        """(M, 2) world xy of the frame's points that :meth:`update` would mark as obstacles.

        The same sampling, range and body band as :meth:`update`, at the frame's pose;
        the map is not changed (scan matching uses it before fusing the frame).
        """
        if not isinstance(observation, Observation):
            raise ShapeError("observation", "an anyimagenav.types.Observation", type(observation))
        cfg = self.config
        pose = observation.world_from_cam
        floor_z = (
            pose[2, 3] - cfg.camera_height_m if cfg.camera_height_m is not None else cfg.floor_z_m
        )
        pts, _, _, _, _, is_obst = self._lift(observation, floor_z)
        return np.ascontiguousarray(pts[is_obst, :2])

    def _clear_seen_free(
        self,
        observation: Observation,
        pts: NDArray[np.float64],
        pix: NDArray[np.int64],
        d: NDArray[np.float64],
        height: NDArray[np.float64],
        floor_z: float,
        hit_flat: NDArray[np.int64],
    ) -> None:
        """Halve the hits of cells this frame sees empty across the body band.

        Per sampled image column, a band point at horizontal distance x is seen
        (and empty) when the column's vertical field of view covers the whole band
        at x and x lies before the column's nearest point that could hide it: any
        point in the band, or outside it on the camera's side (an overhang above a
        camera that is above the band). Cells hit in this frame are kept.
        """
        cfg = self.config
        spec = self.spec
        pose = observation.world_from_cam
        cam = pose[:3, 3]
        cam_h = float(cam[2] - floor_z)
        lo, hi = cfg.obstacle_min_height_m, cfg.obstacle_max_height_m
        valid = d >= cfg.min_depth_m
        if not valid.any():
            return
        cols_px = pix[:, 1]
        ucols = np.unique(cols_px[valid])
        horiz = np.hypot(pts[:, 0] - cam[0], pts[:, 1] - cam[1])
        hides = valid & (height >= lo) & (height <= hi)
        if cam_h > hi:
            hides |= valid & (height > hi)
        elif cam_h < lo:
            hides |= valid & (height < lo)
        # Nearest hiding point per column; columns without one are not cleared.
        near = np.full(observation.width, np.inf)
        np.minimum.at(near, cols_px[hides], horiz[hides])
        reach = np.minimum(near[ucols], cfg.max_range_m) - cfg.clear_margin_m
        # Where the column's top and bottom rows cover the band.
        k = observation.intrinsics
        u = ucols + 0.5
        x_cam = (u - k.cx) / k.fx
        rays = []
        for v in (0.5, observation.height - 0.5):
            r = np.stack([x_cam, np.full_like(x_cam, (v - k.cy) / k.fy), np.ones_like(x_cam)], 1)
            rays.append(r @ pose[:3, :3].T)
        slope = [r[:, 2] / np.maximum(np.hypot(r[:, 0], r[:, 1]), 1e-9) for r in rays]
        s_lo, s_hi = np.minimum(slope[0], slope[1]), np.maximum(slope[0], slope[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            need_lo = np.where(cam_h <= lo, 0.0, np.where(s_lo < 0, (cam_h - lo) / -s_lo, np.inf))
            need_hi = np.where(cam_h >= hi, 0.0, np.where(s_hi > 0, (hi - cam_h) / s_hi, np.inf))
        start = np.maximum(need_lo, need_hi)
        use = np.isfinite(reach) & (reach > start)
        if not use.any():
            return
        mid = (x_cam[use], np.zeros(int(use.sum())), np.ones(int(use.sum())))
        dirs = (np.stack(mid, 1) @ pose[:3, :3].T)[:, :2]
        norm = np.linalg.norm(dirs, axis=1)
        ok = norm > 1e-6
        dirs, start, reach = dirs[ok] / norm[ok, None], start[use][ok], reach[use][ok]
        if dirs.shape[0] == 0:
            return
        step = cfg.ray_step_cells * cfg.cell_m
        t = np.arange(0.0, float(reach.max()) + step, step)
        inside = (t[None, :] >= start[:, None]) & (t[None, :] <= reach[:, None])
        xs = cam[0] + dirs[:, 0, None] * t[None, :]
        ys = cam[1] + dirs[:, 1, None] * t[None, :]
        cells = spec.world_to_cell(np.stack([xs[inside], ys[inside]], axis=1))
        cells = cells[spec.contains(cells)]
        if cells.shape[0] == 0:
            return
        flat = np.unique(cells[:, 0] * spec.cols + cells[:, 1])
        if hit_flat.size:
            flat = flat[~np.isin(flat, hit_flat, assume_unique=True)]
        rr, cc = np.divmod(flat, spec.cols)
        has = self._hits[rr, cc] > 0
        self._halve(rr[has], cc[has])

    def _halve(self, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        self._lower_hits(rows, cols, self._hits[rows, cols] >> 1)

    def _clear_footprint(self, xy: NDArray[np.float64], radius_m: float) -> None:
        mask = disk_mask(self.spec, xy, radius_m)
        if mask is None:
            return
        (r0, r1, c0, c1), m = mask
        rr, cc = np.nonzero(m & (self._hits[r0:r1, c0:c1] > 0))
        self._lower_hits(rr + r0, cc + c0, np.zeros(rr.size, dtype=np.int32))

    def _lower_hits(
        self, rows: NDArray[np.int64], cols: NDArray[np.int64], hits: NDArray[np.int32]
    ) -> None:
        """Set lower hit counts; cells that fall below ``min_obstacle_hits`` stop being obstacles."""
        if rows.size == 0:
            return
        self._hits[rows, cols] = hits
        gone = self._obst[rows, cols] & (hits < self.config.min_obstacle_hits)
        if gone.any():
            self._obst[rows[gone], cols[gone]] = False
            self._redilate(rows[gone], cols[gone])
            self._traversable = None

    def _redilate(self, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        """Recompute the blocked grid around removed obstacle cells."""
        radius = _edge_radius_cells(self.config.agent_radius_m / self.config.cell_m)
        spec = self.spec
        n = math.floor(radius)
        # Cells within n of a removed one may change; they depend on obstacles within 2n.
        r0, r1 = max(0, int(rows.min()) - n), min(spec.rows, int(rows.max()) + n + 1)
        c0, c1 = max(0, int(cols.min()) - n), min(spec.cols, int(cols.max()) + n + 1)
        R0, R1 = max(0, r0 - n), min(spec.rows, r1 + n)
        C0, C1 = max(0, c0 - n), min(spec.cols, c1 + n)
        from scipy import ndimage

        grown = ndimage.binary_dilation(self._obst[R0:R1, C0:C1], structure=disk_structure(radius))
        self._blocked[r0:r1, c0:c1] = grown[r0 - R0 : r1 - R0, c0 - C0 : c1 - C0]

    def _dilate_new(self, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        """OR the agent-radius disk around new obstacle cells into the blocked grid."""
        radius = _edge_radius_cells(self.config.agent_radius_m / self.config.cell_m)
        spec = self.spec
        n = math.floor(radius)
        r0, r1 = max(0, int(rows.min()) - n), min(spec.rows, int(rows.max()) + n + 1)
        c0, c1 = max(0, int(cols.min()) - n), min(spec.cols, int(cols.max()) + n + 1)
        seed = np.zeros((r1 - r0, c1 - c0), dtype=bool)
        seed[rows - r0, cols - c0] = True
        from scipy import ndimage

        grown = ndimage.binary_dilation(seed, structure=disk_structure(radius))
        self._blocked[r0:r1, c0:c1] |= grown

    def forget_outside(self, xy_m: NDArray[np.float64], radius_m: float) -> None:
        """Forget the map beyond ``radius_m`` of ``xy_m``: those cells become unknown.

        ROS move_base's "aggressive reset" of the obstacle layer: when the map no
        longer agrees with where the robot has been (drifting odometry has smeared
        walls across its own path), it is rebuilt from the frames that follow. The
        grid keeps its extent; obstacle hits and the explored sweep are dropped
        outside the disk and the traversable grid is derived again.

        Args:
            xy_m: (2,) the centre of the part kept, metres (where the robot stands).
            radius_m: Radius of the part kept (>= 0).

        Raises:
            ConfigError: A negative or non-finite ``radius_m``, or no grid yet.
        """
        if not (math.isfinite(radius_m) and radius_m >= 0):
            raise ConfigError(f"forget_outside: radius_m must be finite and >= 0, got {radius_m}")
        centre = as_array("xy_m", np.asarray(xy_m, dtype=np.float64), (2,))
        spec = self.spec
        keep = np.zeros(spec.shape, dtype=bool)
        mask = disk_mask(spec, centre, radius_m)
        if mask is not None:
            (r0, r1, c0, c1), m = mask
            keep[r0:r1, c0:c1] = m
        self._hits[~keep] = 0
        self._explored &= keep
        self._obst &= keep
        radius_cells = self.config.agent_radius_m / self.config.cell_m
        self._blocked = ~traversable_from_obstacles(self._obst, radius_cells)
        self._traversable = None

    def mark_explored_disk(self, xy_m: NDArray[np.float64], radius_m: float) -> None:
        """Mark the cells whose centres lie within ``radius_m`` of ``xy_m`` as explored."""
        spec = self.spec
        mask = disk_mask(spec, np.asarray(xy_m, dtype=np.float64), radius_m)
        if mask is not None:
            (r0, r1, c0, c1), m = mask
            self._explored[r0:r1, c0:c1] |= m


def _readonly(arr: NDArray[np.bool_]) -> NDArray[np.bool_]:
    view: NDArray[np.bool_] = arr.view()
    view.flags.writeable = False
    return view


def sweep_explored(
    explored: NDArray[np.bool_],
    obstacles: NDArray[np.bool_],
    spec: GridSpec,
    origin_xy: NDArray[np.float64],
    dirs_xy: NDArray[np.float64],
    ranges_m: NDArray[np.float64],
    step_m: float,
) -> None:
    """Ray-march unit directions from ``origin_xy`` and mark cells explored in place.

    Each ray stops at ``ranges_m[i]`` or at (and including) its first obstacle cell.

    Args:
        explored: (rows, cols) bool, updated in place.
        obstacles: (rows, cols) bool shadowing cells.
        spec: Grid of both arrays.
        origin_xy: (2,) ray origin in metres.
        dirs_xy: (R, 2) unit directions.
        ranges_m: (R,) ray lengths in metres.
        step_m: Sampling step along each ray.
    """
    if dirs_xy.shape[0] == 0:
        return
    t = np.arange(0.0, float(ranges_m.max()) + step_m, step_m)
    xs = origin_xy[0] + dirs_xy[:, 0, None] * t[None, :]
    ys = origin_xy[1] + dirs_xy[:, 1, None] * t[None, :]
    ox, oy = spec.origin_xy_m
    rows = np.floor((ys - oy) / spec.cell_m).astype(np.int64)
    cols = np.floor((xs - ox) / spec.cell_m).astype(np.int64)
    valid = (t[None, :] <= ranges_m[:, None]) & (rows >= 0) & (rows < spec.rows)
    valid &= (cols >= 0) & (cols < spec.cols)
    rows_c = np.clip(rows, 0, spec.rows - 1)
    cols_c = np.clip(cols, 0, spec.cols - 1)
    hit = obstacles[rows_c, cols_c] & valid
    # Samples after the first obstacle along a ray are shadowed.
    after_hit = np.cumsum(hit, axis=1) - hit > 0
    keep = valid & ~after_hit
    explored[rows_c[keep], cols_c[keep]] = True


def disk_mask(
    spec: GridSpec, centre_xy: NDArray[np.float64], radius_m: float
) -> tuple[tuple[int, int, int, int], NDArray[np.bool_]] | None:
    """Window ``(r0, r1, c0, c1)`` and the bool disk of cells (centres within radius).

    Returns None when the disk misses the grid.
    """
    rc = spec.world_to_cell(centre_xy)
    n = math.ceil(radius_m / spec.cell_m) + 1
    r0, r1 = max(0, int(rc[0]) - n), min(spec.rows, int(rc[0]) + n + 1)
    c0, c1 = max(0, int(rc[1]) - n), min(spec.cols, int(rc[1]) + n + 1)
    if r0 >= r1 or c0 >= c1:
        return None
    ox, oy = spec.origin_xy_m
    yc = oy + (np.arange(r0, r1) + 0.5) * spec.cell_m
    xc = ox + (np.arange(c0, c1) + 0.5) * spec.cell_m
    m = (xc[None, :] - centre_xy[0]) ** 2 + (yc[:, None] - centre_xy[1]) ** 2 <= radius_m**2
    return (r0, r1, c0, c1), m


def disk_structure(radius_cells: float) -> NDArray[np.bool_]:
    """(2n+1, 2n+1) bool disk: offsets whose length is at most ``radius_cells``."""
    n = max(0, math.floor(radius_cells))
    off = np.arange(-n, n + 1)
    return np.asarray((off[:, None] ** 2 + off[None, :] ** 2) <= radius_cells**2 + 1e-9)


def _edge_radius_cells(radius_cells: float) -> float:
    # A cell is blocked when the distance from its centre to the *edge* of an
    # obstacle cell (centre distance - 1/2 cell) is below the radius: the same
    # clearance convention as SafeFMMPlanner (a 7-cell, 0.35 m gap is closed
    # for r_agent = 0.18 m). Offsets of length < radius + 1/2 are in the disk.
    return radius_cells + 0.5 - 1e-6


def traversable_from_obstacles(
    obstacles: NDArray[np.bool_], radius_cells: float
) -> NDArray[np.bool_]:
    """Cells whose clearance to every obstacle cell's edge is at least ``radius_cells``.

    Clearance is measured as in :func:`anyimagenav.planning.clearance_m`:
    centre-to-centre distance minus half a cell.

    Args:
        obstacles: (rows, cols) bool.
        radius_cells: Dilation radius in cells (agent radius / cell size).

    Returns:
        (rows, cols) bool traversable grid; unknown cells are traversable.
    """
    if not obstacles.any():
        return np.asarray(~obstacles)
    from scipy import ndimage

    structure = disk_structure(_edge_radius_cells(radius_cells))
    dil = ndimage.binary_dilation(obstacles, structure=structure)
    return np.asarray(~dil)
