"""The bird's-eye-view grid: one :class:`GridSpec` maps world (x, y) to cells.

Convention (binding for every map in the library):

- ``origin_xy_m`` is the world ``(x, y)`` of the *corner* of cell ``(0, 0)``
  (its minimum-x, minimum-y corner).
- ``row = floor((y - oy) / cell_m)``, ``col = floor((x - ox) / cell_m)``:
  rows grow with world +Y, columns with world +X. There is no hidden flip.
  An array indexed ``grid[row, col]`` shown with ``imshow`` therefore has
  world +Y pointing *down* the screen; :func:`anyimagenav.mapping.draw_map`
  flips it so north (+Y) is up.
- The centre of cell ``(r, c)`` is ``(ox + (c + 0.5) cell_m, oy + (r + 0.5) cell_m)``.

Maps grow by whole cells, so a grown grid keeps every old cell centre exactly
(:meth:`GridSpec.grown`, :meth:`GridSpec.offset_of`, :func:`embed`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array
from anyimagenav.errors import ConfigError, MapBoundsError, ShapeError

__all__ = ["MAX_GRID_CELLS", "GridSpec", "embed"]

MAX_GRID_CELLS = 100_000_000
"""Most cells any grid may have (10,000 x 10,000: 500 m square at 5 cm cells, ~0.1 GB
per bool layer). A request beyond it is a bad pose or point, not a building."""


@dataclass(frozen=True, slots=True)
class GridSpec:
    """A regular ground-plane grid of ``shape = (rows, cols)`` square cells.

    Example:
        >>> spec = GridSpec((-1.0, -2.0), 0.5, (8, 4))
        >>> spec.world_to_cell([[0.1, 0.1]]).tolist()   # x=0.1 -> col 2, y=0.1 -> row 4
        [[4, 2]]
    """

    origin_xy_m: tuple[float, float]
    """World (x, y) in metres of the corner of cell (0, 0) (minimum x and y)."""
    cell_m: float = 0.05
    """Cell edge length in metres (5 cm, as SemExp and VLFM use)."""
    shape: tuple[int, int] = (480, 480)
    """(rows, cols); rows run along world +Y, columns along world +X. 480 x 480 = 24 m."""

    def __post_init__(self) -> None:
        try:
            ox, oy = (float(v) for v in self.origin_xy_m)
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"GridSpec.origin_xy_m must be two numbers, got {self.origin_xy_m!r}"
            ) from exc
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ConfigError(f"GridSpec.origin_xy_m must be finite, got {self.origin_xy_m!r}")
        if not (math.isfinite(self.cell_m) and self.cell_m > 0):
            raise ConfigError(f"GridSpec.cell_m must be finite and > 0, got {self.cell_m}")
        try:
            rows, cols = (int(v) for v in self.shape)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"GridSpec.shape must be (rows, cols), got {self.shape!r}") from exc
        if rows <= 0 or cols <= 0 or (rows, cols) != tuple(self.shape):
            raise ConfigError(f"GridSpec.shape must be two positive integers, got {self.shape!r}")
        if rows * cols > MAX_GRID_CELLS:
            raise ConfigError(
                f"GridSpec.shape {rows} x {cols} has {rows * cols:.3g} cells, more than the "
                f"{MAX_GRID_CELLS:.3g} any map may hold ({math.sqrt(MAX_GRID_CELLS) * self.cell_m:.0f} m "
                "square at this cell size): a pose or point far outside the scene?"
            )
        object.__setattr__(self, "origin_xy_m", (ox, oy))
        object.__setattr__(self, "cell_m", float(self.cell_m))
        object.__setattr__(self, "shape", (rows, cols))

    # ------------------------------------------------------------------ construction
    @classmethod
    def centered_at(cls, xy_m: ArrayLike, size_m: float, cell_m: float = 0.05) -> GridSpec:
        """A square grid of side ``size_m`` whose centre is ``xy_m``.

        The number of cells is ``ceil(size_m / cell_m)``, at least 1.

        Raises:
            ConfigError: ``size_m`` or ``cell_m`` not positive and finite.
            ShapeError / DegenerateInputError: ``xy_m`` is not a finite (2,) vector.
        """
        centre = as_array("xy_m", xy_m, (2,))
        if not (math.isfinite(size_m) and size_m > 0):
            raise ConfigError(f"size_m must be finite and > 0, got {size_m}")
        if not (math.isfinite(cell_m) and cell_m > 0):
            raise ConfigError(f"cell_m must be finite and > 0, got {cell_m}")
        n = max(1, math.ceil(size_m / cell_m - 1e-9))
        half = n * cell_m / 2.0
        return cls((float(centre[0] - half), float(centre[1] - half)), cell_m, (n, n))

    # ------------------------------------------------------------------ geometry
    @property
    def rows(self) -> int:
        """Number of rows (along world +Y)."""
        return self.shape[0]

    @property
    def cols(self) -> int:
        """Number of columns (along world +X)."""
        return self.shape[1]

    @property
    def bounds_xy_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the covered area in metres."""
        ox, oy = self.origin_xy_m
        return (ox, ox + self.cols * self.cell_m, oy, oy + self.rows * self.cell_m)

    def world_to_cell(self, xy_m: ArrayLike) -> NDArray[np.int64]:
        """Cells containing world points (cells may lie outside the grid; see :meth:`contains`).

        Args:
            xy_m: (N, 2) or (2,) world ``(x, y)`` in metres.

        Returns:
            (N, 2) or (2,) int64 ``(row, col)``: ``row = floor((y - oy)/cell_m)``,
            ``col = floor((x - ox)/cell_m)``.

        Raises:
            ShapeError: Not (N, 2) or (2,).
            DegenerateInputError: Non-finite coordinates.
        """
        pts, single = _as_pairs("xy_m", xy_m)
        ox, oy = self.origin_xy_m
        out = np.empty(pts.shape, dtype=np.int64)
        out[:, 0] = np.floor((pts[:, 1] - oy) / self.cell_m)
        out[:, 1] = np.floor((pts[:, 0] - ox) / self.cell_m)
        return out[0] if single else out

    def cell_to_world(self, rc: ArrayLike) -> NDArray[np.float64]:
        """World ``(x, y)`` of cell centres.

        Args:
            rc: (N, 2) or (2,) ``(row, col)`` (integers; fractional values are
                interpolated linearly, so ``rc - 0.5`` gives corners).

        Returns:
            (N, 2) or (2,) float64 ``(x, y)`` in metres.
        """
        cells, single = _as_pairs("rc", rc)
        ox, oy = self.origin_xy_m
        out = np.empty(cells.shape)
        out[:, 0] = ox + (cells[:, 1] + 0.5) * self.cell_m
        out[:, 1] = oy + (cells[:, 0] + 0.5) * self.cell_m
        return out[0] if single else out

    def contains(self, rc: ArrayLike) -> NDArray[np.bool_]:
        """(N,) (or scalar) whether ``(row, col)`` cells lie inside the grid."""
        cells, single = _as_pairs("rc", rc)
        inside = (
            (cells[:, 0] >= 0)
            & (cells[:, 0] < self.rows)
            & (cells[:, 1] >= 0)
            & (cells[:, 1] < self.cols)
        )
        return inside[0] if single else inside

    def contains_xy(self, xy_m: ArrayLike) -> NDArray[np.bool_]:
        """(N,) (or scalar) whether world points fall inside the grid."""
        cells = self.world_to_cell(xy_m)
        return self.contains(cells)

    # ------------------------------------------------------------------ growing
    def grown(
        self, before_rows: int, after_rows: int, before_cols: int, after_cols: int
    ) -> GridSpec:
        """The grid padded by whole cells on each side (negative values crop).

        Args:
            before_rows: Rows added below row 0 (toward -Y).
            after_rows: Rows added after the last row (toward +Y).
            before_cols: Columns added before column 0 (toward -X).
            after_cols: Columns added after the last column (toward +X).
        """
        ox, oy = self.origin_xy_m
        return GridSpec(
            (ox - before_cols * self.cell_m, oy - before_rows * self.cell_m),
            self.cell_m,
            (self.rows + before_rows + after_rows, self.cols + before_cols + after_cols),
        )

    def grown_to_contain(
        self,
        xy_m: ArrayLike,
        margin_m: float,
        chunk_m: float = 4.0,
        max_extent_m: float | None = None,
    ) -> GridSpec:
        """The smallest grid grown in ``chunk_m`` steps that holds ``xy_m`` +- ``margin_m``.

        Returns ``self`` when nothing needs to grow, so callers can test ``is``.

        Args:
            xy_m: (N, 2) or (2,) world points that must be inside.
            margin_m: Clearance from every point to the grid border.
            chunk_m: Growth granularity (fewer, larger reallocations).
            max_extent_m: Longest side the grown grid may have (None: only the global
                :data:`MAX_GRID_CELLS` cap).

        Raises:
            MapBoundsError: The grown grid would be longer than ``max_extent_m``.
        """
        pts, _ = _as_pairs("xy_m", xy_m)
        if not (math.isfinite(margin_m) and margin_m >= 0):
            raise ConfigError(f"margin_m must be finite and >= 0, got {margin_m}")
        if not (math.isfinite(chunk_m) and chunk_m > 0):
            raise ConfigError(f"chunk_m must be finite and > 0, got {chunk_m}")
        x0, x1, y0, y1 = self.bounds_xy_m
        chunk = max(1, math.ceil(chunk_m / self.cell_m))

        def pad(need_m: float) -> int:
            if need_m <= 0:
                return 0
            return math.ceil(need_m / self.cell_m / chunk) * chunk

        b_c = pad(x0 - (float(pts[:, 0].min()) - margin_m))
        a_c = pad(float(pts[:, 0].max()) + margin_m - x1)
        b_r = pad(y0 - (float(pts[:, 1].min()) - margin_m))
        a_r = pad(float(pts[:, 1].max()) + margin_m - y1)
        if b_c == a_c == b_r == a_r == 0:
            return self
        side_m = max(self.rows + b_r + a_r, self.cols + b_c + a_c) * self.cell_m
        if max_extent_m is not None and side_m > max_extent_m:
            far = pts[np.argmax(np.abs(pts - np.array([(x0 + x1) / 2, (y0 + y1) / 2])).max(axis=1))]
            raise MapBoundsError(
                f"the point ({far[0]:.4g}, {far[1]:.4g}) m would grow the map to {side_m:.4g} m, "
                f"beyond its max_extent_m = {max_extent_m:g} m (the map covers x "
                f"{x0:.4g}..{x1:.4g}, y {y0:.4g}..{y1:.4g}): a wrong pose or estimate?"
            )
        return self.grown(b_r, a_r, b_c, a_c)

    def recentered(self, xy_m: ArrayLike) -> GridSpec:
        """The same-shape grid moved by whole cells so ``xy_m`` is (nearly) at its centre.

        The result stays aligned with ``self`` (use :func:`embed` to move maps over),
        so a robot-centric rolling window keeps every cell centre where it was.
        """
        centre = as_array("xy_m", xy_m, (2,))
        here = self.world_to_cell(centre)
        d_row = int(here[0]) - self.rows // 2
        d_col = int(here[1]) - self.cols // 2
        ox, oy = self.origin_xy_m
        return GridSpec(
            (ox + d_col * self.cell_m, oy + d_row * self.cell_m), self.cell_m, self.shape
        )

    def offset_of(self, other: GridSpec) -> tuple[int, int]:
        """``(row, col)`` of ``other``'s cell (0, 0) in this grid.

        Raises:
            ConfigError: Cell sizes differ or the origins are not a whole number
                of cells apart (the grids are not aligned).
        """
        if not math.isclose(self.cell_m, other.cell_m, rel_tol=1e-9):
            raise ConfigError(f"grids differ in cell_m: {self.cell_m} vs {other.cell_m}")
        d_col = (other.origin_xy_m[0] - self.origin_xy_m[0]) / self.cell_m
        d_row = (other.origin_xy_m[1] - self.origin_xy_m[1]) / self.cell_m
        r, c = round(d_row), round(d_col)
        if abs(d_row - r) > 1e-6 or abs(d_col - c) > 1e-6:
            raise ConfigError("grids are not aligned: origins differ by a fraction of a cell")
        return int(r), int(c)


