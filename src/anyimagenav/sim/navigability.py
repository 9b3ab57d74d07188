"""Ground-truth navigability from the mesh: floor, body clearance, components, geodesics.

A point is navigable for a body (:class:`~anyimagenav.sim.base.AgentBodyConfig`)
when a downward ray from ``floor_z + max_climb_m`` finds floor within
``max_climb_m`` of ``floor_z`` *and* no geometry inside the body band
``[floor_z + max_climb_m, floor_z + height_m]`` comes closer than ``radius_m``
horizontally. The band geometry is clipped out of the mesh and flattened to a
sheet (:func:`flatten_obstacles`), so one exact closest-point query answers the horizontal
clearance for obstacles at any angle (tables on legs block the band, a shelf
above the body does not).

The 5 cm grid uses :class:`anyimagenav.mapping.grid.GridSpec`: cell
``(row, col)`` covers ``x in [ox + col c, ox + (col + 1) c)`` and
``y in [oy + row c, oy + (row + 1) c)``. Geodesic distances come from
scikit-fmm on the grid (first-order accurate: +- one cell), cached per goal
cell, and are never shorter than the straight line.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav._validate import as_array
from anyimagenav.errors import DegenerateInputError
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.sim.base import AgentBodyConfig
from anyimagenav.sim.scene import Scene

__all__ = [
    "Navigability",
    "clip_triangles_z",
    "detect_floor_z",
    "flatten_obstacles",
    "navigability_for",
]

# Projected triangles thinner than this become curtains along their edges.
_SLIVER_M = 0.02
# Half-height of the vertical curtains (metres in the flattened sheet).
_CURTAIN_HALF_M = 0.5
_GEODESIC_CACHE_SIZE = 64


def clip_triangles_z(tris: NDArray[np.float64], z: float, keep_above: bool) -> NDArray[np.float64]:
    """Clip (N, 3, 3) triangles by the plane ``Z = z``, keeping the part above (or below).

    Each triangle gives 0, 1 or 2 triangles (Sutherland-Hodgman on one plane).

    Returns:
        (M, 3, 3) triangles.
    """
    if tris.shape[0] == 0:
        return tris.reshape(0, 3, 3)
    sign = 1.0 if keep_above else -1.0
    d = sign * (tris[:, :, 2] - z)  # >= 0 inside
    inside = d >= 0
    count = inside.sum(axis=1)
    out = [tris[count == 3]]

    def cut(
        p: NDArray[np.float64],
        q: NDArray[np.float64],
        dp: NDArray[np.float64],
        dq: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        t = (dp / (dp - dq))[:, None]
        return p + (q - p) * t

    for want in (1, 2):
        sel = count == want
        if not sel.any():
            continue
        tr, dd, ins = tris[sel], d[sel], inside[sel]
        # Roll so the odd vertex (the lone inside one, or the lone outside one) comes first.
        k = np.argmax(ins, axis=1) if want == 1 else np.argmin(ins, axis=1)
        idx = (k[:, None] + np.arange(3)[None, :]) % 3
        tr = np.take_along_axis(tr, idx[:, :, None], axis=1)
        dd = np.take_along_axis(dd, idx, axis=1)
        a, b, c = tr[:, 0], tr[:, 1], tr[:, 2]
        ab = cut(a, b, dd[:, 0], dd[:, 1])
        ac = cut(a, c, dd[:, 0], dd[:, 2])
        if want == 1:
            out.append(np.stack([a, ab, ac], axis=1))
        else:
            out.append(np.stack([b, c, ac], axis=1))
            out.append(np.stack([b, ac, ab], axis=1))
    return np.concatenate(out, axis=0)


def flatten_obstacles(band: NDArray[np.float64]) -> NDArray[np.float64]:
    """Turn body-band triangles into a sheet whose 3-D distance from a point at
    ``z = 0`` is the exact horizontal distance to the band geometry.

    Each triangle is projected to ``z = 0``. A projection thinner than 2 cm
    (a wall seen from above is a segment) is replaced by vertical curtains
    along its edges (only the longest one for an exactly vertical triangle;
    duplicates removed), spanning ``z`` in [-0.5, 0.5] m: the distance from
    an outside point at ``z = 0`` to the curtains is its horizontal distance to
    the thin triangle, and Embree's closest-point queries stay exact (on
    extreme slivers they were off by up to 30 %).

    Args:
        band: (N, 3, 3) triangles.

    Returns:
        (M, 3, 3) triangles.
    """
    if band.shape[0] == 0:
        return band.reshape(0, 3, 3)
    xy = band[:, :, :2]
    e0, e1, e2 = xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 1], xy[:, 0] - xy[:, 2]
    area2 = np.abs(e0[:, 0] * (-e2[:, 1]) - e0[:, 1] * (-e2[:, 0]))
    longest = np.sqrt(np.maximum.reduce([(e * e).sum(axis=1) for e in (e0, e1, e2)]))
    thin = area2 < _SLIVER_M * np.maximum(longest, 1e-12)
    flat = np.zeros((int((~thin).sum()), 3, 3))
    flat[:, :, :2] = xy[~thin]
    out = [flat]
    if thin.any():
        t = xy[thin]
        # A vertical triangle projects to a segment: its longest edge covers the other
        # two. Thin but not degenerate projections keep all three edges.
        degenerate = area2[thin] < 1e-9 * np.maximum(longest[thin], 1e-12)
        segs = []
        lens = np.stack([(e * e).sum(axis=1) for e in (e0, e1, e2)], axis=1)[thin]
        k_long = np.argmax(lens, axis=1)
        ends = np.array([[0, 1], [1, 2], [2, 0]])
        rows = np.nonzero(degenerate)[0]
        segs.append(
            np.stack([t[rows, ends[k_long[rows], 0]], t[rows, ends[k_long[rows], 1]]], axis=1)
        )
        rows = np.nonzero(~degenerate)[0]
        for a_idx, b_idx in ends:
            segs.append(np.stack([t[rows, a_idx], t[rows, b_idx]], axis=1))
        seg = np.concatenate(segs, axis=0)  # (S, 2, 2)
        seg = seg[np.sum((seg[:, 1] - seg[:, 0]) ** 2, axis=1) > 1e-12]
        # Shared edges and the stacked rows of a finely tessellated wall project to
        # identical segments: keep one of each (endpoints sorted, 1 um grid).
        key = np.round(seg * 1e6).astype(np.int64)
        swap = (key[:, 0, 0] > key[:, 1, 0]) | (
            (key[:, 0, 0] == key[:, 1, 0]) & (key[:, 0, 1] > key[:, 1, 1])
        )
        key[swap] = key[swap][:, ::-1]
        k4 = key.reshape(-1, 4)
        order = np.lexsort(k4.T[::-1])
        sk = k4[order]
        new = np.ones(len(sk), dtype=bool)
        new[1:] = np.any(sk[1:] != sk[:-1], axis=1)
        seg = seg[np.sort(order[new])]
        a, b = seg[:, 0], seg[:, 1]
        h = _CURTAIN_HALF_M
        lo_a = np.column_stack([a, np.full(len(a), -h)])
        hi_a = np.column_stack([a, np.full(len(a), h)])
        lo_b = np.column_stack([b, np.full(len(b), -h)])
        hi_b = np.column_stack([b, np.full(len(b), h)])
        out.append(np.stack([lo_a, lo_b, hi_b], axis=1))
        out.append(np.stack([lo_a, hi_b, hi_a], axis=1))
    return np.concatenate(out, axis=0)


def detect_floor_z(vertices: NDArray[np.floating], triangles: NDArray[np.integer]) -> float:
    """Height of the main floor: the 2 cm height bin holding the most upward-facing area.

    Raises:
        DegenerateInputError: The mesh has no upward-facing triangles (no floor).
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(triangles)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    up = np.abs(n[:, 2]) > 0.95 * np.maximum(area2, 1e-30)
    if not up.any() or area2[up].sum() <= 0:
        raise DegenerateInputError(
            "the mesh has no horizontal surface to stand on (no floor); check the up axis"
        )
    z = tri[up, :, 2].mean(axis=1)
    w = area2[up]
    lo = float(z.min())
    bins = np.floor((z - lo) / 0.02).astype(np.int64)
    hist = np.bincount(bins, weights=w)
    best = int(np.argmax(hist))
    members = bins == best
    return float(np.average(z[members], weights=w[members]))


