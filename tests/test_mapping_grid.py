"""GridSpec: the world <-> cell convention, axis flips, growth and embedding."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.mapping import GridSpec, embed


def test_world_to_cell_axis_convention() -> None:
    spec = GridSpec((-1.0, -2.0), 0.5, (8, 4))
    # +X moves along columns only, +Y along rows only: no hidden flip.
    base = spec.world_to_cell([0.1, 0.1])
    assert base.tolist() == [4, 2]
    assert spec.world_to_cell([0.6, 0.1]).tolist() == [4, 3]  # x + 0.5 -> col + 1
    assert spec.world_to_cell([0.1, 0.6]).tolist() == [5, 2]  # y + 0.5 -> row + 1
    # The corner of cell (0, 0) is the origin; just below it is cell -1.
    assert spec.world_to_cell([-1.0, -2.0]).tolist() == [0, 0]
    assert spec.world_to_cell([-1.0 - 1e-9, -2.0 - 1e-9]).tolist() == [-1, -1]


def test_cell_to_world_centres_and_batch() -> None:
    spec = GridSpec((10.0, 20.0), 0.05, (3, 5))
    xy = spec.cell_to_world(np.array([[0, 0], [2, 4]]))
    np.testing.assert_allclose(xy, [[10.025, 20.025], [10.225, 20.125]])
    assert xy.shape == (2, 2)


def test_contains() -> None:
    spec = GridSpec((0.0, 0.0), 1.0, (2, 3))
    rc = np.array([[0, 0], [1, 2], [2, 0], [0, 3], [-1, 0]])
    assert spec.contains(rc).tolist() == [True, True, False, False, False]
    assert bool(spec.contains_xy([2.5, 1.5]))
    assert not bool(spec.contains_xy([3.5, 1.5]))
    assert spec.bounds_xy_m == (0.0, 3.0, 0.0, 2.0)


@given(
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.integers(0, 399),
    st.integers(0, 399),
)
def test_round_trip_cell_centre(ox: float, oy: float, r: int, c: int) -> None:
    spec = GridSpec((ox, oy), 0.05, (400, 400))
    xy = spec.cell_to_world([r, c])
    assert spec.world_to_cell(xy).tolist() == [r, c]


def test_centered_at() -> None:
    spec = GridSpec.centered_at([3.0, -1.0], 24.0, 0.05)
    assert spec.shape == (480, 480)
    np.testing.assert_allclose(spec.origin_xy_m, (-9.0, -13.0))
    assert spec.world_to_cell([3.0, -1.0]).tolist() == [240, 240]


def test_grown_keeps_cell_centres_and_embed() -> None:
    spec = GridSpec((0.0, 0.0), 0.5, (2, 3))
    big = spec.grown(1, 2, 3, 0)
    assert big.shape == (5, 6)
    assert big.offset_of(spec) == (1, 3)
    np.testing.assert_allclose(big.cell_to_world([1, 3]), spec.cell_to_world([0, 0]))
    a = np.arange(6).reshape(2, 3)
    out = embed(a, spec, big, fill=-1)
    assert out[1:3, 3:6].tolist() == a.tolist()
    assert (out == -1).sum() == 30 - 6
    # Cropping back recovers the array.
    np.testing.assert_array_equal(embed(out, big, spec, fill=-7), a)


def test_grown_to_contain() -> None:
    spec = GridSpec((0.0, 0.0), 0.1, (10, 10))
    assert spec.grown_to_contain([0.5, 0.5], 0.2) is spec
    new = spec.grown_to_contain([1.2, 0.5], 0.0, chunk_m=1.0)
    assert new.shape == (10, 20) and new.origin_xy_m == (0.0, 0.0)
    new = spec.grown_to_contain([-0.05, 0.5], 0.0, chunk_m=1.0)
    assert new.shape == (10, 20)
    np.testing.assert_allclose(new.origin_xy_m, (-1.0, 0.0))
    assert bool(new.contains_xy([-0.05, 0.5]))


def test_offset_of_rejects_unaligned() -> None:
    a = GridSpec((0.0, 0.0), 0.1, (3, 3))
    with pytest.raises(ConfigError, match="aligned"):
        a.offset_of(GridSpec((0.05, 0.0), 0.1, (3, 3)))
    with pytest.raises(ConfigError, match="cell_m"):
        a.offset_of(GridSpec((0.0, 0.0), 0.2, (3, 3)))


def test_bad_inputs() -> None:
    with pytest.raises(ConfigError):
        GridSpec((0.0, 0.0), 0.0, (3, 3))
    with pytest.raises(ConfigError):
        GridSpec((0.0, float("nan")), 0.1, (3, 3))
    with pytest.raises(ConfigError):
        GridSpec((0.0, 0.0), 0.1, (0, 3))
    spec = GridSpec((0.0, 0.0), 0.1, (3, 3))
    with pytest.raises(ShapeError, match="xy_m"):
        spec.world_to_cell(np.zeros((4, 3)))
    with pytest.raises(DegenerateInputError, match="xy_m"):
        spec.world_to_cell([[np.nan, 0.0]])
    with pytest.raises(ShapeError, match="array"):
        embed(np.zeros((2, 2)), spec, spec)


def test_recentered_rolling_window() -> None:
    spec = GridSpec((0.0, 0.0), 0.5, (4, 6))
    moved = spec.recentered([10.1, -3.2])
    assert moved.shape == spec.shape
    assert moved.world_to_cell([10.1, -3.2]).tolist() == [2, 3]
    r, c = moved.offset_of(spec)  # still aligned: a whole number of cells apart
    assert (r, c) == (9, -17)  # origin moved by (-9, +17) cells
    a = np.arange(24.0).reshape(4, 6)
    back = embed(
        embed(a, spec, spec.recentered([1.6, 1.1]), np.nan), spec.recentered([1.6, 1.1]), spec
    )
    np.testing.assert_array_equal(back, a)
