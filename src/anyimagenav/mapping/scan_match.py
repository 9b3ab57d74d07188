"""Odometry drift correction by matching each depth frame to the occupancy map.

A robot's odometry drifts (wheel slip, gyro bias): after a few hundred steps the
pose it reports is decimetres to metres off, and a map drawn with it gets walls
twice, one where the robot saw them first and one where it sees them now. The
second copy cuts the free space the robot has driven through, and the frontiers
and the planner then work on a map that is not the building.

:class:`ScanMatcher` keeps a *map-from-odometry* correction, a rigid motion in the
floor plane (x, y, yaw), and refines it at every frame before the frame is fused:
the frame's obstacle points (the occupancy map's body band) are placed with the
corrected odometry pose and a small window of planar motions around it is searched
for the one that best puts them on walls the map already holds -- a correlative
scan matcher (Olson, "Real-time correlative scan matching", ICRA 2009) on a
likelihood field (Thrun et al., *Probabilistic Robotics*, 6.4), as ROS's
``karto`` / ``cartographer`` front ends do against a local submap. The frame is
then reported at the corrected pose, so the map, the keyframes and the goal
estimates all live in one consistent frame; relative motion commands are
unaffected.

The matcher is conservative: it uses only map cells seen at least
``min_hits`` times, needs ``min_points`` frame points of which ``min_overlap``
lie near mapped walls already at the predicted pose, takes the score-weighted
mean of the window (not its maximum, so a direction the scene does not
constrain -- a corridor's axis -- stays where the odometry put it) and applies
``gain`` of it per frame (drift is slow; one noisy match moves little). With
exact odometry it finds nothing to correct and the frames keep their poses
within quantisation.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry.transforms import make_pose, rot_z
from anyimagenav.mapping.occupancy import OccupancyMap
from anyimagenav.types import Observation

__all__ = ["ScanMatchConfig", "ScanMatchResult", "ScanMatchStatus", "ScanMatcher", "planar_pose"]


_Field = tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float,
]  # fmt: skip
"""Per half-cell: the nearest wall's mean point (x, y), line normal (x, y; zero when its
points are not a line), mean viewing direction (x, y); then the origin and resolution."""


@dataclass(frozen=True, slots=True)
class ScanMatchConfig:
    """Settings of :class:`ScanMatcher` (see the module docstring)."""

    enabled: bool = True
    """Correct the odometry; False passes every frame through unchanged. The reference
    agent turns it off by default (``AgentConfig.scan_match``): with exact odometry it
    still moves frames by a centimetre or so now and then, which changes what the agent
    does next (docs/results.md, session 11)."""
    search_xy_m: float = 0.1
    """Half-width of the translation window searched around the predicted pose."""
    search_yaw_deg: float = 3.0
    """Half-width of the rotation window (about the camera) searched."""
    yaw_step_deg: float = 0.5
    """Rotation step of the search."""
    sigma_m: float = 0.05
    """Width of the likelihood field around mapped walls (a point ``sigma_m`` off scores 0.61)."""
    min_hits: int = 2
    """Map cells need this many hits to count as walls (single depth specks do not)."""
    min_points: int = 40
    """Fewer frame points in the band: no correction this frame."""
    max_points: int = 400
    """At most this many frame points are matched (one per 5 cm cell, evenly thinned)."""
    min_overlap: float = 0.3
    """Fraction of the points that must lie within 2 ``sigma_m`` of a mapped wall at
    the predicted pose (the frame mostly sees what the map holds)."""
    min_gain: float = 0.03
    """The best motion must raise the mean likelihood by this over the predicted pose
    (below it, quantisation alone moves the best motion by a centimetre or so: with exact
    odometry, development scenes, 0.01 moved the frames 42 times in a 200-step episode
    and 0.03 eight times)."""
    temperature: float = 0.05
    """Softness of the weighted mean, as a fraction of the best score."""
    max_spread: float = 0.5
    """A direction whose weighted spread exceeds this fraction of the window's
    half-width is left uncorrected (the scene does not constrain it)."""
    gain: float = 1.0
    """Fraction of the matched motion applied per frame (below 1, the rest may fall
    under ``min_gain`` and stay)."""

    def __post_init__(self) -> None:
        for name in ("search_xy_m", "search_yaw_deg", "yaw_step_deg", "sigma_m", "temperature"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(
                    f"ScanMatchConfig.{name} must be a finite number > 0, got {value!r}"
                )
        if self.yaw_step_deg > self.search_yaw_deg:
            raise ConfigError("ScanMatchConfig.yaw_step_deg must be <= search_yaw_deg")
        for name in ("min_hits", "min_points", "max_points"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ConfigError(f"ScanMatchConfig.{name} must be an int >= 1, got {value!r}")
        if self.max_points < self.min_points:
            raise ConfigError("ScanMatchConfig.max_points must be >= min_points")
        for name in ("min_overlap", "gain", "max_spread"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 < value <= 1.0):
                raise ConfigError(f"ScanMatchConfig.{name} must be in (0, 1], got {value!r}")
        if not (isinstance(self.min_gain, (int, float)) and 0.0 <= self.min_gain < 1.0):
            raise ConfigError(f"ScanMatchConfig.min_gain must be in [0, 1), got {self.min_gain!r}")


class ScanMatchStatus(enum.Enum):
    """What one frame's match did."""

    APPLIED = "applied"
    """The correction moved."""
    DISABLED = "disabled"
    """``enabled`` is False."""
    NO_MAP = "no_map"
    """The map holds no wall near the frame yet."""
    TOO_FEW_POINTS = "too_few_points"
    """The frame has fewer than ``min_points`` points in the body band."""
    LOW_OVERLAP = "low_overlap"
    """Too few of the frame's points lie near mapped walls."""
    NO_GAIN = "no_gain"
    """No motion in the window fits the map better by ``min_gain``."""
    UNCONSTRAINED = "unconstrained"
    """A better fit exists, but only along directions the view does not constrain."""