class Navigability:
    """Navigable cells, clearance and geodesic distances for one body on one floor.

    Build it with :func:`navigability_for` (cached on the scene).

    Args:
        scene: The scene.
        body: The agent's body.
        floor_z: Floor height to stand on (default: ``scene.floor_z``).
        cell_m: Grid cell size.

    Raises:
        DegenerateInputError: No floor cell at ``floor_z``.
    """

    def __init__(
        self,
        scene: Scene,
        body: AgentBodyConfig | None = None,
        floor_z: float | None = None,
        cell_m: float = 0.05,
    ) -> None:
        o3d = require("open3d", extra="core", purpose="navigability from a mesh")
        self.body = body if body is not None else AgentBodyConfig()
        self.floor_z = float(scene.floor_z if floor_z is None else floor_z)
        if not math.isfinite(self.floor_z):
            raise DegenerateInputError("floor_z must be finite")
        self._o3d = o3d
        verts = scene.vertices.astype(np.float64)
        tris = verts[scene.triangles]
        lo_z = self.floor_z + self.body.max_climb_m
        hi_z = self.floor_z + self.body.height_m
        zmin, zmax = tris[:, :, 2].min(axis=1), tris[:, :, 2].max(axis=1)
        cand = tris[(zmax >= lo_z) & (zmin <= hi_z)]
        band = clip_triangles_z(clip_triangles_z(cand, lo_z, True), hi_z, False)
        self._obstacles = None
        flat = flatten_obstacles(band)
        if flat.shape[0]:
            obs = o3d.t.geometry.RaycastingScene()
            obs.add_triangles(
                o3d.core.Tensor(flat.reshape(-1, 3).astype(np.float32)),
                o3d.core.Tensor(np.arange(flat.shape[0] * 3, dtype=np.uint32).reshape(-1, 3)),
            )
            self._obstacles = obs
        self._floor = o3d.t.geometry.RaycastingScene()
        self._floor.add_triangles(
            o3d.core.Tensor(scene.vertices), o3d.core.Tensor(scene.triangles.astype(np.uint32))
        )
        bmin, bmax = scene.bounds
        margin = 2 * cell_m
        cols = max(1, math.ceil((bmax[0] - bmin[0] + 2 * margin) / cell_m))
        rows = max(1, math.ceil((bmax[1] - bmin[1] + 2 * margin) / cell_m))
        self.spec = GridSpec(
            (float(bmin[0] - margin), float(bmin[1] - margin)), cell_m, (rows, cols)
        )
        rr, cc = np.mgrid[0:rows, 0:cols]
        centres = self.spec.cell_to_world(np.stack([rr.ravel(), cc.ravel()], axis=1))
        floor = self.floor_at(centres)
        has_floor = np.isfinite(floor)
        if not has_floor.any():
            raise DegenerateInputError(
                f"scene {scene.name!r} has no floor at z = {self.floor_z:.2f} m "
                "(no surface within max_climb_m under any grid cell)"
            )
        fits = np.zeros(centres.shape[0], dtype=bool)
        fits[has_floor] = self._fits(centres[has_floor])
        self.floor_height = floor.reshape(rows, cols)
        """(rows, cols) floor height per cell, NaN where there is no floor."""
        self.navigable = (has_floor & fits).reshape(rows, cols)
        """(rows, cols) bool: the body fits standing at the cell centre."""
        self._labels, self._n_labels = _label4(self.navigable)
        self._geodesic_cache: OrderedDict[tuple[int, int], NDArray[np.float64]] = OrderedDict()

    def _fits(self, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the body clears the band obstacles at (N, 2) points (exact).

        Distance is 1-Lipschitz: one query at the centre of a 4 x 4-cell block
        decides every point within ``L`` of it whose answer cannot change
        (``d - L >= r`` or ``d + L < r``); only the undecided points near
        obstacle boundaries are queried one by one.
        """
        radius = self.body.radius_m
        block = 4 * self.spec.cell_m
        ox, oy = self.spec.origin_xy_m
        bi = np.floor((pts[:, 0] - ox) / block).astype(np.int64)
        bj = np.floor((pts[:, 1] - oy) / block).astype(np.int64)
        keys, inverse = np.unique(np.stack([bi, bj], axis=1), axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        centres = np.stack(
            [ox + (keys[:, 0] + 0.5) * block, oy + (keys[:, 1] + 0.5) * block], axis=1
        )
        d_block = self.clearance(centres)[0][inverse]
        lip = np.hypot(pts[:, 0] - centres[inverse, 0], pts[:, 1] - centres[inverse, 1])
        fits: NDArray[np.bool_] = np.asarray(d_block - lip >= radius, dtype=bool)
        unsure = ~fits & (d_block + lip >= radius)
        if unsure.any():
            fits[unsure] = self.clearance(pts[unsure])[0] >= radius
        return fits

    # ------------------------------------------------------------------ point queries
    def floor_at(self, xy: ArrayLike) -> NDArray[np.float64]:
        """(N,) floor height under (N, 2) points, NaN where none lies within ``max_climb_m``."""
        pts = as_array("xy", xy, (None, 2))
        n = pts.shape[0]
        top = self.floor_z + self.body.max_climb_m
        rays = np.zeros((n, 6), dtype=np.float32)
        rays[:, 0:2] = pts
        rays[:, 2] = top
        rays[:, 5] = -1.0
        hit = self._floor.cast_rays(self._o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().astype(np.float64)
        z = top - t
        ok = np.isfinite(t) & (z >= self.floor_z - self.body.max_climb_m)
        return np.where(ok, z, np.nan)

    def clearance(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Horizontal distance from (N, 2) points to the nearest body-band obstacle.

        Returns:
            ``(distance (N,), closest_xy (N, 2))``; ``inf`` and NaN when the band is empty.
        """
        pts = as_array("xy", xy, (None, 2))
        n = pts.shape[0]
        if self._obstacles is None or n == 0:
            return np.full(n, np.inf), np.full((n, 2), np.nan)
        q = np.empty((n, 3), dtype=np.float32)
        q[:, :2] = pts
        q[:, 2] = 0.0
        res = self._obstacles.compute_closest_points(self._o3d.core.Tensor(q))
        cp = res["points"].numpy().astype(np.float64)[:, :2]
        dist = np.hypot(cp[:, 0] - pts[:, 0], cp[:, 1] - pts[:, 1])
        return dist, cp

    def is_navigable(self, xy: ArrayLike) -> bool:
        """Whether the body fits standing at one (2,) point (exact, not grid-rounded)."""
        p = as_array("xy", xy, (2,))[None, :]
        if not np.isfinite(self.floor_at(p)[0]):
            return False
        return bool(self.clearance(p)[0][0] >= self.body.radius_m)

    # ------------------------------------------------------------------ grid queries
    def cell_of(self, xy: ArrayLike) -> tuple[int, int] | None:
        """Grid cell of a (2,) point, or None outside the grid."""
        rc = self.spec.world_to_cell(as_array("xy", xy, (2,)))
        if not bool(self.spec.contains(rc)):
            return None
        return int(rc[0]), int(rc[1])

    def navigable_cell_near(self, xy: ArrayLike, max_cells: int = 2) -> tuple[int, int] | None:
        """The navigable cell nearest to ``xy`` within ``max_cells`` cells, or None."""
        p = as_array("xy", xy, (2,))
        rc = self.spec.world_to_cell(p)
        best: tuple[float, tuple[int, int]] | None = None
        for dr in range(-max_cells, max_cells + 1):
            for dc in range(-max_cells, max_cells + 1):
                r, c = int(rc[0]) + dr, int(rc[1]) + dc
                if 0 <= r < self.spec.rows and 0 <= c < self.spec.cols and self.navigable[r, c]:
                    d = float(np.linalg.norm(self.spec.cell_to_world(np.array([r, c])) - p))
                    if best is None or d < best[0]:
                        best = (d, (r, c))
        return None if best is None else best[1]

    def component_mask(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """(rows, cols) cells 4-connected to the navigable cell nearest ``xy`` (all False if none)."""
        cell = self.navigable_cell_near(xy)
        if cell is None:
            return np.zeros(self.spec.shape, dtype=bool)
        return np.asarray(self._labels == self._labels[cell], dtype=bool)

    def largest_component(self) -> NDArray[np.bool_]:
        """(rows, cols) cells of the largest 4-connected navigable component."""
        if self._n_labels == 0:
            return np.zeros(self.spec.shape, dtype=bool)
        counts = np.bincount(self._labels.ravel())
        counts[0] = 0
        return np.asarray(self._labels == int(np.argmax(counts)), dtype=bool)

    def cells_in_polygon(self, polygon_xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(rows, cols) cells whose centre lies inside a simple polygon."""
        cv2 = require("cv2", extra="core", purpose="polygon rasterisation")
        ox, oy = self.spec.origin_xy_m
        pts = np.stack(
            [
                (polygon_xy[:, 0] - ox) / self.spec.cell_m - 0.5,
                (polygon_xy[:, 1] - oy) / self.spec.cell_m - 0.5,
            ],
            axis=1,
        )
        mask = np.zeros(self.spec.shape, dtype=np.uint8)
        cv2.fillPoly(mask, [np.round(pts * 16).astype(np.int32)], 1, shift=4)
        return mask.astype(bool)

    def geodesic_field(self, goal_xy: ArrayLike) -> NDArray[np.float64]:
        """(rows, cols) geodesic distance in metres from the goal's cell, ``inf`` where
        unreachable (cached per goal cell).

        Raises:
            DegenerateInputError: No navigable cell within two cells of the goal.
        """
        cell = self.navigable_cell_near(goal_xy)
        if cell is None:
            raise DegenerateInputError(f"goal {np.asarray(goal_xy).tolist()} is not navigable")
        cached = self._geodesic_cache.get(cell)
        if cached is not None:
            self._geodesic_cache.move_to_end(cell)
            return cached
        field = _fmm_distance(self.navigable, cell, self._labels, self.spec.cell_m)
        self._geodesic_cache[cell] = field
        if len(self._geodesic_cache) > _GEODESIC_CACHE_SIZE:
            self._geodesic_cache.popitem(last=False)
        return field

    def geodesic_distance_m(self, a_xy: ArrayLike, b_xy: ArrayLike) -> float:
        """Shortest navigable path length from ``a`` to ``b`` (``inf`` if unreachable or
        off the navigable area), never shorter than the straight line."""
        a = as_array("a_xy", a_xy, (2,))
        b = as_array("b_xy", b_xy, (2,))
        ca, cb = self.navigable_cell_near(a), self.navigable_cell_near(b)
        if ca is None or cb is None:
            return math.inf
        if self._labels[ca] != self._labels[cb]:
            return math.inf
        d = float(self.geodesic_field(b)[ca])
        return max(d, float(np.linalg.norm(a - b)))

    def shortest_path(self, a_xy: ArrayLike, b_xy: ArrayLike) -> NDArray[np.float64]:
        """A shortest navigable path from ``a`` to ``b`` as (N, 2) world points.

        Steepest descent on the FMM field over the 8 neighbours of each cell,
        from ``a``'s cell to ``b``'s, with the exact end points prepended and
        appended. Empty (0, 2) when ``b`` is unreachable from ``a``.
        """
        a = as_array("a_xy", a_xy, (2,))
        b = as_array("b_xy", b_xy, (2,))
        ca, cb = self.navigable_cell_near(a), self.navigable_cell_near(b)
        if ca is None or cb is None or self._labels[ca] != self._labels[cb]:
            return np.zeros((0, 2))
        field = self.geodesic_field(b)
        cells = [ca]
        cur = ca
        rows, cols = self.spec.shape
        for _ in range(rows * cols):
            if cur == cb:
                break
            best, best_v = cur, field[cur]
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    r, c = cur[0] + dr, cur[1] + dc
                    if (dr or dc) and 0 <= r < rows and 0 <= c < cols and field[r, c] < best_v:
                        best, best_v = (r, c), field[r, c]
            if best == cur:
                break  # a local minimum of the discrete field next to the goal cell
            cur = best
            cells.append(cur)
        pts = self.spec.cell_to_world(np.asarray(cells))
        out: NDArray[np.float64] = np.vstack([a[None], pts, b[None]])
        return out

    def sample_cells(
        self, rng: np.random.Generator, mask: NDArray[np.bool_], n: int
    ) -> NDArray[np.float64]:
        """(n, 2) world centres of cells drawn uniformly (with replacement) from ``mask``.

        Raises:
            DegenerateInputError: ``mask`` is empty.
        """
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            raise DegenerateInputError("no navigable cell to sample from")
        k = rng.integers(0, rows.size, n)
        out: NDArray[np.float64] = self.spec.cell_to_world(np.stack([rows[k], cols[k]], axis=1))
        return out


def _label4(mask: NDArray[np.bool_]) -> tuple[NDArray[np.int32], int]:
    ndimage = require("scipy.ndimage", extra="core", purpose="connected components")
    labels, n = ndimage.label(mask, structure=np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]]))
    return labels.astype(np.int32), int(n)


def _fmm_distance(
    navigable: NDArray[np.bool_], goal: tuple[int, int], labels: NDArray[np.int32], cell_m: float
) -> NDArray[np.float64]:
    """FMM distance (metres) from ``goal`` over the goal's component, inf elsewhere.

    Validated before scikit-fmm sees it: it raises one misleading "no zero
    contour" ValueError for a fully masked array or a masked source.
    """
    skfmm = require("skfmm", extra="core", purpose="geodesic distances")
    comp = labels == labels[goal]
    out = np.full(navigable.shape, np.inf)
    if comp.sum() <= 1:
        out[goal] = 0.0
        return out
    rows, cols = np.nonzero(comp)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    # Crop to the component's bounding box (plus a masked border) for speed.
    sub = comp[r0:r1, c0:c1]
    phi = np.ones(sub.shape)
    phi[goal[0] - r0, goal[1] - c0] = 0.0
    dist = skfmm.distance(np.ma.MaskedArray(phi, mask=~sub), dx=cell_m)
    vals = np.ma.filled(dist, np.inf).astype(np.float64)
    vals[~sub] = np.inf
    out[r0:r1, c0:c1] = vals
    return out


def navigability_for(
    scene: Scene, body: AgentBodyConfig, floor_z: float | None = None, cell_m: float = 0.05
) -> Navigability:
    """The (cached) :class:`Navigability` of ``scene`` for ``body`` on ``floor_z``."""
    fz = scene.floor_z if floor_z is None else float(floor_z)
    key: tuple[Any, ...] = ("navigability", body, round(fz, 2), cell_m)
    nav = scene.cache.get(key)
    if nav is None:
        nav = Navigability(scene, body, fz, cell_m)
        scene.cache[key] = nav
    assert isinstance(nav, Navigability)
    return nav
