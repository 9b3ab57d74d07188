"""Procedural scenes, mesh loading / glTF export, navigability grids and geodesics."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from anyimagenav._optional import is_available
from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.mapping.grid import GridSpec
from anyimagenav.sim import (
    AgentBodyConfig,
    MeshBuilder,
    Navigability,
    ProceduralScene,
    ProceduralSceneConfig,
    RaycastRenderer,
    SceneRef,
    camera_world_from_cam,
    detect_floor_z,
    export_glb,
    load_scene,
    navigability_for,
    scene_cache_dir,
    scene_from_ref,
)
from anyimagenav.sim.fixtures import box_room, quadrant_texture, two_rooms
from anyimagenav.sim.navigability import clip_triangles_z
from anyimagenav.types import CameraIntrinsics

pytest.importorskip("open3d")

FAST = ProceduralSceneConfig(texture_size=32, photo_size=64)


@pytest.fixture(scope="module")
def apartment():
    return ProceduralScene(5, FAST)


def test_import_loads_no_heavy_dependency():
    code = (
        "import sys, anyimagenav.sim, anyimagenav.sim.gym, anyimagenav.sim.habitat, "
        "anyimagenav.sim.render; "
        "print([m for m in ('open3d', 'cv2', 'skfmm', 'torch', 'matplotlib', 'habitat_sim', "
        "'gymnasium') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_procedural_scene_is_deterministic(apartment):
    again = ProceduralScene(5, FAST)
    assert again.vertices.tobytes() == apartment.vertices.tobytes()
    assert all(a.tobytes() == b.tobytes() for a, b in zip(again.textures, apartment.textures))
    other = ProceduralScene(6, FAST)
    assert other.vertices.shape != apartment.vertices.shape or not np.array_equal(
        other.vertices, apartment.vertices
    )


def test_procedural_scene_has_rooms_doors_furniture_and_posters(apartment):
    info = apartment.info
    assert len(info["rooms"]) >= FAST.min_rooms
    assert len(info["doors"]) == len(info["rooms"]) - 1  # a door in every interior wall
    cats = {o.category for o in apartment.objects}
    assert "poster" in cats
    assert cats - {"poster"}
    if is_available("skimage.data"):
        assert info["photos"] == "skimage.data" and info["n_photos"] > 0


def test_procedural_walls_are_not_all_axis_aligned():
    angled = 0
    for seed in range(4):
        scene = ProceduralScene(
            seed,
            ProceduralSceneConfig(
                texture_size=16, photo_size=16, use_photos=False, check_connectivity=False
            ),
        )
        for room in scene.info["rooms"]:
            poly = np.asarray(room)
            e = np.diff(np.vstack([poly, poly[:1]]), axis=0)
            ang = np.degrees(np.arctan2(e[:, 1], e[:, 0])) % 90
            angled += int(np.any((ang > 2) & (ang < 88)))
    assert angled > 0


def test_every_room_is_reachable(apartment):
    nav = navigability_for(apartment, AgentBodyConfig())
    comp = nav.largest_component()
    for room in apartment.info["rooms"]:
        assert (nav.cells_in_polygon(np.asarray(room)) & comp).any()


def test_table_blocks_the_body_band_but_the_floor_stays_visible():
    mb = MeshBuilder()
    mb.add_polygon([[-3, -3], [3, -3], [3, 3], [-3, 3]], 0.0, -1, 1.0)
    # Table top 0.72-0.75 m on four thin legs, and a high shelf at 1.3 m.
    mb.add_box((0.0, 0.0), (1.2, 0.8), 0.0, 0.72, 0.75, -1, 1.0)
    for sx in (-1, 1):
        for sy in (-1, 1):
            mb.add_box((sx * 0.55, sy * 0.35), (0.04, 0.04), 0.0, 0.0, 0.72, -1, 1.0)
    mb.add_box((2.0, 2.0), (0.6, 0.6), 0.0, 1.3, 1.35, -1, 1.0)
    scene = mb.build()
    nav = Navigability(scene, AgentBodyConfig())
    assert not nav.is_navigable([0.0, 0.0])  # under the table top
    assert not nav.is_navigable([0.0, 0.55])  # 0.15 m from its edge < radius
    assert nav.is_navigable([0.0, 0.65])
    assert nav.is_navigable([2.0, 2.0])  # under a shelf above the body height
    assert np.isfinite(nav.floor_at([[0.0, 0.0]])[0])  # floor found under the table
    d, _ = nav.clearance([[0.0, 1.0]])
    assert d[0] == pytest.approx(0.6, abs=1e-4)


def test_grid_follows_the_gridspec_convention():
    nav = navigability_for(box_room(), AgentBodyConfig())
    assert isinstance(nav.spec, GridSpec)
    ox, oy = nav.spec.origin_xy_m
    c = nav.spec.cell_m
    # Cell (row, col) covers x in [ox + col c, ox + (col + 1) c), y likewise with rows.
    r, col = 10, 37
    centre = (ox + (col + 0.5) * c, oy + (r + 0.5) * c)
    assert nav.cell_of(centre) == (r, col)
    # Navigable cells are exactly those whose centre clears the walls by the radius.
    rows, cols = np.nonzero(nav.navigable)
    pts = nav.spec.cell_to_world(np.stack([rows, cols], 1))
    assert np.all(3.0 - np.abs(pts).max(axis=1) >= 0.18)
    assert nav.navigable.sum() == pytest.approx((6 - 0.36) ** 2 / c**2, rel=0.03)


def test_geodesic_distance_around_a_wall():
    # A wall from (0, -3) to (0, 1) splits the room; going from (-1, -1) to (1, -1)
    # must pass around its end at (0, 1) with clearance 0.18.
    scene = box_room(extra=[((0.0, -3.0), (0.0, 1.0))])
    nav = navigability_for(scene, AgentBodyConfig())
    a, b = np.array([-1.0, -1.0]), np.array([1.0, -1.0])
    d = nav.geodesic_distance_m(a, b)
    corner = np.array([0.0, 1.18])
    expected = 2 * float(np.linalg.norm(corner - a))
    # First-order FMM on 5 cm cells overestimates a path around a corner by a few %.
    assert expected < d < expected * 1.08
    assert nav.geodesic_distance_m(a, a + [0.3, 0.0]) == pytest.approx(0.3, abs=0.06)


def test_geodesic_is_inf_when_unreachable_and_validation_first():
    nav = navigability_for(two_rooms(), AgentBodyConfig())
    assert math.isinf(nav.geodesic_distance_m([-1.0, 0.0], [1.5, 0.0]))
    assert math.isinf(nav.geodesic_distance_m([-1.0, 0.0], [10.0, 0.0]))  # off the grid
    with pytest.raises(DegenerateInputError):
        nav.geodesic_field([10.0, 0.0])
    field = nav.geodesic_field([-1.0, 0.0])
    assert field.min() == 0.0 and np.isinf(field).any()


def test_mesh_with_no_floor_raises():
    mb = MeshBuilder()
    mb.add_wall_quad((1.0, -1.0), (1.0, 1.0), 0.0, 2.0, -1, 1.0)
    scene = mb.build()
    with pytest.raises(DegenerateInputError):
        detect_floor_z(scene.vertices, scene.triangles)
    with pytest.raises(DegenerateInputError):
        Navigability(scene, AgentBodyConfig())


def test_clip_triangles_z_keeps_the_band_part():
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]])
    above = clip_triangles_z(tri, 1.0, True)
    assert above.shape == (1, 3, 3)
    np.testing.assert_allclose(above[:, :, 2].min(), 1.0)
    below = clip_triangles_z(tri, 1.0, False)
    assert below.shape == (2, 3, 3) and below[:, :, 2].max() == pytest.approx(1.0)

    # Areas add up to the original.
    def area(t):
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()

    assert area(above) + area(below) == pytest.approx(area(tri))


def test_glb_round_trip_keeps_texture_orientation(tmp_path):
    mb = MeshBuilder()
    t = mb.add_texture(quadrant_texture())
    mb.add_quad([[2, 1, 2], [2, -1, 2], [2, -1, 0], [2, 1, 0]], t)
    mb.add_polygon([[-3, -3], [3, -3], [3, 3], [-3, 3]], 0.0, -1, 1.0, (90, 90, 90))
    path = export_glb(mb.build(), tmp_path / "quad.glb")
    loaded = load_scene(path, use_cache=False)
    assert loaded.floor_z == pytest.approx(0.0)
    r = RaycastRenderer(loaded)
    rgb, _, _ = r.render(
        camera_world_from_cam([0, 0, 1], 0.0), CameraIntrinsics.from_hfov(64, 64, 90), mipmap=False
    )
    tl, tr, bl, br = rgb[24, 24], rgb[24, 40], rgb[40, 24], rgb[40, 40]
    assert tl.argmax() == 0 and tl[1] == 0  # red top-left
    assert tr.argmax() == 1 and tr[0] == 0  # green top-right
    assert bl.argmax() == 2  # blue bottom-left
    assert br[0] > 100 and br[1] > 100 and br[2] == 0  # yellow bottom-right


def test_procedural_scene_round_trips_through_glb_and_cache(apartment, tmp_path):
    path = export_glb(apartment, tmp_path / "apt.glb")
    cache = tmp_path / "cache"
    loaded = load_scene(path, cache_dir=cache)
    assert len(list(cache.glob("*.npz"))) == 1
    cached = load_scene(path, cache_dir=cache)
    assert cached.vertices.tobytes() == loaded.vertices.tobytes()
    assert loaded.num_triangles == apartment.num_triangles
    assert loaded.floor_z == pytest.approx(0.0, abs=1e-4)
    nav = navigability_for(apartment, AgentBodyConfig())
    p = nav.sample_cells(np.random.default_rng(0), nav.largest_component(), 1)[0]
    pose = camera_world_from_cam([p[0], p[1], 0.88], 0.4)
    intr = CameraIntrinsics.from_hfov(48, 48, 90)
    a, da, _ = RaycastRenderer(apartment).render(pose, intr)
    b, db, _ = RaycastRenderer(cached).render(pose, intr)
    np.testing.assert_allclose(da, db, atol=1e-4)
    # Coplanar overlapping faces (wall boxes meeting at corners) may resolve differently
    # once the triangles are regrouped by material; depth is identical.
    assert np.mean(np.abs(a.astype(int) - b.astype(int)) <= 2) > 0.9


def test_load_scene_caches_in_the_user_cache_dir_never_beside_the_mesh(tmp_path, monkeypatch):
    data = tmp_path / "data"
    path = export_glb(box_room(), data / "room.glb")
    root = tmp_path / "cache-root"
    monkeypatch.setenv("ANYIMAGENAV_CACHE_DIR", str(root))
    assert scene_cache_dir() == root / "scenes"
    assert scene_cache_dir(tmp_path / "mine") == tmp_path / "mine"
    first = load_scene(path)
    assert sorted(q.name for q in data.iterdir()) == ["room.glb"]  # nothing beside the scan
    (entry,) = (root / "scenes").glob("room-*.npz")
    again = load_scene(path)
    assert again.vertices.tobytes() == first.vertices.tobytes()
    assert list((root / "scenes").glob("*.npz")) == [entry]
    # Another floor height is another entry; so is an edited file (size/mtime change).
    load_scene(path, floor_z=0.0)
    assert len(list((root / "scenes").glob("*.npz"))) == 2
    export_glb(two_rooms(), path)
    assert load_scene(path).num_triangles == two_rooms().num_triangles
    assert len(list((root / "scenes").glob("*.npz"))) == 3
    assert sorted(q.name for q in data.iterdir()) == ["room.glb"]


def test_scene_cache_dir_defaults_to_the_platform_user_cache(monkeypatch):
    import platformdirs

    monkeypatch.delenv("ANYIMAGENAV_CACHE_DIR", raising=False)
    want = Path(platformdirs.user_cache_dir("anyimagenav", appauthor=False)) / "scenes"
    assert scene_cache_dir() == want
    monkeypatch.setenv("ANYIMAGENAV_CACHE_DIR", "  ")  # blank: ignored
    assert scene_cache_dir() == want


def test_load_scene_without_a_writable_cache_still_loads(tmp_path):
    path = export_glb(box_room(), tmp_path / "room.glb")
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    scene = load_scene(path, cache_dir=blocker / "sub")
    assert scene.num_triangles == box_room().num_triangles
    assert sorted(q.name for q in tmp_path.iterdir()) == ["not-a-dir", "room.glb"]


def test_load_scene_rejects_bad_files(tmp_path):
    with pytest.raises(ConfigError):
        load_scene(tmp_path / "scene.stl")
    with pytest.raises(ConfigError):
        load_scene(tmp_path / "scene")
    with pytest.raises(FileNotFoundError):
        load_scene(tmp_path / "missing.glb")
    with pytest.raises(ConfigError):
        export_glb(box_room(), tmp_path / "x.obj")


def test_y_up_export_and_load_agree(tmp_path):
    scene = box_room()
    path = export_glb(scene, tmp_path / "y.glb", y_up=True)
    back = load_scene(path, up_axis="y", use_cache=False)
    got = np.sort(back.vertices[back.triangles].reshape(-1, 3), axis=0)
    want = np.sort(scene.vertices[scene.triangles].reshape(-1, 3), axis=0)
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_scene_refs_rebuild_scenes(apartment):
    again = scene_from_ref(apartment.ref.to_dict())
    assert again.vertices.tobytes() == apartment.vertices.tobytes()
    with pytest.raises(ConfigError):
        scene_from_ref(SceneRef("memory"))
    with pytest.raises(ConfigError):
        ProceduralSceneConfig.from_params({"no_such_field": 1})
    with pytest.raises(ConfigError):
        ProceduralScene(-1)


def test_scene_validation():
    with pytest.raises(DegenerateInputError):
        MeshBuilder().build()
    scene = box_room()
    with pytest.raises(Exception) as exc:
        type(scene)(
            vertices=scene.vertices,
            triangles=scene.triangles + 10**6,
            tri_uv=scene.tri_uv,
            tri_texture=scene.tri_texture,
            textures=scene.textures,
            tri_color=scene.tri_color,
            tri_object=scene.tri_object,
        )
    assert "triangles" in str(exc.value)


def test_shortest_path_goes_around_the_wall_through_navigable_cells():
    scene = box_room(extra=[((0.0, -3.0), (0.0, 1.0))])
    nav = navigability_for(scene, AgentBodyConfig())
    a, b = np.array([-1.0, -1.0]), np.array([1.0, -1.0])
    path = nav.shortest_path(a, b)
    np.testing.assert_allclose(path[0], a)
    np.testing.assert_allclose(path[-1], b)
    assert path[:, 1].max() > 1.0  # over the wall's end at y = 1
    inner = path[1:-1]
    assert all(nav.navigable[nav.cell_of(p)] for p in inner)
    length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    assert nav.geodesic_distance_m(a, b) * 0.95 < length < nav.geodesic_distance_m(a, b) * 1.15
    assert nav.shortest_path(a, [10.0, 0.0]).shape == (0, 2)


def test_posters_name_their_photographs(apartment):
    posters = [o for o in apartment.objects if o.category == "poster"]
    assert posters and all(o.source for o in posters)
    # Different posters in one scene show different photographs (repeats confuse matching).
    photos = [o.source for o in posters if o.source != "procedural"]
    assert len(photos) == len(set(photos))


def test_block_prefilter_matches_exact_clearance(apartment):
    nav = navigability_for(apartment, AgentBodyConfig())
    rows, cols = np.nonzero(np.isfinite(nav.floor_height))
    pts = nav.spec.cell_to_world(np.stack([rows, cols], 1))
    exact = nav.clearance(pts)[0] >= nav.body.radius_m
    np.testing.assert_array_equal(nav.navigable[rows, cols], exact)


def _render_quadrants(scene, cells):
    r = RaycastRenderer(scene)
    rgb, _, _ = r.render(
        camera_world_from_cam([0, 0, 1], 0.0), CameraIntrinsics.from_hfov(64, 64, 90), mipmap=False
    )
    return [rgb[i, j] for i, j in cells]


def test_obj_texture_orientation(tmp_path):
    cv2 = pytest.importorskip("cv2")
    cv2.imwrite(str(tmp_path / "tex.png"), quadrant_texture()[..., ::-1])
    (tmp_path / "m.mtl").write_text("newmtl m\nKd 1 1 1\nmap_Kd tex.png\n")
    # OBJ texture coordinates have v up: the quad's top-left corner gets (0, 1).
    (tmp_path / "q.obj").write_text(
        "mtllib m.mtl\n"
        "v 2 1 2\nv 2 -1 2\nv 2 -1 0\nv 2 1 0\n"
        "v -3 -3 0\nv 3 -3 0\nv 3 3 0\nv -3 3 0\n"
        "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\n"
        "usemtl m\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 5/4 6/4 7/4\nf 5/4 7/4 8/4\n"
    )
    scene = load_scene(tmp_path / "q.obj", use_cache=False)
    tl, tr, bl, br = _render_quadrants(scene, [(24, 24), (24, 40), (40, 24), (40, 40)])
    assert tl.argmax() == 0 and tl[1] == 0
    assert tr.argmax() == 1 and tr[0] == 0
    assert bl.argmax() == 2
    assert br[0] > 100 and br[1] > 100 and br[2] == 0


def test_ply_vertex_colours_are_interpolated(tmp_path):
    o3d = pytest.importorskip("open3d")
    m = o3d.geometry.TriangleMesh()
    m.vertices = o3d.utility.Vector3dVector(
        np.array(
            [
                [2, 1, 2],
                [2, -1, 2],
                [2, -1, 0],
                [2, 1, 0],
                [-3, -3, 0],
                [3, -3, 0],
                [3, 3, 0],
                [-3, 3, 0],
            ],
            float,
        )
    )
    m.triangles = o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]))
    m.vertex_colors = o3d.utility.Vector3dVector(
        np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]] + [[0.5, 0.5, 0.5]] * 4, float)
    )
    o3d.io.write_triangle_mesh(str(tmp_path / "v.ply"), m)
    scene = load_scene(tmp_path / "v.ply", use_cache=False)
    assert scene.vertex_colors is not None and scene.floor_z == pytest.approx(0.0)
    tl, tr, bl, br = _render_quadrants(scene, [(17, 17), (17, 46), (46, 17), (46, 46)])
    assert tl.argmax() == 0 and tr.argmax() == 1 and br.argmax() == 2  # red, green, blue corners
    assert bl[0] > 150 and bl[1] > 150 and bl[2] < 30  # yellow corner


def test_scenes_pickle_without_their_caches(apartment):
    import pickle

    navigability_for(apartment, AgentBodyConfig())  # fills the cache with open3d objects
    back = pickle.loads(pickle.dumps(apartment))
    assert back.cache == {} and apartment.cache
    assert back.vertices.tobytes() == apartment.vertices.tobytes()
    assert isinstance(back, ProceduralScene) and back.ref == apartment.ref
    assert navigability_for(back, AgentBodyConfig()).navigable.sum() > 0


def test_without_scikit_image_posters_fall_back_to_procedural_pictures(monkeypatch, caplog):
    from anyimagenav.sim import textures

    monkeypatch.setattr(textures, "is_available", lambda name: False)
    with caplog.at_level("WARNING", logger="anyimagenav.sim.textures"):
        scene = ProceduralScene(
            4, ProceduralSceneConfig(texture_size=16, photo_size=32, check_connectivity=False)
        )
    assert "scikit-image is not installed" in caplog.text
    posters = [o for o in scene.objects if o.category == "poster"]
    assert posters and {o.source for o in posters} == {"procedural"}
    assert scene.info["n_photos"] == 0
