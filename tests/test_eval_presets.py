"""Run configurations: JSON overrides on frozen configs, presets, the ablation rows
applied to the real AgentConfig, and episode files (ours and habitat-lab's)."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.eval.episode_io import load_episode_file
from anyimagenav.eval.episode_set import read_json_file
from anyimagenav.eval.presets import ABLATIONS, PRESETS, resolve_config
from anyimagenav.overrides import apply_overrides, merge_overrides, nest_dotted


@dataclasses.dataclass(frozen=True, slots=True)
class Inner:
    a: int = 1
    t: tuple[int, ...] = (1, 2)

    def __post_init__(self) -> None:
        if self.a < 0:
            raise ConfigError("Inner.a must be >= 0")


@dataclasses.dataclass(frozen=True, slots=True)
class Outer:
    inner: Inner = dataclasses.field(default_factory=Inner)
    x: float = 0.5
    opts: dict[str, int] = dataclasses.field(default_factory=dict)
    lazy: Inner | None = None


def test_nest_and_merge() -> None:
    assert nest_dotted({"a.b": 1, "a": {"c": 2}, "d": 3}) == {"a": {"b": 1, "c": 2}, "d": 3}
    assert merge_overrides({"a": {"b": 1}}, {"a.c": 2, "a.b": 5}) == {"a": {"b": 5, "c": 2}}
    with pytest.raises(ConfigError, match="both a value and a section"):
        nest_dotted({"a": 1, "a.b": 2})


def test_apply_overrides_nested_dotted_and_coerced() -> None:
    o = apply_overrides(
        Outer(), {"inner.a": 3, "x": 0.25, "inner": {"t": [4, 5]}, "opts": {"k": 1}}
    )
    assert o == Outer(Inner(3, (4, 5)), 0.25, {"k": 1})
    assert Outer() == Outer(Inner(1, (1, 2)), 0.5)  # the original is untouched
    o = apply_overrides(Outer(), {"lazy.a": 7}, default_types={"lazy": Inner})
    assert o.lazy == Inner(7)


def test_apply_overrides_names_bad_keys_and_values() -> None:
    with pytest.raises(ConfigError, match=r"unknown config key 'inner\.b'; valid keys here: a, t"):
        apply_overrides(Outer(), {"inner.b": 1})
    with pytest.raises(ConfigError, match="'inner' is a section"):
        apply_overrides(Outer(), {"inner": 3})
    with pytest.raises(ConfigError, match=r"inner: Inner\.a must be >= 0"):
        apply_overrides(Outer(), {"inner": {"a": -1}}, prefix="")


def test_resolve_config_presets_files_inline(tmp_path: Path) -> None:
    assert resolve_config(None) == {}
    assert resolve_config("tau_005") == {"agent": {"verifier": {"tau": 0.05}}}
    cfg = resolve_config("tau_005")
    cfg["agent"]["verifier"]["tau"] = 9  # a copy: the preset is unchanged
    assert PRESETS["tau_005"].config["agent"]["verifier"]["tau"] == 0.05
    f = tmp_path / "c.json"
    f.write_text('{"agent": {"max_steps": 7}}')
    assert resolve_config(str(f)) == {"agent": {"max_steps": 7}}
    assert resolve_config('{"sim": {"turn_deg": 15}}') == {"sim": {"turn_deg": 15}}
    with pytest.raises(ConfigError, match="unknown config preset 'nope'"):
        resolve_config("nope")
    f.write_text("{bad")
    with pytest.raises(ConfigError, match="not valid JSON"):
        resolve_config(str(f))
    with pytest.raises(ConfigError, match="unknown top-level config keys"):
        resolve_config('{"agnt": {}}')
    f.write_text("[1]")
    with pytest.raises(ConfigError, match="JSON object"):
        resolve_config(str(f))


def test_ablation_rows_are_the_papers() -> None:
    names = [p.name for p in ABLATIONS]
    assert names == ["full", "s_only", "d_only", "e_only", "plain_fmm", "theta_0010",
                     "theta_0018", "clip", "tau_005", "tau_015", "short_mem_2", "short_mem_6",
                     "no_refinement", "gated"]  # fmt: skip


def test_every_ablation_preset_builds_a_valid_agent_config() -> None:
    agent_runner = pytest.importorskip("anyimagenav.apps.agent_runner")
    expect = {
        "s_only": lambda a: (
            (a.scorer.w_s, a.scorer.w_d, a.scorer.w_h, a.scorer.w_e) == (1, 0, 0, 0)
        ),
        "d_only": lambda a: (a.scorer.w_s, a.scorer.w_d, a.scorer.w_e) == (0, 1, 0),
        "e_only": lambda a: (a.scorer.w_s, a.scorer.w_d, a.scorer.w_e) == (0, 0, 1),
        "plain_fmm": lambda a: a.local_planner == "plain",
        "theta_0010": lambda a: (a.gate.mode, a.gate.absolute_theta) == ("absolute", 0.0010),
        "theta_0018": lambda a: (a.gate.mode, a.gate.absolute_theta) == ("absolute", 0.0018),
        "clip": lambda a: a.backends.feature == "clip",
        "tau_005": lambda a: a.verifier.tau == 0.05,
        "tau_015": lambda a: a.verifier.tau == 0.15,
        "short_mem_2": lambda a: a.keyframes.short_m == 2,
        "short_mem_6": lambda a: a.keyframes.short_m == 6,
        "no_refinement": lambda a: a.refiner.enabled is False,
        "gated": lambda a: a.cascade.gate_always_open is False,
    }
    for p in ABLATIONS:
        agent_cfg, _, _ = agent_runner.build_configs(p.config)
        if p.name in expect:
            assert expect[p.name](agent_cfg), p.name
    with pytest.raises(ConfigError, match=r"agent\.verifier"):
        agent_runner.build_configs({"agent": {"verifier": {"tua": 1}}})


def test_task_settings_reach_the_simulator_and_the_agent() -> None:
    agent_runner = pytest.importorskip("anyimagenav.apps.agent_runner")
    task = {"action_space": "continuous", "sensor": {"width": 64, "height": 48, "hfov_deg": 79.0},
            "forward_step_m": 0.2, "turn_deg": 15.0, "max_steps": 77}  # fmt: skip
    agent_cfg, sim_cfg, _ = agent_runner.build_configs({"task": task, "sim": {"look_deg": 20.0}})
    assert (sim_cfg.sensor.width, sim_cfg.sensor.height, sim_cfg.sensor.hfov_deg) == (64, 48, 79.0)
    assert (sim_cfg.forward_step_m, sim_cfg.turn_deg, sim_cfg.look_deg) == (0.2, 15.0, 20.0)
    assert agent_cfg.actions.mode == "continuous"
    assert (agent_cfg.actions.forward_step_m, agent_cfg.actions.turn_deg) == (0.2, 15.0)
    assert agent_cfg.max_steps == 77


def test_read_json_file_gz_and_errors(tmp_path: Path) -> None:
    p = tmp_path / "e.json.gz"
    p.write_bytes(gzip.compress(b'{"episodes": [{"episode_id": 3}]}'))
    assert read_json_file(p) == {"episodes": [{"episode_id": 3}]}
    eset = load_episode_file(p)
    assert eset.records == [{"episode_id": "3"}] and eset.source_format == "records"
    p.write_bytes(b"\x1f\x8bnot gzip")
    with pytest.raises(ConfigError, match="not readable"):
        read_json_file(p)
    q = tmp_path / "empty.json"
    q.write_text('{"episodes": []}')
    with pytest.raises(ConfigError, match="no episodes"):
        load_episode_file(q)
    q.write_text('{"foo": 1}')
    with pytest.raises(ConfigError, match="expected a list of episodes"):
        load_episode_file(q)


GIBSON = (
    Path(__file__).resolve().parents[1].parent / "shared/data/gibson-imagenav-val/Cantwell.json.gz"
)


@pytest.mark.skipif(not GIBSON.is_file(), reason="the Gibson ImageNav split is not on this machine")
def test_habitat_episode_file_with_scene_dir(tmp_path: Path) -> None:
    pytest.importorskip("anyimagenav.sim.episode")
    eset = load_episode_file(GIBSON, scene_dir=tmp_path)
    assert eset.source_format == "habitat"
    assert eset.settings["task"] == "imagenav" and eset.settings["success_distance_m"] == 1.0
    assert eset.settings["turn_deg"] == 30.0 and eset.settings["forward_step_m"] == 0.25
    rec = eset.records[0]
    assert rec["scene_id"] and rec["difficulty"] in ("easy", "medium", "hard", "extra")
    assert rec["episode"]["scene"]["path"].startswith(str(tmp_path))
    assert len({r["episode_id"] for r in eset.records}) == len(eset.records)
    json.dumps(eset.records[:5], allow_nan=False)
    with pytest.raises(ConfigError, match="--scene-dir"):
        load_episode_file(GIBSON, scene_dir=tmp_path / "missing")


def test_resolve_scene_path_drops_leading_folders(tmp_path: Path) -> None:
    from anyimagenav.eval.sim_episodes import resolve_scene_path

    (tmp_path / "gibson").mkdir()
    (tmp_path / "gibson" / "Cantwell.glb").write_bytes(b"")
    (tmp_path / "abc.glb").write_bytes(b"")
    sid = "data/scene_datasets/gibson/Cantwell.glb"
    assert resolve_scene_path(tmp_path, sid) == str(tmp_path / "gibson" / "Cantwell.glb")
    assert resolve_scene_path(tmp_path, "hm3d/val/00800-x/abc.basis.glb") == str(
        tmp_path / "abc.glb"
    )
    assert resolve_scene_path(tmp_path, "gibson/Nowhere.glb") is None


@pytest.mark.skipif(not GIBSON.is_file(), reason="the Gibson ImageNav split is not on this machine")
def test_eval_of_a_habitat_file_without_meshes_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("anyimagenav.sim.episode")
    from anyimagenav.cli import main

    (tmp_path / "scenes" / "gibson").mkdir(parents=True)
    out = tmp_path / "run"
    assert main(["eval", "--episodes", str(GIBSON), "--out", str(out), "--scene-dir",
                 str(tmp_path / "scenes")]) == 1  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scene mesh files are missing" in err[0]
    assert not out.exists()
    (tmp_path / "scenes" / "gibson" / "Cantwell.glb").write_bytes(b"")
    eset = load_episode_file(GIBSON, scene_dir=tmp_path / "scenes")
    assert eset.records[0]["episode"]["scene"]["path"] == str(
        tmp_path / "scenes/gibson/Cantwell.glb"
    )
