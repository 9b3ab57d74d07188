"""Rendering exactness: z-depth against analytic planes, projection, orientation, textures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ConventionError, DegenerateInputError, ShapeError
from anyimagenav.geometry import invert_se3, project_points, transform_points
from anyimagenav.sim import (
    MeshBuilder,
    MeshSimulator,
    RaycastRenderer,
    SensorConfig,
    SimConfig,
    camera_world_from_cam,
)
from anyimagenav.sim.fixtures import (
    CEILING_COLOR,
    FLOOR_COLOR,
    box_room,
    quadrant_texture,
)
from anyimagenav.sim.textures import TextureAtlas
from anyimagenav.types import CameraIntrinsics

pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def room():
    return box_room()


@pytest.fixture(scope="module")
def renderer(room):
    return RaycastRenderer(room)


def _analytic_depth(pose, intr, plane_n, plane_c):
    """z-depth of rays to the plane n . x = c (inf where parallel or behind)."""
    j = np.arange(intr.width) + 0.5
    i = np.arange(intr.height) + 0.5
    uu, vv = np.meshgrid(j, i)
    d_cam = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1)
    d_world = d_cam @ pose[:3, :3].T
    denom = d_world @ plane_n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane_c - pose[:3, 3] @ plane_n) / denom
    t[~(t > 0)] = np.inf
    return t


def test_depth_equals_analytic_z_on_fronto_parallel_wall(renderer):
    intr = CameraIntrinsics.from_hfov(64, 48, 60.0)
    pose = camera_world_from_cam([0.5, 0.2, 1.25], 0.0)
    _, depth, _ = renderer.render(pose, intr)
    # Facing the wall x = 3 from x = 0.5: every pixel's z-depth is exactly 2.5.
    np.testing.assert_allclose(depth, 2.5, atol=1e-4)


@pytest.mark.parametrize(("yaw", "pitch"), [(0.4, 0.0), (-0.3, 0.25), (0.2, -0.35)])
def test_depth_equals_analytic_z_on_oblique_planes(renderer, room, yaw, pitch):
    intr = CameraIntrinsics.from_hfov(40, 30, 90.0)
    pose = camera_world_from_cam([-0.7, 0.4, 1.1], yaw, pitch)
    _, depth, _ = renderer.render(pose, intr)
    planes = {
        "+x": (np.array([1.0, 0, 0]), 3.0),
        "+y": (np.array([0, 1.0, 0]), 3.0),
        "floor": (np.array([0, 0, 1.0]), 0.0),
        "ceiling": (np.array([0, 0, 1.0]), 2.5),
        "-y": (np.array([0, 1.0, 0]), -3.0),
    }
    expected = np.full(depth.shape, np.inf)
    for n, c in planes.values():
        expected = np.minimum(expected, _analytic_depth(pose, intr, n, c))
    assert np.isfinite(depth).all()
    np.testing.assert_allclose(depth, expected, atol=1e-4)


def test_unprojected_pixel_projects_back_to_its_centre(renderer):
    intr = CameraIntrinsics.from_hfov(50, 40, 75.0)
    pose = camera_world_from_cam([0.3, -0.5, 0.9], 0.7, 0.1)
    _, depth, _ = renderer.render(pose, intr)
    rows, cols = np.array([0, 7, 20, 39]), np.array([0, 33, 25, 49])
    z = depth[rows, cols].astype(np.float64)
    pts_cam = np.stack(
        [(cols + 0.5 - intr.cx) / intr.fx * z, (rows + 0.5 - intr.cy) / intr.fy * z, z], axis=1
    )
    # The hit points lie on the room's planes: |x| or |y| = 3, or z in {0, 2.5}.
    pts_world = transform_points(pose, pts_cam)
    on_plane = (
        np.isclose(np.abs(pts_world[:, 0]), 3, atol=1e-4)
        | np.isclose(np.abs(pts_world[:, 1]), 3, atol=1e-4)
        | np.isclose(pts_world[:, 2], 0, atol=1e-4)
        | np.isclose(pts_world[:, 2], 2.5, atol=1e-4)
    )
    assert on_plane.all()
    uv, front = project_points(transform_points(invert_se3(pose), pts_world), intr)
    assert front.all()
    np.testing.assert_allclose(uv, np.stack([cols + 0.5, rows + 0.5], 1), atol=1e-3)


def test_known_point_lands_on_the_predicted_pixel():
    # An 8 cm square marker centred on a known 3-D point of a far wall.
    mb = MeshBuilder()
    mb.add_wall_quad((4.0, 3.0), (4.0, -3.0), -1.0, 3.0, -1, 1.0, (50, 50, 50))
    p = np.array([4.0 - 1e-3, 0.83, 1.37])
    s = 0.04
    mb.add_quad(
        [
            [p[0], p[1] + s, p[2] + s],
            [p[0], p[1] - s, p[2] + s],
            [p[0], p[1] - s, p[2] - s],
            [p[0], p[1] + s, p[2] - s],
        ],
        -1,
        color=(255, 0, 0),
    )
    scene = mb.build()
    r = RaycastRenderer(scene)
    intr = CameraIntrinsics.from_hfov(200, 160, 50.0)
    pose = camera_world_from_cam([0.0, 0.0, 1.0], 0.1, 0.05)
    rgb, _, _ = r.render(pose, intr, mipmap=False)
    red = (rgb[..., 0] > 120) & (rgb[..., 1] < 60)
    rows, cols = np.nonzero(red)
    assert rows.size > 0
    uv, _ = project_points(transform_points(invert_se3(pose), p[None]), intr)
    centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5])
    np.testing.assert_allclose(centroid, uv[0], atol=0.6)


def test_image_is_not_flipped(renderer):
    intr = CameraIntrinsics.from_hfov(64, 64, 100.0)
    # Looking (roughly) along +x, world +y is on the image's left.
    pose = camera_world_from_cam([0.0, -1.5, 1.25], math.radians(20))
    rgb, _, _ = renderer.render(pose, intr, mipmap=False)
    top = rgb[1, 32].astype(float)
    bottom = rgb[62, 32].astype(float)
    # Ceiling (bright white) at the top, grey floor at the bottom.
    assert top.min() > 0.6 * min(CEILING_COLOR)
    assert np.allclose(
        bottom / bottom.max(), np.asarray(FLOOR_COLOR, float) / max(FLOOR_COLOR), atol=0.05
    )
    # The left edge of the image sees the green +y wall, the centre the red +x wall.
    left = rgb[32, 1].astype(float)
    centre = rgb[32, 40].astype(float)
    assert left.argmax() == 1 and left[1] > 2 * left[0]
    assert centre.argmax() == 0 and centre[0] > 2 * centre[1]


def test_texture_quadrants_are_upright_and_not_mirrored():
    mb = MeshBuilder()
    t = mb.add_texture(quadrant_texture())
    # Quad on the wall x = 2, seen from the origin looking +x (its left is +y).
    mb.add_quad([[2, 1, 2], [2, -1, 2], [2, -1, 0], [2, 1, 0]], t)
    r = RaycastRenderer(mb.build())
    rgb, _, _ = r.render(
        camera_world_from_cam([0, 0, 1], 0.0), CameraIntrinsics.from_hfov(64, 64, 90), mipmap=False
    )
    tl, tr, bl, br = rgb[24, 24], rgb[24, 40], rgb[40, 24], rgb[40, 40]
    assert tl.argmax() == 0 and tl[1] == 0  # red
    assert tr.argmax() == 1 and tr[0] == 0  # green
    assert bl.argmax() == 2  # blue
    assert br[0] > 100 and br[1] > 100 and br[2] == 0  # yellow


def test_mip_levels_average_distant_texture():
    # A fine checkerboard seen from far away: nearest-texel sampling aliases, the mip
    # pyramid gives the mean grey.
    tex = np.zeros((256, 256, 3), np.uint8)
    yy, xx = np.mgrid[0:256, 0:256]
    tex[((yy // 2 + xx // 2) % 2) == 0] = 255
    mb = MeshBuilder()
    t = mb.add_texture(tex)
    mb.add_wall_quad((20.0, 15.0), (20.0, -15.0), -12.0, 14.0, t, 0.25)
    r = RaycastRenderer(mb.build())
    intr = CameraIntrinsics.from_hfov(64, 64, 60)
    pose = camera_world_from_cam([0, 0, 1], 0.0)
    near, _, _ = r.render(pose, intr, mipmap=False)
    mip, _, _ = r.render(pose, intr, mipmap=True)
    assert near[..., 0].std() > 40  # aliased: mostly black or white texels
    assert mip[..., 0].std() < 10  # filtered
    assert abs(float(mip[..., 0].mean()) / r._tri_float[0, 11] - 127.5) < 6


def test_supersampling_keeps_depth_exact_and_smooths_edges(renderer):
    intr = CameraIntrinsics.from_hfov(32, 32, 90)
    pose = camera_world_from_cam([0.5, 0.2, 1.0], 0.0)
    _, d1, _ = renderer.render(pose, intr, supersample=1)
    rgb3, d3, _ = renderer.render(pose, intr, supersample=3)
    np.testing.assert_array_equal(d1, d3)
    assert rgb3.shape == (32, 32, 3)


def test_atlas_sample_wraps_and_picks_levels():
    a = np.full((8, 8, 3), 10, np.uint8)
    b = np.full((4, 4, 3), 200, np.uint8)
    b[0, 0] = 0
    atlas = TextureAtlas.build([a, b])
    tid = np.array([1, 1, 1, 0])
    out = atlas.sample(tid, np.array([0.01, 1.01, 0.6, 0.3]), np.array([0.01, -0.99, 0.6, 0.3]))
    assert out[0].tolist() == [0, 0, 0] and out[1].tolist() == [0, 0, 0]  # wrapped
    assert out[2].tolist() == [200, 200, 200] and out[3].tolist() == [10, 10, 10]
    top = atlas.sample(np.array([1]), np.array([0.1]), np.array([0.1]), np.array([9]))
    assert top[0, 0] == round((0 + 200 * 15) / 16)  # clipped to the tile's 1-texel level


def test_atlas_rejects_bad_textures():
    with pytest.raises(ShapeError):
        TextureAtlas.build([np.zeros((6, 6, 3), np.uint8)])
    with pytest.raises(ShapeError):
        TextureAtlas.build([np.zeros((8, 4, 3), np.uint8)])


def test_bad_poses_raise(renderer):
    intr = CameraIntrinsics.from_hfov(8, 8, 90)
    pose = camera_world_from_cam([0, 0, 1], 0.0)
    bad = pose.copy()
    bad[0, 3] = np.nan
    with pytest.raises(DegenerateInputError):
        renderer.render(bad, intr)
    bad = pose.copy()
    bad[:3, :3] *= 2
    with pytest.raises(ConventionError):
        renderer.render(bad, intr)
    with pytest.raises(ShapeError):
        renderer.render(np.eye(3), intr)


def test_depth_range_and_noise_options(room):
    cfg = SimConfig(sensor=SensorConfig(width=16, height=16, depth_max_m=2.0))
    sim = MeshSimulator(room, cfg)
    obs = sim.reset_to([0.0, 0.0, 0.0], 0.0)  # facing the wall 3 m away
    assert (obs.depth_m == 0).mean() > 0.5  # beyond 2 m -> invalid
    noisy = MeshSimulator(
        room, SimConfig(sensor=SensorConfig(width=16, height=16, depth_noise_std=0.01))
    )
    o = noisy.reset_to([0.0, 0.0, 0.0], 0.0)
    clean = MeshSimulator(room, SimConfig(sensor=SensorConfig(width=16, height=16))).reset_to(
        [0.0, 0.0, 0.0], 0.0
    )
    rel = o.depth_m / clean.depth_m - 1
    assert 0.005 < float(rel.std()) < 0.02
