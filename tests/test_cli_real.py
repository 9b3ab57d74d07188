"""End to end with the real agent and simulator (slow): ``anyimagenav episodes``,
``eval`` with the serial, process and Ray executors on the same 6 episodes (exact
agreement), ``report``, and ``demo``. Kept small: 48x48 camera, 20 steps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from anyimagenav.cli import main
from anyimagenav.eval.records import comparable, read_results

pytestmark = pytest.mark.slow

SUMMARY_FIELDS = (
    "n_episodes", "success_rate", "spl", "eps_pos_m_mean", "eps_pos_m_median",
    "eps_head_deg_mean", "eps_head_deg_median", "geometry_calls_mean", "failures",
)  # fmt: skip


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("eps") / "eps.json.gz"
    code = main(["episodes", "--task", "imagenav", "--count", "6", "--seed", "3",
                 "--difficulty", "easy,medium", "--action-space", "discrete",
                 "--resolution", "48x48", "--max-steps", "20", "--n-scenes", "1",
                 "--out", str(path)])  # fmt: skip
    assert code == 0
    return path


def test_episode_set_records_its_task_settings(episode_file: Path) -> None:
    from anyimagenav.eval.episode_io import load_episode_file

    eset = load_episode_file(episode_file)
    assert eset.source_format == "anyimagenav" and len(eset.records) == 6
    s = eset.settings
    assert s["task"] == "imagenav" and s["action_space"] == "discrete"
    assert (s["sensor"]["width"], s["sensor"]["height"]) == (48, 48)
    assert (s["forward_step_m"], s["turn_deg"]) == (0.25, 30.0)
    assert s["success_distance_m"] == 1.0 and s["max_steps"] == 20
    assert [r["difficulty"] for r in eset.records] == ["easy", "medium"] * 3
    assert main(["episodes", "--count", "1", "--out", str(episode_file)]) == 1  # exists


def test_three_executors_agree_exactly(episode_file: Path, tmp_path: Path) -> None:
    runs = {
        "serial": ["--executor", "serial"],
        "process": ["--executor", "process", "--workers", "2"],
        "ray": ["--executor", "ray", "--workers", "2"],
    }
    results = {}
    for name, opts in runs.items():
        if name == "ray":
            pytest.importorskip("ray")
        out = tmp_path / name
        assert main(["eval", "--episodes", str(episode_file), "--out", str(out),
                     "--no-progress", *opts]) == 0  # fmt: skip
        summary = json.loads((out / "summary.json").read_text())
        for key in SUMMARY_FIELDS:
            assert key in summary, key
        assert summary["n_episodes"] == 6 and summary["n_errors"] == 0
        results[name] = {
            r["episode_id"]: comparable(r) for r in read_results(out / "results.jsonl")
        }
    assert results["serial"] == results["process"]
    assert results["serial"] == results["ray"]
    assert main(["report", str(tmp_path / "serial"), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "errors.png").is_file()


def test_demo_writes_video_map_and_metrics(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--max-steps", "25", "--resolution", "64x48",
                 "--fps", "4"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "AnyImageNav demo" in text and str(out) in text
    video = [p for p in out.iterdir() if p.stem == "episode"]
    assert video and video[0].stat().st_size > 0
    assert (out / "bev.png").stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "success",
        "spl",
        "eps_pos_m",
        "eps_head_deg",
        "steps",
        "geometry_calls",
        "failure",
    ):
        assert key in metrics
