"""Every top-down picture uses one convention: x right, y up, one palette (issue 11).

A known world point must land on the expected pixel in the agent's BEV picture
(`render_bev`), the ground-truth picture (`topdown_image`) and `draw_map`.
"""

from __future__ import annotations

import numpy as np
import pytest

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping import GridSpec
from anyimagenav.mapping.topdown import PALETTE, TopDownView, draw_axes


def test_view_maps_cell_centres_north_up() -> None:
    spec = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.05, shape=(40, 60))
    view = TopDownView(spec, 2)
    # Centre of cell (row 0, col 0), the grid's minimum x and y: bottom-left pixel block.
    np.testing.assert_allclose(view.world_to_px([0.025, 0.025]), [1.0, 79.0])
    # 1 m east, 0.5 m north of the origin.
    np.testing.assert_allclose(view.world_to_px([[1.0, 0.5]]), [[40.0, 60.0]])
    assert view.world_to_pixel([0.025, 0.025]) == (1, 79)
    assert view.px_per_m == pytest.approx(40.0)


def test_view_window_offsets_and_flip() -> None:
    spec = GridSpec(origin_xy_m=(-1.0, 2.0), cell_m=0.1, shape=(30, 30))
    view = TopDownView(spec, 1, r0=10, c0=5, rows=8, cols=6)
    # Cell (row 10, col 5) is the window's bottom-left: world centre (-0.45, 3.05).
    u, v = view.world_to_pixel([-0.45, 3.05])
    assert (u, v) == (0, 7)
    grid = np.zeros((30, 30, 3), np.uint8)
    grid[10, 5] = (1, 2, 3)
    img = view.image_from_grid(grid)
    assert img.shape == (8, 6, 3)
    assert tuple(img[7, 0]) == (1, 2, 3)


def test_view_rejects_bad_input() -> None:
    spec = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.05, shape=(4, 4))
    with pytest.raises(ConfigError, match="px_per_cell"):
        TopDownView(spec, 0)
    with pytest.raises(ShapeError):
        TopDownView(spec, 1).image_from_grid(np.zeros((3, 4, 3), np.uint8))


def test_draw_axes_marks_the_bottom_left_corner() -> None:
    img = np.full((200, 300, 3), 255, np.uint8)
    draw_axes(img, px_per_m=40.0)
    dark = np.argwhere(img.sum(axis=2) < 100)
    assert len(dark) > 50
    assert dark[:, 0].min() > 100 and dark[:, 1].max() < 200  # lower-left part only
    small = np.full((90, 300, 3), 255, np.uint8)
    draw_axes(small, px_per_m=40.0)
    assert (small == 255).all()


def _colour_near(img: np.ndarray, uv: tuple[int, int], colour: tuple[int, int, int]) -> bool:
    u, v = uv
    patch = img[max(0, v - 1) : v + 2, max(0, u - 1) : u + 2].reshape(-1, 3)
    return bool((np.abs(patch.astype(int) - np.array(colour)).sum(axis=1) <= 3).any())


def test_render_bev_puts_known_points_on_expected_pixels() -> None:
    pytest.importorskip("cv2")
    from anyimagenav.viz.bev import BevLayers, render_bev

    spec = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.05, shape=(100, 80))
    explored = np.ones(spec.shape, dtype=bool)
    start, goal = (1.0, 4.0, 0.0), (3.0, 1.0, 0.0)  # start north-west of the goal
    layers = BevLayers(spec=spec, explored=explored, start=start, goal=goal, success_radius_m=None)
    img = render_bev(layers, size_px=200, crop=False)
    assert img.shape == (200, 160, 3)
    view = TopDownView(spec, 2.0)  # 100 rows -> 200 px
    s_uv, g_uv = view.world_to_pixel(start[:2]), view.world_to_pixel(goal[:2])
    assert s_uv == (40, 40) and g_uv == (120, 160)
    assert _colour_near(img, s_uv, PALETTE["start"])
    assert _colour_near(img, g_uv, PALETTE["goal"])


def test_ground_truth_picture_agrees_with_the_bev_picture() -> None:
    pytest.importorskip("open3d")
    from anyimagenav.sim import ProceduralScene
    from anyimagenav.sim.base import AgentBodyConfig
    from anyimagenav.sim.navigability import navigability_for
    from anyimagenav.sim.render import topdown_image
    from anyimagenav.viz.bev import BevLayers, render_bev

    nav = navigability_for(ProceduralScene(seed=0), AgentBodyConfig())
    spec = nav.spec
    free = np.argwhere(nav.navigable)
    lo, hi = free[free[:, 0].argmin()], free[free[:, 0].argmax()]  # southern- and northernmost
    south = spec.cell_to_world(lo[None, :])[0]
    north = spec.cell_to_world(hi[None, :])[0]
    gt = topdown_image(nav, start_xy=north, goal_xy=south, px_per_cell=2)
    view = TopDownView(spec, 2)
    n_uv, s_uv = view.world_to_pixel(north), view.world_to_pixel(south)
    assert n_uv[1] < s_uv[1]  # north is up
    assert _colour_near(gt, n_uv, PALETTE["start"])
    assert _colour_near(gt, s_uv, PALETTE["goal"])
    # The agent's picture of the same grid, uncropped, at the same scale.
    layers = BevLayers(
        spec=spec,
        explored=nav.navigable,
        start=(float(north[0]), float(north[1]), 0.0),
        goal=(float(south[0]), float(south[1]), 0.0),
        success_radius_m=None,
    )
    bev = render_bev(layers, size_px=2 * max(spec.shape), crop=False)
    assert bev.shape == gt.shape
    assert _colour_near(bev, n_uv, PALETTE["start"])
    assert _colour_near(bev, s_uv, PALETTE["goal"])


def test_draw_map_is_north_up() -> None:
    from anyimagenav.mapping import draw_map

    spec = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=0.05, shape=(40, 40))
    obstacles = np.zeros(spec.shape, dtype=bool)
    obstacles[35, 5] = True  # near the grid's maximum y, minimum x
    img = draw_map(spec, obstacles=obstacles, scale=2)
    view = TopDownView(spec, 2)
    u, v = view.world_to_pixel(spec.cell_to_world(np.array([[35, 5]]))[0])
    assert tuple(img[v, u]) == PALETTE["obstacle"]
    assert v < 20  # top of the picture
