"""Geodesic fields, SafeFMMPlanner (Eq. 6) and the plain SemExp FMMPlanner."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from anyimagenav.actions import DiscreteAction
from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.mapping import GridSpec
from anyimagenav.planning import (
    FMMPlanner,
    PlanResult,
    PlanStatus,
    SafeFMMPlanner,
    SafeFMMPlannerConfig,
    clearance_adjusted_cost,
    clearance_m,
    geodesic_distance_field,
    ring_offsets,
)

CELL = 0.05


def empty(w_m: float, h_m: float) -> tuple[NDArray[np.bool_], GridSpec]:
    spec = GridSpec((0.0, 0.0), CELL, (round(h_m / CELL), round(w_m / CELL)))
    return np.zeros(spec.shape, dtype=bool), spec


def fill_box(
    obst: NDArray[np.bool_], spec: GridSpec, x0: float, x1: float, y0: float, y1: float
) -> None:
    """Mark cells whose centres lie in [x0, x1) x [y0, y1)."""
    xc = spec.origin_xy_m[0] + (np.arange(spec.cols) + 0.5) * spec.cell_m
    yc = spec.origin_xy_m[1] + (np.arange(spec.rows) + 0.5) * spec.cell_m
    obst[np.ix_((yc >= y0) & (yc < y1), (xc >= x0) & (xc < x1))] = True


# ---------------------------------------------------------------- geodesic field
def test_geodesic_field_axis_distances_and_detour() -> None:
    free = np.ones((5, 7), dtype=bool)
    src = np.zeros_like(free)
    src[2, 0] = True
    d = geodesic_distance_field(free, src, 0.5)
    np.testing.assert_allclose(d[2, :4], [0.0, 0.5, 1.0, 1.5], atol=1e-9)
    # A wall with a closed column: the far side is unreachable -> inf, not masked.
    free[:, 3] = False
    d = geodesic_distance_field(free, src, 0.5)
    assert np.isinf(d[:, 3:]).all()
    assert np.isfinite(d[:, :3]).all()


def test_geodesic_field_degenerate_inputs_are_defined() -> None:
    free = np.zeros((4, 4), dtype=bool)  # fully blocked
    src = np.zeros_like(free)
    src[1, 1] = True
    assert np.isinf(geodesic_distance_field(free, src)).all()
    free[:] = True
    assert np.isinf(geodesic_distance_field(free, np.zeros_like(free))).all()  # no source
    d = geodesic_distance_field(free, np.ones_like(free))  # everything is a source
    assert (d == 0).all()
    near = geodesic_distance_field(free, src, 1.0, max_distance=1.5)
    assert near[1, 2] == pytest.approx(1.0) and np.isinf(near[3, 3])
    with pytest.raises(ShapeError, match="sources"):
        geodesic_distance_field(free, np.ones((3, 3), dtype=bool))
    with pytest.raises(ShapeError, match="free"):
        geodesic_distance_field(free.astype(np.uint8), src)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        geodesic_distance_field(free, src, 0.0)


# ---------------------------------------------------------------- Eq. 6 by hand
def test_eq6_clearance_adjusted_cost_by_hand() -> None:
    d = np.array([2.0, 1.9, 1.8, 1.7])
    clear = np.array([0.6, 0.25, 0.1, 0.0])
    # d~ = d - 1.0 * min(clear, 0.5) / 0.5
    np.testing.assert_allclose(clearance_adjusted_cost(d, clear, 1.0, 0.5), [1.0, 1.4, 1.6, 1.7])
    # The full bonus caps at r_safe: more clearance earns nothing more.
    assert clearance_adjusted_cost(1.0, 5.0, 0.3, 0.5) == pytest.approx(0.7)


def test_clearance_is_distance_to_obstacle_cell_edge() -> None:
    obst = np.zeros((5, 9), dtype=bool)
    obst[2, 0] = True
    c = clearance_m(obst, 0.05)
    assert c[2, 0] == 0.0
    assert c[2, 3] == pytest.approx(3 * 0.05 - 0.025)
    assert c[0, 2] == pytest.approx(math.hypot(2, 2) * 0.05 - 0.025)
    assert np.isinf(clearance_m(np.zeros((2, 2), dtype=bool), 0.05)).all()


def test_eq6_planner_prefers_clearance_among_progressing_candidates() -> None:
    # Agent 0.25 m from a wall along +X, target far ahead along the wall.
    # Plain argmin of d takes the ring cell straight toward the target;
    # Eq. 6 trades a little progress for the clearance bonus (moves off the wall).
    obst, spec = empty(6.0, 3.0)
    fill_box(obst, spec, 0.0, 6.0, 0.0, 0.5)  # wall, top edge at y = 0.5
    start, target = np.array([0.5, 0.775]), np.array([5.5, 0.775])
    safe = SafeFMMPlanner().plan(obst, spec, start, 0.0, target)
    plain = SafeFMMPlanner(SafeFMMPlannerConfig(obstacle_weight=0.0)).plan(
        obst, spec, start, 0.0, target
    )
    assert safe.ok and plain.ok
    assert plain.waypoint_xy[1] == pytest.approx(0.775, abs=0.051)  # straight ahead
    assert safe.waypoint_xy[1] > plain.waypoint_xy[1] + 0.1  # away from the wall
    # And the chosen cell is the Eq. 6 argmin over the progressing ring cells.
    f = safe.distance_field
    assert f is not None and safe.spec is not None
    rc = safe.spec.world_to_cell(safe.waypoint_xy)
    clear = clearance_m(obst, CELL)
    s_rc = spec.world_to_cell(start)
    ring = s_rc + ring_offsets(5)
    d = f[ring[:, 0], ring[:, 1]]
    ok = np.isfinite(d) & (d < f[s_rc[0], s_rc[1]])
    cost = clearance_adjusted_cost(d[ok], clear[ring[ok, 0], ring[ok, 1]], 1.0, 0.5)
    assert tuple(ring[ok][int(np.argmin(cost))]) == tuple(rc)


# ---------------------------------------------------------------- gap and corridor
def gap_map() -> tuple[NDArray[np.bool_], GridSpec]:
    """A wall at x = 3.0-3.2 m with a 7-cell (0.35 m < 2 r_agent) gap at y = 1 m and a
    1.2 m opening at y = 2.6-3.8 m."""
    obst, spec = empty(6.0, 4.0)
    fill_box(obst, spec, 3.0, 3.2, 0.0, 4.0)
    free = np.zeros_like(obst)
    fill_box(free, spec, 3.0, 3.2, 0.825, 1.175)
    fill_box(free, spec, 3.0, 3.2, 2.6, 3.8)
    obst &= ~free
    assert (~obst[:, 61]).sum() == 7 + 24
    return obst, spec


def crosses(path: NDArray[np.float64], y_lo: float, y_hi: float) -> bool:
    """Whether the path crosses x in [3.0, 3.2] with y in [y_lo, y_hi]."""
    seg = path[(path[:, 0] >= 2.95) & (path[:, 0] <= 3.25)]
    return bool(((seg[:, 1] >= y_lo) & (seg[:, 1] <= y_hi)).any())


def test_safe_planner_never_uses_gap_narrower_than_body_plain_does() -> None:
    obst, spec = gap_map()
    start, target = np.array([1.5, 1.0]), np.array([4.5, 1.0])
    plain = FMMPlanner().plan(obst, spec, start, 0.0, target)
    assert plain.ok and crosses(plain.path_xy, 0.8, 1.2)
    safe = SafeFMMPlanner().plan(obst, spec, start, 0.0, target)
    assert safe.ok
    assert not crosses(safe.path_xy, 0.0, 2.55)
    assert crosses(safe.path_xy, 2.6, 3.8)
    # Its distance field is inf in the gap (hard exclusion), finite at the opening.
    f, fspec = safe.distance_field, safe.spec
    assert f is not None and fspec is not None
    g = fspec.world_to_cell([3.1, 1.0])
    assert np.isinf(f[g[0], g[1]])
    assert safe.cost_m > plain.cost_m


def narrow_gap_map(gap_cells: int) -> tuple[NDArray[np.bool_], GridSpec]:
    """A wall at x = 3.0-3.2 m whose only opening is ``gap_cells`` cells wide at y = 1 m."""
    obst, spec = empty(6.0, 2.0)
    fill_box(obst, spec, 3.0, 3.2, 0.0, 2.0)
    half = gap_cells * CELL / 2
    free = np.zeros_like(obst)
    fill_box(free, spec, 3.0, 3.2, 1.0 - half, 1.0 + half)
    obst &= ~free
    assert (~obst[:, 61]).sum() == gap_cells
    return obst, spec


def strict_and_squeezed(
    obst: NDArray[np.bool_], spec: GridSpec, start: NDArray[np.float64], target: NDArray[np.float64]
) -> tuple[PlanResult, PlanResult]:
    """The same plan without the squeeze fallback and with the default one."""
    strict = SafeFMMPlanner(SafeFMMPlannerConfig(squeeze_m=0.0))
    return strict.plan(obst, spec, start, 0.0, target), SafeFMMPlanner().plan(
        obst, spec, start, 0.0, target
    )


def test_a_gap_one_cell_too_narrow_on_the_grid_is_squeezed_through() -> None:
    # 7 cells (0.35 m): 0.175 m clearance at its centre, below r_agent = 0.18 but
    # above r_agent - squeeze_m = 0.13. The only way across.
    obst, spec = narrow_gap_map(7)
    start, target = np.array([1.5, 1.0]), np.array([4.5, 1.0])
    strict, res = strict_and_squeezed(obst, spec, start, target)
    assert strict.status is PlanStatus.NO_VALID_PATH
    assert res.ok and res.diagnostics["squeezed"] == 1.0
    assert crosses(res.path_xy, 0.85, 1.15)
    assert "no_valid_path with 0.18 m clearance; planned with 0.13 m" in res.message
    # Along the path the clearance never drops below the squeezed radius.
    clear = clearance_m(obst, CELL)
    cells = spec.world_to_cell(res.path_xy[1:])
    assert clear[cells[:, 0], cells[:, 1]].min() >= 0.13 - 1e-9
    # A 5-cell gap (0.125 m clearance) stays closed: the squeeze is one cell, not any.
    obst5, spec5 = narrow_gap_map(5)
    res5 = SafeFMMPlanner().plan(obst5, spec5, start, 0.0, target)
    assert res5.status is PlanStatus.NO_VALID_PATH and "squeezed" not in res5.diagnostics


def test_a_wider_path_is_preferred_to_squeezing() -> None:
    # gap_map has the same 7-cell gap and a 1.2 m opening: no squeeze, the opening.
    obst, spec = gap_map()
    res = SafeFMMPlanner().plan(obst, spec, np.array([1.5, 1.0]), 0.0, np.array([4.5, 1.0]))
    assert res.ok and "squeezed" not in res.diagnostics
    assert crosses(res.path_xy, 2.6, 3.8) and not crosses(res.path_xy, 0.0, 2.55)


def test_a_start_in_a_pocket_narrower_than_the_body_on_the_grid_gets_out() -> None:
    # The robot stands in a 7-cell-wide dead-end slot (it drove in, so it fits):
    # every cell around it is inside r_agent of a wall on the grid.
    obst, spec = empty(4.0, 3.0)
    fill_box(obst, spec, 1.0, 3.0, 1.175, 1.4)
    fill_box(obst, spec, 1.0, 3.0, 0.6, 0.825)
    fill_box(obst, spec, 2.8, 3.0, 0.825, 1.175)
    start, target = np.array([2.5, 1.0]), np.array([0.5, 2.5])
    strict, res = strict_and_squeezed(obst, spec, start, target)
    assert strict.status is PlanStatus.START_OCCUPIED
    assert res.ok and res.diagnostics["squeezed"] == 1.0
    assert np.hypot(*(res.path_xy[-1] - target)) <= 0.5 + 0.25 + 0.05


def test_squeeze_m_is_validated() -> None:
    for bad in (-0.01, 0.18, 0.3, math.nan):
        with pytest.raises(ConfigError, match="squeeze_m"):
            SafeFMMPlannerConfig(squeeze_m=bad)


def test_safe_planner_keeps_r_safe_clearance_in_a_1_2m_corridor() -> None:
    # An L-shaped corridor 1.2 m wide: along +X at y in [1, 2.2], then up +Y at x in [5, 6.2].
    obst, spec = np.ones((160, 160), dtype=bool), GridSpec((0.0, 0.0), CELL, (160, 160))
    free = np.zeros_like(obst)
    fill_box(free, spec, 0.5, 6.2, 1.0, 2.2)
    fill_box(free, spec, 5.0, 6.2, 1.0, 7.5)
    obst = ~free
    start, target = np.array([1.0, 1.6]), np.array([5.6, 7.0])
    safe = SafeFMMPlanner().plan(obst, spec, start, 0.0, target)
    plain = FMMPlanner().plan(obst, spec, start, 0.0, target)
    assert safe.ok and plain.ok
    clear = clearance_m(obst, CELL)
    cells = spec.world_to_cell(safe.path_xy[1:])
    c = clear[cells[:, 0], cells[:, 1]]
    assert c.min() >= 0.5, c.min()
    pc = spec.world_to_cell(plain.path_xy[1:])
    assert clear[pc[:, 0], pc[:, 1]].min() < 0.5  # the plain planner cuts the corner
    # The roll-out ends near the target.
    assert np.hypot(*(safe.path_xy[-1] - target)) <= 0.5 + 0.25 + 0.05


# ---------------------------------------------------------------- statuses and actions
def test_statuses() -> None:
    obst, spec = empty(4.0, 4.0)
    planner = SafeFMMPlanner()
    # Target inside a solid block: GOAL_OCCUPIED.
    fill_box(obst, spec, 2.5, 4.0, 2.5, 4.0)
    res = planner.plan(obst, spec, [1.0, 1.0], 0.0, [3.5, 3.5])
    assert res.status is PlanStatus.GOAL_OCCUPIED and not res.ok
    assert res.cost_m == math.inf and res.path_xy.shape == (1, 2)
    # Target in a closed room: NO_VALID_PATH.
    obst[:] = False
    fill_box(obst, spec, 2.0, 4.0, 2.0, 2.1)
    fill_box(obst, spec, 2.0, 2.1, 2.0, 4.0)
    res = planner.plan(obst, spec, [1.0, 1.0], 0.0, [3.2, 3.2])
    assert res.status is PlanStatus.NO_VALID_PATH
    # Start on an obstacle: START_OCCUPIED.
    res = planner.plan(obst, spec, [2.05, 3.0], 0.0, [1.0, 1.0])
    assert res.status is PlanStatus.START_OCCUPIED
    # Start in the exclusion zone but free to leave: OK.
    res = planner.plan(obst, spec, [1.9, 3.0], 0.0, [0.5, 0.5])
    assert res.ok and res.cost_m < math.inf
    # Reached: STOP.
    res = planner.plan(obst, spec, [1.0, 1.0], 0.0, [1.3, 1.3])
    assert res.reached and res.action is DiscreteAction.STOP
    # Tiny time budget: TIMEOUT, but a usable waypoint.
    slow = SafeFMMPlanner(SafeFMMPlannerConfig(time_budget_s=1e-9))
    res = slow.plan(obst, spec, [1.0, 1.0], 0.0, [1.5, 3.5])
    assert res.status is PlanStatus.TIMEOUT and res.path_xy.shape[0] > 1


def test_actions_turn_toward_the_waypoint() -> None:
    obst, spec = empty(4.0, 4.0)
    planner = SafeFMMPlanner()
    start, target = [2.0, 2.0], [2.0, 3.5]  # target along +Y
    assert (
        planner.plan(obst, spec, start, math.pi / 2, target).action is DiscreteAction.MOVE_FORWARD
    )
    assert planner.plan(obst, spec, start, 0.0, target).action is DiscreteAction.TURN_LEFT
    assert planner.plan(obst, spec, start, math.pi, target).action is DiscreteAction.TURN_RIGHT


def test_window_falls_back_to_the_full_map() -> None:
    # The only way round a long wall leaves the start/target window.
    obst, spec = empty(12.0, 12.0)
    fill_box(obst, spec, 5.9, 6.1, 0.0, 11.0)
    planner = SafeFMMPlanner(SafeFMMPlannerConfig(window_margin_m=1.0))
    res = planner.plan(obst, spec, [5.0, 1.0], 0.0, [7.0, 1.0])
    assert res.ok and res.cost_m > 20.0
    assert res.diagnostics["windowed"] == 0.0


def test_distance_from_is_the_geodesic_for_the_scorer() -> None:
    obst, spec = empty(4.0, 2.0)
    d = SafeFMMPlanner().distance_from(obst, spec, [0.525, 1.025])
    rc = spec.world_to_cell([2.525, 1.025])
    assert d[rc[0], rc[1]] == pytest.approx(2.0, abs=1e-6)


def test_bad_inputs_name_the_argument() -> None:
    obst, spec = empty(2.0, 2.0)
    planner = SafeFMMPlanner()
    with pytest.raises(DegenerateInputError, match="target_xy"):
        planner.plan(obst, spec, [1.0, 1.0], 0.0, [5.0, 1.0])
    with pytest.raises(DegenerateInputError, match="start_xy"):
        planner.plan(obst, spec, [np.nan, 1.0], 0.0, [1.5, 1.0])
    with pytest.raises(DegenerateInputError, match="start_yaw_rad"):
        planner.plan(obst, spec, [1.0, 1.0], math.inf, [1.5, 1.0])
    with pytest.raises(ShapeError, match="grid"):
        planner.plan(obst[:-1], spec, [1.0, 1.0], 0.0, [1.5, 1.0])
    with pytest.raises(ShapeError, match="grid"):
        planner.plan(obst.astype(float), spec, [1.0, 1.0], 0.0, [1.5, 1.0])  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="target_xy"):
        FMMPlanner().plan(obst, spec, [1.0, 1.0], 0.0, [1.5, 1.0, 0.0])
    with pytest.raises(ConfigError):
        SafeFMMPlannerConfig(agent_radius_m=0.6, safe_radius_m=0.5)
    with pytest.raises(ConfigError):
        planner.plan(obst, spec, [1.0, 1.0], 0.0, [1.5, 1.0], grid_kind="walls")  # type: ignore[arg-type]


def test_distance_from_region_crop_matches_full_field_inside() -> None:
    obst, spec = empty(8.0, 8.0)
    fill_box(obst, spec, 3.0, 3.2, 0.0, 6.0)
    region = np.zeros(spec.shape, dtype=bool)
    region[20:100, 20:100] = True
    planner = SafeFMMPlanner()
    full = planner.distance_from(obst, spec, [2.0, 2.0])
    crop = planner.distance_from(obst, spec, [2.0, 2.0], region=region, region_margin_m=1.0)
    inside = region & np.isfinite(full)
    np.testing.assert_allclose(crop[inside], full[inside], rtol=1e-9)
    assert np.isinf(crop[150:, 150:]).all()
    with pytest.raises(ShapeError, match="region"):
        planner.distance_from(obst, spec, [2.0, 2.0], region=region[:-1])


def test_distance_from_downsampled_is_close() -> None:
    obst, spec = empty(6.0, 6.0)
    fill_box(obst, spec, 2.9, 3.1, 0.0, 4.5)
    planner = SafeFMMPlanner()
    full = planner.distance_from(obst, spec, [1.0, 1.0])
    coarse = planner.distance_from(obst, spec, [1.0, 1.0], downsample=2)
    both = np.isfinite(full) & np.isfinite(coarse)
    assert both.sum() > 0.9 * np.isfinite(full).sum()
    assert np.abs(coarse[both] - full[both]).max() < 0.2
    rc = spec.world_to_cell([5.0, 1.0])  # behind the wall: the detour is kept
    assert coarse[rc[0], rc[1]] > 7.0
    with pytest.raises(ConfigError):
        planner.distance_from(obst, spec, [1.0, 1.0], downsample=0)


def test_plain_planner_semexp_semantics() -> None:
    obst, spec = empty(6.0, 3.0)
    planner = FMMPlanner()
    start = np.array([0.525, 1.525])  # a cell centre
    res = planner.plan(obst, spec, start, 0.0, [5.525, 1.525])
    assert res.ok and res.action is DiscreteAction.MOVE_FORWARD
    # The waypoint is the ring cell (radius 5 cells) straight toward the target.
    np.testing.assert_allclose(res.waypoint_xy, start + [5 * CELL, 0.0])
    # Goal dilated by 10 cells, STOP within 5 cells of it: reached at 15 cells, not at 16.
    assert planner.plan(obst, spec, start, 0.0, start + [15 * CELL, 0.0]).reached
    assert not planner.plan(obst, spec, start, 0.0, start + [16.5 * CELL, 0.0]).reached
    # A wall across the whole map: a status, not an exception.
    fill_box(obst, spec, 3.0, 3.05, 0.0, 3.0)
    res = planner.plan(obst, spec, start, 0.0, [4.0, 1.525])
    assert res.status is PlanStatus.NO_VALID_PATH


def test_traversable_grid_input_matches_obstacle_input() -> None:
    from anyimagenav.mapping.occupancy import traversable_from_obstacles

    obst, spec = gap_map()
    trav = traversable_from_obstacles(obst, 0.18 / CELL)
    start, target = np.array([1.5, 1.0]), np.array([4.5, 1.0])
    a = SafeFMMPlanner().plan(obst, spec, start, 0.0, target)
    b = SafeFMMPlanner().plan(trav, spec, start, 0.0, target, grid_kind="traversable")
    assert a.ok and b.ok
    assert not crosses(b.path_xy, 0.0, 2.55)  # the narrow gap stays closed
    assert b.cost_m == pytest.approx(a.cost_m, rel=0.05)


def test_occupancy_traversable_uses_the_planner_clearance_convention() -> None:
    from anyimagenav.mapping.occupancy import traversable_from_obstacles

    rng = np.random.default_rng(3)
    for radius in (0.18, 0.1, 0.3):
        obst = rng.random((40, 50)) < 0.03
        trav = traversable_from_obstacles(obst, radius / CELL)
        np.testing.assert_array_equal(trav, (clearance_m(obst, CELL) >= radius) & ~obst)


def test_geodesic_hint_restricts_the_search_without_changing_the_plan() -> None:
    obst, spec = empty(12.0, 12.0)
    fill_box(obst, spec, 5.4, 5.6, 4.5, 7.5)  # a wall to walk around
    start, target = np.array([3.0, 6.0]), np.array([8.0, 6.2])
    planner = SafeFMMPlanner()
    ref = planner.plan(obst, spec, start, 0.0, target)
    d = planner.distance_from(obst, spec, start)
    hint = float(d[tuple(spec.world_to_cell(target))])
    fast = planner.plan(obst, spec, start, 0.0, target, geodesic_hint_m=hint)
    assert fast.ok and fast.diagnostics["ellipse"] == 1.0
    assert fast.diagnostics["domain_cells"] < 0.6 * ref.diagnostics["domain_cells"]
    np.testing.assert_allclose(fast.waypoint_xy, ref.waypoint_xy)
    assert fast.cost_m == pytest.approx(ref.cost_m, rel=1e-9)
    # A hint far too small (the straight line through the wall): retried on the full map.
    obst, spec = gap_map()
    start, target = np.array([1.5, 1.0]), np.array([4.5, 1.0])
    ref = planner.plan(obst, spec, start, 0.0, target)
    short = planner.plan(obst, spec, start, 0.0, target, geodesic_hint_m=1.0)
    assert short.ok and short.diagnostics["ellipse"] == 0.0
    assert short.cost_m == pytest.approx(ref.cost_m, rel=1e-9)
    # Non-finite hints are ignored.
    assert planner.plan(obst, spec, start, 0.0, target, geodesic_hint_m=math.inf).ok
