"""The ``anyimagenav`` command: help, one-line errors, eval/report/ablate/bench, resume
after a killed run. Uses the synthetic runner (no simulator) so it runs in seconds."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from anyimagenav.cli import build_parser, main
from anyimagenav.eval.records import read_results

SYN = "anyimagenav.eval.synthetic:SyntheticRunner"
SUMMARY_FIELDS = (
    "n_episodes", "success_rate", "spl", "eps_pos_m_mean", "eps_pos_m_median",
    "eps_head_deg_mean", "eps_head_deg_median", "geometry_calls_mean", "failures",
)  # fmt: skip
FAILURES = ("wrong_pose", "goal_not_found", "stuck", "premature_acceptance",
            "correct_region_rejected")  # fmt: skip


def _episode_file(tmp_path: Path, n: int = 6) -> Path:
    diffs = ("easy", "medium", "hard")
    eps = [
        {"episode_id": f"ep{i:02d}", "difficulty": diffs[i % 3],
         "task": "imagenav" if i < n // 2 else "instance_imagenav"}
        for i in range(n)
    ]  # fmt: skip
    path = tmp_path / "eps.json"
    path.write_text(json.dumps({"episodes": eps}))
    return path


def _one_error_line(capsys: pytest.CaptureFixture[str], needle: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("anyimagenav ") and "error:" in err[0]
    assert needle in err[0]


def _snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_help_explains_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for cmd in ("demo", "episodes", "eval", "report", "ablate", "bench"):
        assert cmd in text
    for cmd, opts in {
        "eval": ("--episodes", "--out", "--executor", "--workers", "--ray-address", "--resume",
                 "--scene-dir", "--config"),
        "episodes": ("--task", "--count", "--seed", "--difficulty", "--action-space", "--scene"),
        "demo": ("--out",),
        "ablate": ("--presets", "--list"),
    }.items():  # fmt: skip
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = capsys.readouterr().out
        for opt in opts:
            assert opt in text, (cmd, opt)
    # Every option has a help text.
    for action in build_parser()._actions:
        assert action.help or action.dest in ("help", "command")


def test_no_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_eval_writes_results_and_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    eps = _episode_file(tmp_path)
    out = tmp_path / "run"
    code = main(["eval", "--episodes", str(eps), "--out", str(out), "--runner", SYN,
                 "--no-progress"])  # fmt: skip
    assert code == 0
    assert "6 episodes" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    for key in SUMMARY_FIELDS:
        assert key in summary
    for label in FAILURES:
        assert isinstance(summary["failures"][label], int)
    lines = (out / "results.jsonl").read_text().splitlines()
    assert len(lines) == 6
    rec = json.loads(lines[0])
    for key in ("episode_id", "metrics", "failure", "geometry_calls", "steps", "wall_time_s",
                "status"):  # fmt: skip
        assert key in rec


def test_bad_inputs_are_one_line_errors_and_lose_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    eps = _episode_file(tmp_path)
    out = tmp_path / "run"
    assert main(["eval", "--episodes", str(eps), "--out", str(out), "--runner", SYN,
                 "--no-progress"]) == 0  # fmt: skip
    capsys.readouterr()
    before = _snapshot(out)
    base = ["eval", "--episodes", str(eps), "--runner", SYN, "--no-progress"]

    # The output directory exists and --resume is not given.
    assert main([*base, "--out", str(out)]) == 1
    _one_error_line(capsys, "already exists; pass --resume")
    # A malformed episode file.
    bad = tmp_path / "bad.json"
    bad.write_text('{"episodes": [{"episode_id": "a"},')
    assert main(["eval", "--episodes", str(bad), "--out", str(out), "--runner", SYN]) == 1
    _one_error_line(capsys, "malformed episode file")
    nolist = tmp_path / "nolist.json"
    nolist.write_text('{"episodes": [{"no_id": 1}]}')
    assert main(["eval", "--episodes", str(nolist), "--out", str(out), "--runner", SYN]) == 1
    _one_error_line(capsys, "has no 'episode_id'")
    assert main(["eval", "--episodes", str(tmp_path / "missing.json"), "--out", str(out)]) == 1
    _one_error_line(capsys, "does not exist")
    # An unknown preset, on a fresh directory: nothing is created.
    fresh = tmp_path / "fresh"
    assert main([*base, "--out", str(fresh), "--config", "tau_0.3"]) == 1
    _one_error_line(capsys, "unknown config preset 'tau_0.3'")
    assert not fresh.exists()
    # An unreachable Ray address.
    assert main([*base, "--out", str(fresh), "--executor", "ray", "--ray-address",
                 "127.0.0.1:9"]) == 1  # fmt: skip
    _one_error_line(capsys, "cannot reach the Ray cluster")
    assert not fresh.exists()
    # Resuming with a different config is refused.
    assert main([*base, "--out", str(out), "--resume", "--config", "tau_005"]) == 1
    _one_error_line(capsys, "config differs")
    # Nothing already written changed.
    assert _snapshot(out) == before


def test_resume_after_killing_a_run_half_way(tmp_path: Path) -> None:
    eps = _episode_file(tmp_path, n=8)
    out = tmp_path / "run"
    cfg = tmp_path / "slow.json"
    cfg.write_text(json.dumps({"synthetic": {"sleep_s": 0.4}}))
    cmd = [sys.executable, "-m", "anyimagenav.cli", "eval", "--episodes", str(eps), "--out",
           str(out), "--runner", SYN, "--config", str(cfg), "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            if results.exists() and results.read_text().count("\n") >= 3:
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    first = results.read_text()
    k = first.count("\n")
    assert 3 <= k < 8, k
    done_before = [json.loads(line)["episode_id"] for line in first.splitlines()]
    assert main([*cmd[3:], "--resume"]) == 0
    text = results.read_text()
    assert text.startswith(first)  # finished lines untouched
    ids = [r["episode_id"] for r in read_results(results)]
    assert sorted(ids) == [f"ep{i:02d}" for i in range(8)]  # every episode exactly once
    assert ids[:k] == done_before
    assert json.loads((out / "summary.json").read_text())["n_episodes"] == 8


def test_report_tables_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    eps = _episode_file(tmp_path, n=9)
    out = tmp_path / "run"
    main(["eval", "--episodes", str(eps), "--out", str(out), "--runner", SYN, "--no-progress"])
    capsys.readouterr()
    rep = tmp_path / "rep"
    assert main(["report", str(out), "--out", str(rep)]) == 0
    md = capsys.readouterr().out
    for needle in ("difficulty=easy", "difficulty=hard", "task=imagenav",
                   "task=instance_imagenav", "Wrong pose estimation", "Correct region rejected",
                   "| Total |"):  # fmt: skip
        assert needle in md
    data = json.loads((rep / "report.json").read_text())
    rows = data["runs"]["run"]["results"]
    assert rows[0]["group"] == "all" and rows[0]["n"] == 9
    shares = [f["share"] for f in data["runs"]["run"]["failures"] if f["share"] is not None]
    assert not shares or abs(sum(shares) - 1.0) < 1e-9
    assert (rep / "errors.png").stat().st_size > 1000
    assert main(["report", str(tmp_path / "nothing")]) == 1
    _one_error_line(capsys, "no results.jsonl")


def test_ablate_runs_presets_into_one_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    eps = _episode_file(tmp_path, n=4)
    out = tmp_path / "abl"
    assert main(["ablate", "--episodes", str(eps), "--out", str(out), "--presets",
                 "full,tau_005,no_refinement", "--runner", SYN, "--no-progress"]) == 0  # fmt: skip
    md = capsys.readouterr().out
    assert "confidence threshold tau = 0.05" in md and "Full AnyImageNav" in md
    table = json.loads((out / "ablation.json").read_text())
    assert [r["name"] for r in table["rows"]] == ["full", "tau_005", "no_refinement"]
    assert all(r["status"] == "ok" and r["n_episodes"] == 4 for r in table["rows"])
    # The synthetic runner ignores the agent config, so every row is the same.
    assert len({r["success_rate"] for r in table["rows"]}) == 1
    assert (out / "tau_005" / "results.jsonl").is_file()
    assert main(["ablate", "--episodes", str(eps), "--out", str(tmp_path / "x"), "--presets",
                 "full,nonsense", "--runner", SYN]) == 1  # fmt: skip
    _one_error_line(capsys, "unknown ablation preset(s) ['nonsense']")
    assert not (tmp_path / "x").exists()
    assert main(["ablate", "--list"]) == 0
    listing = capsys.readouterr().out
    for name in ("s_only", "d_only", "e_only", "plain_fmm", "theta_0010", "theta_0018", "clip",
                 "tau_005", "tau_015", "short_mem_2", "short_mem_6", "no_refinement"):  # fmt: skip
        assert name in listing


def test_bench_runs_scripts_and_prints_final_lines(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "bench_a.py").write_text('print("| a | 1 |")\nprint(\'{"a_ms": 1.5}\')\n')
    (tmp_path / "bench_b.py").write_text('import sys\nprint("oops")\nsys.exit(3)\n')
    assert main(["bench", "--dir", str(tmp_path), "--list"]) == 0
    assert "a " in capsys.readouterr().out
    assert main(["bench", "a", "--dir", str(tmp_path)]) == 0
    assert '{"a_ms": 1.5}' in capsys.readouterr().out
    assert main(["bench", "--dir", str(tmp_path)]) == 1  # b fails
    assert "b failed with exit status 3" in capsys.readouterr().err
    assert main(["bench", "zzz", "--dir", str(tmp_path)]) == 1
    _one_error_line(capsys, "unknown benchmark")


def test_bench_all_names_the_scripts_that_need_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "bench_a.py").write_text("print('{\"a_ms\": 1.5}')\n")
    (tmp_path / "bench_split.py").write_text(
        'import sys\nBENCH_NEEDS_ARGS = "--split"\n'
        'print(\'{"args": "%s"}\' % " ".join(sys.argv[1:]))\n'
        "sys.exit(0 if sys.argv[1:] else 2)\n"
    )
    assert main(["bench", "--dir", str(tmp_path)]) == 0  # all: the one needing args is named
    out = capsys.readouterr().out
    assert "== split: skipped, needs --split" in out and '{"a_ms": 1.5}' in out
    assert main(["bench", "split", "--dir", str(tmp_path), "--bench-args", "--split", "dev"]) == 0
    assert '{"args": "--split dev"}' in capsys.readouterr().out
    assert main(["bench", "split", "--dir", str(tmp_path)]) == 1  # by name it runs, and fails


def test_every_benchmark_runs_or_says_what_it_needs() -> None:
    import re

    bench_dir = Path(__file__).resolve().parents[1] / "benchmarks"
    for script in sorted(bench_dir.glob("bench_*.py")):
        text = script.read_text(encoding="utf-8")
        if "required=True" in text:
            assert re.search(r"^BENCH_NEEDS_ARGS = ", text, re.MULTILINE), script.name


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["episodes", "--count", "3", "--difficulty", "easy,insane", "--out", "x.json"])
    assert exc.value.code == 2
    assert "difficulties" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["eval", "--episodes", "e.json", "--out", "o", "--workers", "0"])


def test_ctrl_c_stops_a_process_pool_run_at_once_and_it_resumes(tmp_path: Path) -> None:
    # 12 episodes of 1.5 s on 2 workers: about 9 s of run left after the first result,
    # so the interrupt lands mid-run even on a loaded machine.
    eps = _episode_file(tmp_path, n=12)
    out = tmp_path / "run"
    cfg = tmp_path / "slow.json"
    cfg.write_text(json.dumps({"synthetic": {"sleep_s": 1.5}}))
    cmd = [sys.executable, "-m", "anyimagenav.cli", "eval", "--episodes", str(eps), "--out",
           str(out), "--runner", SYN, "--config", str(cfg), "--no-progress",
           "--executor", "process", "--workers", "2"]  # fmt: skip
    # The run gets Ctrl-C's default disposition, as from a terminal: under a background
    # job of a non-interactive shell (``cmd &``) SIGINT is inherited as ignored, and
    # the run would rightly ignore it too.
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    results = out / "results.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (results.exists() and results.read_text()):
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert time.monotonic() - t0 < 10  # the episodes in flight are not waited for
    assert err.strip().splitlines() == [
        "anyimagenav eval: interrupted; finished results are saved (rerun with --resume to continue)"
    ]
    k = results.read_text().count("\n")
    assert 1 <= k < 12
    assert main([*cmd[3:], "--resume"]) == 0
    ids = sorted(r["episode_id"] for r in read_results(results))
    assert ids == [f"ep{i:02d}" for i in range(12)]