@dataclass(frozen=True, slots=True, eq=False)
class ScanMatchResult:
    """One frame's match."""

    observation: Observation
    """The frame at its corrected pose (the input unchanged when nothing was ever corrected)."""
    status: ScanMatchStatus
    """What happened."""
    delta_xy_m: tuple[float, float] = (0.0, 0.0)
    """World-frame translation applied this frame."""
    delta_yaw_rad: float = 0.0
    """Rotation (about the camera) applied this frame."""
    score_before: float = 0.0
    """Mean likelihood of the points at the predicted pose."""
    score_best: float = 0.0
    """Best mean likelihood in the window."""
    n_points: int = 0
    """Frame points matched."""


def planar_pose(x: float, y: float, yaw: float) -> NDArray[np.float64]:
    """(4, 4) world motion: rotation ``yaw`` about z, then translation (x, y)."""
    return make_pose(rot_z(yaw), (x, y, 0.0))


class ScanMatcher:
    """Keeps the map-from-odometry correction and applies it frame by frame.

    Args:
        config: Search window, gates and gain.

    Example:
        >>> matcher = ScanMatcher()
        >>> # per frame, before fusing it:
        >>> # result = matcher.correct(observation, occupancy); occupancy.update(result.observation)
    """

    def __init__(self, config: ScanMatchConfig | None = None) -> None:
        self.config = config if config is not None else ScanMatchConfig()
        if not isinstance(self.config, ScanMatchConfig):
            raise ConfigError(f"config must be a ScanMatchConfig, got {type(self.config).__name__}")
        self.reset()

    def reset(self) -> None:
        """New episode: no correction."""
        self.map_from_odom = np.eye(4)
        """(4, 4) the correction applied to every reported pose (planar rigid motion)."""
        self.applied = 0
        """Frames whose match moved the correction in this episode."""
        self._cell_m = 0.05
        # Where and along which line each map cell's wall points lie (sub-cell):
        # cell key -> [sum x, sum y, sum xx, sum xy, sum yy, sum of the unit viewing
        # directions' x and y, n].
        self._sums: dict[tuple[int, ...], list[float]] = {}

    @property
    def correction(self) -> tuple[float, float, float]:
        """The correction as (x m, y m, yaw rad)."""
        t = self.map_from_odom
        return float(t[0, 3]), float(t[1, 3]), math.atan2(t[1, 0], t[0, 0])

    def correct(self, observation: Observation, occupancy: OccupancyMap) -> ScanMatchResult:
        """Match ``observation`` against ``occupancy`` (before it is fused) and correct it.

        Args:
            observation: The frame with its odometry pose.
            occupancy: The map built from the earlier (corrected) frames.

        Returns:
            The frame at the corrected pose and what the match did.

        Raises:
            ShapeError: ``observation`` is not an :class:`~anyimagenav.types.Observation`.
        """
        if not isinstance(observation, Observation):
            raise ShapeError("observation", "an anyimagenav.types.Observation", type(observation))
        cfg = self.config
        if not cfg.enabled:
            return ScanMatchResult(observation, ScanMatchStatus.DISABLED)
        predicted = self._apply(observation)
        cell_m = self._cell_m = occupancy.config.cell_m
        all_pts = occupancy.band_points(predicted)
        centre = predicted.world_from_cam[:2, 3].copy()  # the camera: rotations are about it

        def unchanged(
            status: ScanMatchStatus, n_points: int = 0, before: float = 0.0, best: float = 0.0
        ) -> ScanMatchResult:
            """The frame keeps its predicted pose; its points are remembered there."""
            self._remember(all_pts, cell_m, centre)
            return ScanMatchResult(
                predicted, status, score_before=before, score_best=best, n_points=n_points
            )

        if not occupancy.has_grid:
            return unchanged(ScanMatchStatus.NO_MAP)
        pts = self._thin(all_pts, cell_m)
        n = int(pts.shape[0])
        field = self._field(occupancy, pts, centre) if n >= cfg.min_points else None
        if field is None:
            few = n < cfg.min_points
            return unchanged(
                ScanMatchStatus.TOO_FEW_POINTS if few else ScanMatchStatus.NO_MAP, n_points=n
            )
        # Only the points on walls the map already holds are matched: a wall's unmapped
        # continuation would pull the frame along it toward the mapped end.
        near = self._near(field, pts, centre)
        n_near = int(near.sum())
        if n_near < max(cfg.min_points, cfg.min_overlap * n):
            return unchanged(ScanMatchStatus.LOW_OVERLAP, n_points=n)
        pts = pts[near]
        scores, yaws, offsets, res = self._scores(field, pts, centre)
        # Second pass: only the points within one sigma of a wall where the first pass
        # put the frame (a wall's unmapped neighbour 5-10 cm away -- a corner's other
        # side, furniture beside a wall -- would pull it off).
        i, j, k = np.unravel_index(int(np.argmax(scores)), scores.shape)
        c, s = math.cos(yaws[i]), math.sin(yaws[i])
        moved = (pts - centre) @ np.array([[c, s], [-s, c]]) + centre
        moved += np.array([offsets[k], offsets[j]]) * res
        close = self._near(field, moved, centre, within=1.0)
        if int(close.sum()) < cfg.min_points:
            return unchanged(ScanMatchStatus.LOW_OVERLAP, n_points=n)
        pts = pts[close]
        n_near = int(pts.shape[0])
        scores, yaws, offsets, res = self._scores(field, pts, centre)
        steps = offsets.size // 2
        before = float(scores[int(np.argmin(np.abs(yaws))), steps, steps])
        best = float(scores.max())
        d_x = d_y = d_yaw = 0.0
        if best - before < cfg.min_gain:
            status = ScanMatchStatus.NO_GAIN
        else:
            d_x, d_y, d_yaw = self._motion(scores, yaws, offsets.astype(np.float64) * res, best)
            moves = d_x != 0.0 or d_y != 0.0 or d_yaw != 0.0
            status = ScanMatchStatus.APPLIED if moves else ScanMatchStatus.UNCONSTRAINED
        if status is not ScanMatchStatus.APPLIED:
            return unchanged(status, n_points=n_near, before=before, best=best)
        # Rotate about the camera, then translate: x' = R (x - c) + c + d.
        c, s = math.cos(d_yaw), math.sin(d_yaw)
        rot = np.array([[c, -s], [s, c]])
        t = centre - rot @ centre + np.array([d_x, d_y])
        self.map_from_odom = planar_pose(float(t[0]), float(t[1]), d_yaw) @ self.map_from_odom
        self.applied += 1
        corrected = self._apply(observation)
        self._remember(all_pts @ rot.T + t, cell_m, centre + np.array([d_x, d_y]))
        return ScanMatchResult(
            corrected,
            ScanMatchStatus.APPLIED,
            delta_xy_m=(d_x, d_y),
            delta_yaw_rad=d_yaw,
            score_before=before,
            score_best=best,
            n_points=n_near,
        )

    # -- helpers ---------------------------------------------------------------------

    def _apply(self, observation: Observation) -> Observation:
        if self.applied == 0:
            return observation
        pose = self.map_from_odom @ observation.world_from_cam
        return replace(observation, world_from_cam=pose)

    def _motion(
        self,
        scores: NDArray[np.float64],
        yaws: NDArray[np.float64],
        shifts: NDArray[np.float64],
        best: float,
    ) -> tuple[float, float, float]:
        """The score-weighted mean motion, without the directions the scene leaves open.

        Where the weights spread along a direction (a corridor's axis, a single wall's
        length; for the rotation, a view with too little depth structure), by more than
        ``max_spread`` of the window, that direction is not corrected.
        """
        cfg = self.config
        w = np.exp((scores - best) / (cfg.temperature * best))
        w /= w.sum()
        wy = w.sum(axis=(1, 2))
        wyy = w.sum(axis=(0, 2))
        wxx = w.sum(axis=(0, 1))
        m_yaw, m_y, m_x = float(wy @ yaws), float(wyy @ shifts), float(wxx @ shifts)
        var_yaw = float(wy @ (yaws - m_yaw) ** 2)
        dy, dx = shifts[None, :, None] - m_y, shifts[None, None, :] - m_x
        cov = np.array(
            [[float((w * dx * dx).sum()), float((w * dx * dy).sum())],
             [float((w * dx * dy).sum()), float((w * dy * dy).sum())]]
        )  # fmt: skip
        limit_xy = cfg.max_spread * cfg.search_xy_m
        vals, vecs = np.linalg.eigh(cov)
        mean = np.array([m_x, m_y])
        for k in range(2):
            if math.sqrt(max(vals[k], 0.0)) > limit_xy:
                mean -= (vecs[:, k] @ mean) * vecs[:, k]
        if math.sqrt(var_yaw) > cfg.max_spread * math.radians(cfg.search_yaw_deg):
            m_yaw = 0.0
        g = cfg.gain
        return float(mean[0]) * g, float(mean[1]) * g, m_yaw * g

    def _thin(self, pts: NDArray[np.float64], cell_m: float) -> NDArray[np.float64]:
        """One point per map cell (the near wall's many pixels do not outvote the far
        one), evenly thinned to ``max_points``."""
        if pts.shape[0] == 0:
            return pts
        _, first = np.unique(_cell_keys(pts, cell_m), return_index=True)
        out = pts[np.sort(first)]
        cap = self.config.max_points
        if out.shape[0] > cap:
            out = out[np.linspace(0, out.shape[0] - 1, cap).round().astype(int)]
        return out

    def _remember(
        self, pts: NDArray[np.float64], cell_m: float, cam_xy: NDArray[np.float64]
    ) -> None:
        """Accumulate where in each cell the (corrected) wall points lie, and from where
        they were seen."""
        if pts.shape[0] == 0:
            return
        keys, inverse = np.unique(_cell_keys(pts, cell_m), return_inverse=True)
        inverse = inverse.reshape(-1)
        kx, ky = np.divmod(keys, _KEY_SPAN)
        x, y = pts[:, 0], pts[:, 1]
        view = _unit(pts - cam_xy)
        moments = [
            np.bincount(inverse, weights=w)
            for w in (x, y, x * x, x * y, y * y, view[:, 0], view[:, 1])
        ]
        cnt = np.bincount(inverse).astype(np.float64)
        sums = self._sums
        for j, key in enumerate(zip(kx.tolist(), (ky - _KEY_SPAN // 2).tolist())):
            add = [m[j] for m in moments] + [cnt[j]]
            acc = sums.get(key)
            if acc is None:
                sums[key] = add
            else:
                for i, v in enumerate(add):
                    acc[i] += v

    def _field(
        self, occupancy: OccupancyMap, pts: NDArray[np.float64], centre: NDArray[np.float64]
    ) -> _Field | None:
        """For each half-cell of the points' box (+ the window): the nearest wall's
        sub-cell position and line normal (zero where its points are not a line), as
        (wall_x, wall_y, normal_x, normal_y, origin, resolution); None without walls."""
        cfg = self.config
        spec = occupancy.spec
        cell = spec.cell_m
        pad = cfg.search_xy_m + 3.0 * cfg.sigma_m + cell
        lo = np.minimum(pts.min(axis=0), centre) - pad
        hi = np.maximum(pts.max(axis=0), centre) + pad
        origin_xy = np.asarray(spec.origin_xy_m, dtype=np.float64)
        c0 = np.maximum(np.floor((lo - origin_xy) / cell).astype(int), 0)
        c1 = np.minimum(np.ceil((hi - origin_xy) / cell).astype(int), [spec.cols, spec.rows])
        if np.any(c1 - c0 < 2):
            return None
        walls = occupancy.obstacle_hits[c0[1] : c1[1], c0[0] : c1[0]] >= cfg.min_hits
        if not walls.any():
            return None
        wr, wc = np.nonzero(walls)
        # Each wall cell's points' mean (its centre where no point was remembered).
        gx = origin_xy[0] + (c0[0] + wc) * cell
        gy = origin_xy[1] + (c0[1] + wr) * cell
        keys_x = np.floor((gx + 0.5 * cell) / cell).astype(np.int64)
        keys_y = np.floor((gy + 0.5 * cell) / cell).astype(np.int64)
        px, py = gx + 0.5 * cell, gy + 0.5 * cell
        nx, ny = np.zeros_like(px), np.zeros_like(px)
        vx, vy = np.zeros_like(px), np.zeros_like(px)
        for j, key in enumerate(zip(keys_x.tolist(), keys_y.tolist())):
            acc = self._sums.get(key)
            if acc is None:
                continue
            sx, sy, sxx, sxy, syy, sux, suy, k = acc
            px[j], py[j] = sx / k, sy / k
            vx[j], vy[j] = sux / k, suy / k
            if k >= 3:
                cxx, cxy, cyy = sxx / k - px[j] ** 2, sxy / k - px[j] * py[j], syy / k - py[j] ** 2
                # The points' line: its normal is the covariance's minor axis.
                half = 0.5 * (cxx - cyy)
                root = math.hypot(half, cxy)
                minor = 0.5 * (cxx + cyy) - root
                if root > 4.0 * max(minor, 0.0) and root > 1e-8:
                    angle = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)  # the major axis
                    nx[j], ny[j] = -math.sin(angle), math.cos(angle)
        from scipy import ndimage  # lazily: the mapping package imports no scipy.ndimage

        res = cell / 2.0
        origin = origin_xy + c0 * cell
        fine_shape = (2 * walls.shape[0], 2 * walls.shape[1])
        fr = np.clip(np.floor((py - origin[1]) / res).astype(int), 0, fine_shape[0] - 1)
        fc = np.clip(np.floor((px - origin[0]) / res).astype(int), 0, fine_shape[1] - 1)
        seeds = np.ones(fine_shape, bool)
        seeds[fr, fc] = False
        owner = np.full(fine_shape, -1, np.int64)
        owner[fr, fc] = np.arange(fr.size)
        _, (ir, ic) = ndimage.distance_transform_edt(seeds, return_indices=True)
        nearest = owner[ir, ic]
        return (
            px[nearest], py[nearest], nx[nearest], ny[nearest], vx[nearest], vy[nearest],
            origin, res,
        )  # fmt: skip

    def _scores(
        self,
        field: _Field,
        pts: NDArray[np.float64],
        centre: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], float]:
        """Mean likelihood of the points over the window: (yaws, dy, dx) scores."""
        cfg = self.config
        wall_x, wall_y, normal_x, normal_y, view_x, view_y, origin, res = field
        rows, cols = wall_x.shape
        half = 0.5 * self._cell_m
        view = _unit(pts - centre)
        steps = round(cfg.search_xy_m / res)
        offsets = np.arange(-steps, steps + 1)
        yaws = np.deg2rad(
            np.arange(-cfg.search_yaw_deg, cfg.search_yaw_deg + 1e-9, cfg.yaw_step_deg)
        )
        if not np.any(np.isclose(yaws, 0.0)):
            yaws = np.sort(np.append(yaws, 0.0))
        rel = pts - centre
        shift = offsets * res
        inv = -0.5 / cfg.sigma_m**2
        packed = np.stack([wall_x, wall_y, normal_x, normal_y, view_x, view_y], axis=-1)
        scores = np.empty((yaws.size, offsets.size, offsets.size))
        for i, yaw in enumerate(yaws):
            c, s = math.cos(yaw), math.sin(yaw)
            p = rel @ np.array([[c, s], [-s, c]]) + centre  # rotated about the camera
            qx = p[:, 0][:, None, None] + shift[None, None, :]
            qy = p[:, 1][:, None, None] + shift[None, :, None]
            rr = np.floor((qy - origin[1]) / res).astype(np.int64)
            cc = np.floor((qx - origin[0]) / res).astype(np.int64)
            ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
            rr, cc = np.clip(rr, 0, rows - 1), np.clip(cc, 0, cols - 1)
            w = packed[rr, cc]  # one gather: (n, k, k, 6)
            d2 = _distance2(qx, qy, w[..., 0], w[..., 1], w[..., 2], w[..., 3], half)
            # A wall seen from its other side (a thin wall's far face) is not this one.
            facing = view[:, 0, None, None] * w[..., 4] + view[:, 1, None, None] * w[..., 5] >= 0.0  # fmt: skip
            scores[i] = np.where(ok & facing, np.exp(inv * d2), 0.0).mean(axis=0)
        return scores, yaws, offsets, res

    def _near(
        self,
        field: _Field,
        pts: NDArray[np.float64],
        centre: NDArray[np.float64],
        within: float = 2.0,
    ) -> NDArray[np.bool_]:
        """Which points lie within ``within`` ``sigma_m`` of a mapped wall."""
        wall_x, wall_y, normal_x, normal_y, view_x, view_y, origin, res = field
        rows, cols = wall_x.shape
        rr = np.floor((pts[:, 1] - origin[1]) / res).astype(np.int64)
        cc = np.floor((pts[:, 0] - origin[0]) / res).astype(np.int64)
        ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        rr, cc = np.clip(rr, 0, rows - 1), np.clip(cc, 0, cols - 1)
        d2 = _distance2(
            pts[:, 0], pts[:, 1], wall_x[rr, cc], wall_y[rr, cc],
            normal_x[rr, cc], normal_y[rr, cc], 0.5 * self._cell_m,
        )  # fmt: skip
        view = _unit(pts - centre)
        facing = view[:, 0] * view_x[rr, cc] + view[:, 1] * view_y[rr, cc] >= 0.0
        return np.asarray(ok & facing & (d2 <= (within * self.config.sigma_m) ** 2))


_KEY_SPAN = 1 << 32
"""Cell keys: ``kx * _KEY_SPAN + (ky + _KEY_SPAN // 2)`` (any map within +-10^8 km)."""


def _cell_keys(pts: NDArray[np.float64], cell_m: float) -> NDArray[np.int64]:
    """One int64 key per point's cell (a bijection of the integer cell coordinates)."""
    cells = np.floor(pts / cell_m).astype(np.int64)
    return np.asarray(cells[:, 0] * _KEY_SPAN + (cells[:, 1] + _KEY_SPAN // 2))


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows scaled to unit length (zero rows stay zero)."""
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return np.asarray(np.divide(v, norm, out=np.zeros_like(v), where=norm > 1e-12))


def _distance2(
    qx: NDArray[np.float64],
    qy: NDArray[np.float64],
    wx: NDArray[np.float64],
    wy: NDArray[np.float64],
    nx: NDArray[np.float64],
    ny: NDArray[np.float64],
    half: float,
) -> NDArray[np.float64]:
    """Squared distance of points to walls: to the wall's line within its cell (beyond
    ``half`` along it, the overshoot counts too) where the wall has a line normal,
    else to its mean point."""
    dx, dy = qx - wx, qy - wy
    perp = dx * nx + dy * ny
    along = np.maximum(np.abs(dy * nx - dx * ny) - half, 0.0)
    line = (nx != 0.0) | (ny != 0.0)
    return np.asarray(np.where(line, perp * perp + along * along, dx * dx + dy * dy))
