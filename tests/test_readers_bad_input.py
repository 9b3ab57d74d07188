"""Episode and scene readers name the file and the field on bad input (issue 14).

Truncated or garbage gzip, binary JSON and wrong field types used to escape as raw
``EOFError``, ``zlib.error``, ``UnicodeDecodeError``, ``ValueError``, ``TypeError`` or
``AttributeError``; a face index out of range as ``IndexError``.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import pytest

from anyimagenav.errors import ConfigError, DegenerateInputError
from anyimagenav.eval import load_episode_file
from anyimagenav.sim import load_episodes, read_habitat_episodes

EPISODE: dict[str, Any] = {
    "episode_id": "e0",
    "task": "imagenav",
    "scene": {"kind": "procedural", "seed": 0},
    "start_xyz": [1.0, 2.0, 0.0],
    "start_yaw_rad": 0.5,
    "goal_world_from_cam": [
        [0.0, 0.0, 1.0, 3.0],
        [-1.0, 0.0, 0.0, 2.0],
        [0.0, -1.0, 0.0, 0.88],
        [0.0, 0.0, 0.0, 1.0],
    ],
    "goal_camera": {"fx": 64.0, "fy": 64.0, "cx": 64.0, "cy": 64.0, "width": 128, "height": 128},
    "geodesic_distance_m": 2.5,
    "difficulty": "easy",
    "settings": {"success_distance_m": 1.0, "max_steps": 500},
    "info": {},
}


def _doc(**changes: Any) -> dict[str, Any]:
    ep = json.loads(json.dumps(EPISODE))
    for key, value in changes.items():
        if "." in key:
            outer, inner = key.split(".")
            ep[outer][inner] = value
        else:
            ep[key] = value
    return {"format": "anyimagenav-episodes", "version": 1, "episodes": [ep]}


@pytest.fixture
def good(tmp_path: Path) -> Path:
    from anyimagenav.sim import episode_file

    doc = _doc()
    doc["format"], doc["version"] = episode_file.EPISODE_FORMAT, episode_file.EPISODE_FORMAT_VERSION
    p = tmp_path / "good.json.gz"
    p.write_bytes(gzip.compress(json.dumps(doc).encode()))
    return p


def test_the_fixture_is_a_valid_file(good: Path) -> None:
    (ep,) = load_episodes(good)
    assert ep.episode_id == "e0" and ep.geodesic_distance_m == 2.5
    assert load_episode_file(good)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("trunc.json.gz", None, "not readable gzip"),
        ("garbage.json.gz", b"\x1f\x8b\x08\x00" + b"garbage" * 20, "not readable gzip"),
        ("binary.json", bytes(range(256)) * 4, "not readable gzip/UTF-8"),
        ("broken.json", b'{"episodes": [', "malformed"),
    ],
)
def test_unreadable_files(
    tmp_path: Path, good: Path, name: str, content: bytes | None, match: str
) -> None:
    p = tmp_path / name
    p.write_bytes(good.read_bytes()[:60] if content is None else content)
    for reader in (load_episodes, read_habitat_episodes, load_episode_file):
        with pytest.raises(ConfigError, match=match) as info:
            reader(p)
        assert name in str(info.value)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"start_xyz": "abc"}, "'start_xyz'"),
        ({"start_xyz": [1.0, 2.0]}, "'start_xyz'"),
        ({"geodesic_distance_m": None}, "'geodesic_distance_m'"),
        ({"start_yaw_rad": "north"}, "'start_yaw_rad'"),
        ({"settings": [1]}, "'settings'"),
        ({"settings.max_steps": "many"}, "'settings.max_steps'"),
        ({"settings.success_distance_m": "far"}, "'settings.success_distance_m'"),
        ({"info": [1, 2]}, "'info'"),
        ({"goal_world_from_cam": [[1, 2], [3, 4]]}, "'goal_world_from_cam'"),
    ],
)
def test_malformed_fields_name_the_file_and_the_field(
    tmp_path: Path, good: Path, change: dict[str, Any], field: str
) -> None:
    from anyimagenav.sim import episode_file

    doc = _doc(**change)
    doc["format"], doc["version"] = episode_file.EPISODE_FORMAT, episode_file.EPISODE_FORMAT_VERSION
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    for reader in (load_episodes, load_episode_file):
        with pytest.raises(ConfigError) as info:
            reader(p)
        msg = str(info.value)
        assert "bad.json" in msg and field in msg, msg


def test_habitat_reader_wrong_types(tmp_path: Path) -> None:
    p = tmp_path / "hab.json"
    p.write_text(
        json.dumps(
            {
                "episodes": [
                    {
                        "episode_id": 1,
                        "scene_id": "gibson/A.glb",
                        "start_position": "abc",
                        "start_rotation": [0, 0, 0, 1],
                        "goals": [{"position": [1.0, 0.0, 2.0]}],
                        "info": {"geodesic_distance": 3.0},
                    }
                ]
            }
        )
    )
    with pytest.raises(ConfigError, match=r"hab\.json episode 0"):
        read_habitat_episodes(p)


def test_scene_with_a_bad_face_index_or_nan_vertex(tmp_path: Path) -> None:
    pytest.importorskip("open3d")
    from anyimagenav.sim import load_scene

    header = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    bad_face = tmp_path / "badface.ply"
    bad_face.write_text(header + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    with pytest.raises(
        DegenerateInputError, match=r"badface\.ply has a face that indexes vertex 7"
    ):
        load_scene(bad_face, cache_dir=tmp_path / "cache")
    nan = tmp_path / "nan.ply"
    nan.write_text(header + "0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(DegenerateInputError, match=r"nan\.ply has 1 vertices with NaN"):
        load_scene(nan, cache_dir=tmp_path / "cache")
