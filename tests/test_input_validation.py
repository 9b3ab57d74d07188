"""Bad input gets the library's own errors, never NaN or a raw numpy error (issue 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import (
    AnyImageNavError,
    ConfigError,
    DegenerateInputError,
    MapBoundsError,
    ShapeError,
)
from anyimagenav.geometry.sim3 import umeyama
from anyimagenav.geometry.transforms import rot_x, rot_y, rot_z, wrap_angle
from anyimagenav.mapping import GridSpec, OccupancyMap, OccupancyMapConfig
from anyimagenav.mapping.grid import MAX_GRID_CELLS
from anyimagenav.types import CameraIntrinsics, Observation


def test_intrinsics_need_whole_pixel_sizes_and_numbers() -> None:
    with pytest.raises(ConfigError, match=r"width must be a whole number of pixels, got 64\.5"):
        CameraIntrinsics(fx=50, fy=50, cx=32, cy=32, width=64.5, height=64)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="height must be a whole number"):
        CameraIntrinsics(fx=50, fy=50, cx=32, cy=32, width=64, height="64")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="fx must be a real number, got 'a'"):
        CameraIntrinsics(fx="a", fy=50, cx=32, cy=32, width=64, height=64)  # type: ignore[arg-type]
    k = CameraIntrinsics(fx=50, fy=50, cx=32, cy=32, width=64.0, height=np.int64(48))  # type: ignore[arg-type]
    assert (k.width, k.height) == (64, 48) and type(k.width) is int and type(k.height) is int


@pytest.mark.parametrize("fn", [rot_x, rot_y, rot_z])
def test_rotations_refuse_non_finite_and_non_numbers(fn) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(DegenerateInputError, match="angle_rad must be finite"):
        fn(float("nan"))
    with pytest.raises(ShapeError, match="angle_rad"):
        fn("north")
    np.testing.assert_allclose(fn(0.0), np.eye(3))


def test_wrap_angle_refuses_non_finite() -> None:
    with pytest.raises(DegenerateInputError):
        wrap_angle(float("inf"))
    with pytest.raises(DegenerateInputError):
        wrap_angle(np.array([0.0, float("nan")]))
    with pytest.raises(ShapeError):
        wrap_angle("3")  # type: ignore[arg-type]
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    np.testing.assert_allclose(wrap_angle(np.array([0.0, 2 * math.pi + 0.5])), [0.0, 0.5])


def test_umeyama_far_from_the_origin() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(12, 3))
    angle = 0.7
    r = rot_z(angle)
    # Offsets far beyond the spread lose digits in the data itself; keep them within 10x.
    for offset, unit in ((1e160, 1e159), (1e6, 1e5), (0.0, 1e-140)):
        x = src * unit + offset
        y = 2.5 * (x @ r.T) + np.array([3.0, -1.0, 2.0]) * unit
        sim = umeyama(x, y)
        assert math.isfinite(sim.scale)
        assert sim.scale == pytest.approx(2.5, rel=1e-9)
        np.testing.assert_allclose(sim.rotation, r, atol=1e-9)
        np.testing.assert_allclose(sim.apply_points(x), y, rtol=1e-9, atol=1e-9 * unit)
    rigid = umeyama(src, src @ r.T + 1.0, with_scale=False)
    assert rigid.scale == 1.0
    np.testing.assert_allclose(rigid.rotation, r, atol=1e-12)


def test_registry_names_must_be_strings() -> None:
    from anyimagenav.backends import registry

    with pytest.raises(ConfigError, match="backend name must be a string, got list"):
        registry.create(["handcrafted"])  # type: ignore[arg-type]


def test_planner_inputs() -> None:
    from anyimagenav.planning import SafeFMMPlanner

    spec = GridSpec((0.0, 0.0), 0.05, (40, 40))
    free = np.ones(spec.shape, dtype=bool)
    planner = SafeFMMPlanner()
    with pytest.raises(ShapeError, match="start_yaw_rad"):
        planner.plan(free, spec, (1.0, 1.0), "north", (1.5, 1.5), grid_kind="traversable")  # type: ignore[arg-type]
    with pytest.raises(DegenerateInputError, match="start_yaw_rad"):
        planner.plan(free, spec, (1.0, 1.0), float("nan"), (1.5, 1.5), grid_kind="traversable")
    with pytest.raises(ConfigError, match="downsample must be a whole number"):
        planner.distance_from(free, spec, (1.0, 1.0), grid_kind="traversable", downsample=1.5)  # type: ignore[arg-type]


def test_grids_are_capped() -> None:
    with pytest.raises(ConfigError, match="more than the"):
        GridSpec((0.0, 0.0), 0.05, (200_000, 200_000))
    spec = GridSpec((0.0, 0.0), 0.05, (100, 100))
    with pytest.raises(MapBoundsError, match=r"max_extent_m = 50 m"):
        spec.grown_to_contain([[1e4, 1e4]], 1.0, max_extent_m=50.0)
    assert MAX_GRID_CELLS == 100_000_000


def _frame(xy: tuple[float, float]) -> Observation:
    k = CameraIntrinsics.from_hfov(32, 32, 90.0)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    pose[:3, 3] = (xy[0], xy[1], 0.88)
    return Observation(
        rgb=np.zeros((32, 32, 3), np.uint8),
        depth_m=np.full((32, 32), 2.0, np.float32),
        world_from_cam=pose,
        intrinsics=k,
    )


def test_occupancy_update_far_away_raises_and_keeps_the_map() -> None:
    occ = OccupancyMap(OccupancyMapConfig())
    occ.update(_frame((0.0, 0.0)))
    before = occ.spec
    explored = occ.explored.copy()
    with pytest.raises(MapBoundsError) as info:
        occ.update(_frame((1e4, 1e4)))
    assert isinstance(info.value, AnyImageNavError) and isinstance(info.value, ValueError)
    assert occ.spec == before
    np.testing.assert_array_equal(occ.explored, explored)
    with pytest.raises(MapBoundsError):
        occ.ensure_contains(np.array([[1e30, 0.0]]), 1.0)
    with pytest.raises(ConfigError, match="max_extent_m"):
        OccupancyMapConfig(max_extent_m=0.0)