def embed(
    array: NDArray[np.generic], src: GridSpec, dst: GridSpec, fill: float | bool = 0
) -> NDArray[np.generic]:
    """Copy a map on grid ``src`` into a new array on the aligned grid ``dst``.

    Cells of ``dst`` outside ``src`` get ``fill``; cells of ``src`` outside
    ``dst`` are dropped.

    Args:
        array: (rows, cols, ...) array on ``src``.
        src: Grid of ``array``.
        dst: Target grid (same ``cell_m``, origins a whole number of cells apart).
        fill: Value for cells not covered by ``src``.

    Returns:
        (dst.rows, dst.cols, ...) array of ``array``'s dtype.

    Raises:
        ShapeError: ``array`` does not match ``src.shape``.
        ConfigError: The grids are not aligned.
    """
    if array.shape[:2] != src.shape:
        raise ShapeError("array", f"leading shape {src.shape} (from src)", array.shape)
    r0, c0 = dst.offset_of(src)
    out = np.full(dst.shape + array.shape[2:], fill, dtype=array.dtype)
    rs0, cs0 = max(0, -r0), max(0, -c0)
    rd0, cd0 = max(0, r0), max(0, c0)
    nr = min(src.rows - rs0, dst.rows - rd0)
    nc = min(src.cols - cs0, dst.cols - cd0)
    if nr > 0 and nc > 0:
        out[rd0 : rd0 + nr, cd0 : cd0 + nc] = array[rs0 : rs0 + nr, cs0 : cs0 + nc]
    return out


def _as_pairs(name: str, value: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    try:
        ndim = np.ndim(value)
    except ValueError:  # ragged nested sequences; as_array reports them
        ndim = 2
    if ndim == 1:
        return as_array(name, value, (2,))[None, :], True
    return as_array(name, value, (None, 2)), False
