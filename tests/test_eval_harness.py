"""Evaluation harness: seeds, crash-safe records, executors, resume, summary.

Uses the cheap synthetic runner so the executor logic is tested in seconds.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.eval.executors import ProcessExecutor, SerialExecutor, make_executor
from anyimagenav.eval.harness import evaluate
from anyimagenav.eval.progress import ProgressBar
from anyimagenav.eval.records import (
    FAILURE_LABELS,
    ResultsWriter,
    comparable,
    encode_record,
    latest_by_id,
    read_results,
)
from anyimagenav.eval.runner import EpisodeTask, execute_task, load_runner
from anyimagenav.eval.seeds import episode_seed
from anyimagenav.eval.summary import SUMMARY_KEYS, summarize

SYN = "anyimagenav.eval.synthetic:SyntheticRunner"


def _episodes(n: int) -> list[dict[str, Any]]:
    diffs = ("easy", "medium", "hard")
    return [
        {"episode_id": f"ep{i:02d}", "difficulty": diffs[i % 3], "task": "imagenav"}
        for i in range(n)
    ]


def _by_id(path: Path) -> dict[str, dict[str, Any]]:
    return {k: comparable(v) for k, v in latest_by_id(read_results(path)).items()}


# --- seeds -------------------------------------------------------------------------


def test_episode_seed_is_sha256_of_seed_and_id() -> None:
    digest = hashlib.sha256(b"7\x1fep-1").digest()
    assert episode_seed(7, "ep-1") == int.from_bytes(digest[:8], "little") >> 1
    assert episode_seed(7, "ep-1") != episode_seed(8, "ep-1")
    assert episode_seed(7, "ep-1") != episode_seed(7, "ep-2")
    assert 0 <= episode_seed(0, "") < 2**63


# --- records -----------------------------------------------------------------------


def test_writer_reader_round_trip_and_torn_tail(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    with ResultsWriter(path) as w:
        w.write({"episode_id": "a", "status": "ok", "metrics": {"spl": 0.5}})
        w.write({"episode_id": "b", "status": "error", "metrics": {}})
    # A kill in the middle of a write leaves a line without its newline.
    with open(path, "a", encoding="utf-8") as fh:
        fh.write('{"episode_id": "c", "sta')
    assert [r["episode_id"] for r in read_results(path)] == ["a", "b"]
    with ResultsWriter(path) as w:  # reopening cuts the torn line before appending
        w.write({"episode_id": "b", "status": "ok", "metrics": {}})
    recs = read_results(path)
    assert [r["episode_id"] for r in recs] == ["a", "b", "b"]
    assert latest_by_id(recs)["b"]["status"] == "ok"
    assert path.read_text().count("\n") == 3


def test_malformed_results_line_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    path.write_text('{"episode_id": "a"}\nnot json\n')
    with pytest.raises(ConfigError, match=r"r.jsonl:2"):
        read_results(path)
    path.write_text('{"no_id": 1}\n')
    with pytest.raises(ConfigError, match="episode_id"):
        read_results(path)
    with pytest.raises(ConfigError, match="does not exist"):
        read_results(tmp_path / "missing.jsonl")


def test_nan_is_never_written() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        encode_record({"episode_id": "a", "metrics": {"spl": float("nan")}})


# --- runner ------------------------------------------------------------------------


def test_execute_task_records_errors_and_lets_system_exit_through(tmp_path: Path) -> None:
    cfg = {"synthetic": {"fail_ids": ["x"]}}
    bad = execute_task(EpisodeTask({"episode_id": "x"}, seed=1, config=cfg, runner=SYN))
    assert bad["status"] == "error"
    assert "synthetic failure in episode x" in bad["error"]
    assert "Traceback" in bad["error"]
    good = execute_task(EpisodeTask({"episode_id": "y"}, seed=1, config=cfg, runner=SYN))
    assert good["status"] == "ok" and good["error"] is None
    assert set(good["metrics"]) >= {"success", "spl", "eps_pos_m", "eps_head_deg"}
    # A runner that cannot be imported is an episode error, not a crash.
    missing = execute_task(EpisodeTask({"episode_id": "z"}, seed=1, runner="no.such:thing"))
    assert missing["status"] == "error" and "cannot import" in missing["error"]
    runner = load_runner("anyimagenav.eval.synthetic:SyntheticRunner")
    with pytest.raises(SystemExit):
        runner(
            {"episode_id": "q"},
            {"synthetic": {"crash_once_at": "q", "crash_marker": str(tmp_path / "m")}},
            0,
        )
    runner(
        {"episode_id": "q"},
        {"synthetic": {"crash_once_at": "q", "crash_marker": str(tmp_path / "m")}},
        0,
    )


def test_load_runner_rejects_bad_paths() -> None:
    with pytest.raises(ConfigError, match="expected"):
        load_runner("nodots")
    with pytest.raises(ConfigError, match="no callable"):
        load_runner("anyimagenav.eval.seeds:nothing_here")


# --- summary -----------------------------------------------------------------------


def test_summary_hand_worked() -> None:
    recs = [
        {"episode_id": "a", "status": "ok", "failure": None, "geometry_calls": 2, "steps": 10,
         "metrics": {"success": 1.0, "spl": 0.5, "eps_pos_m": 0.1, "eps_head_deg": 2.0}},
        {"episode_id": "b", "status": "ok", "failure": "stuck", "geometry_calls": 4, "steps": 30,
         "metrics": {"success": 0.0, "spl": 0.0, "eps_pos_m": 3.0, "eps_head_deg": 90.0}},
        {"episode_id": "c", "status": "ok", "failure": "weird", "geometry_calls": 0, "steps": 20,
         "metrics": {"success": 0.0, "spl": 0.0, "eps_pos_m": 0.4, "eps_head_deg": 10.0}},
        {"episode_id": "d", "status": "error", "metrics": {}, "wall_time_s": 1.5},
    ]  # fmt: skip
    s = summarize(recs)
    assert tuple(s) == SUMMARY_KEYS
    assert s["n_episodes"] == 4 and s["n_ok"] == 3 and s["n_errors"] == 1
    assert s["success_rate"] == pytest.approx(1 / 3)
    assert s["spl"] == pytest.approx(0.5 / 3)
    assert s["eps_pos_m_mean"] == pytest.approx(3.5 / 3)
    assert s["eps_pos_m_median"] == pytest.approx(0.4)
    assert s["eps_head_deg_median"] == pytest.approx(10.0)
    assert s["geometry_calls_mean"] == pytest.approx(2.0)
    assert s["n_failed"] == 2
    assert s["failures"] == {**{k: 0 for k in FAILURE_LABELS}, "stuck": 1, "other": 1}
    assert s["wall_time_s_total"] == pytest.approx(1.5)


def test_summary_of_nothing_is_null_not_nan() -> None:
    s = summarize([])
    assert s["n_episodes"] == 0
    assert s["success_rate"] is None and s["eps_pos_m_median"] is None
    json.dumps(s, allow_nan=False)


# --- evaluate ----------------------------------------------------------------------


def test_evaluate_writes_results_summary_and_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    eps = _episodes(6)
    s = evaluate(eps, out, config={"synthetic": {"fail_ids": ["ep01"]}}, runner=SYN, progress=False)
    assert (out / "results.jsonl").is_file() and (out / "run.json").is_file()
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == s
    for key in ("n_episodes", "success_rate", "spl", "eps_pos_m_mean", "eps_pos_m_median",
                "eps_head_deg_mean", "eps_head_deg_median", "geometry_calls_mean", "failures"):  # fmt: skip
        assert key in s
    assert set(FAILURE_LABELS) <= set(s["failures"])
    assert s["n_episodes"] == 6 and s["n_errors"] == 1
    recs = read_results(out / "results.jsonl")
    assert [r["episode_id"] for r in recs] == [e["episode_id"] for e in eps]
    for r in recs:
        assert {"episode_id", "metrics", "failure", "geometry_calls", "steps", "wall_time_s",
                "status", "seed"} <= set(r)  # fmt: skip
        assert r["seed"] == episode_seed(0, r["episode_id"])
        assert r["difficulty"] in ("easy", "medium", "hard")


def test_existing_out_dir_without_resume_is_refused_and_untouched(tmp_path: Path) -> None:
    out = tmp_path / "run"
    evaluate(_episodes(3), out, runner=SYN, progress=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(ConfigError, match="already exists; pass --resume"):
        evaluate(_episodes(3), out, runner=SYN, progress=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_bad_episode_sets_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unique"):
        evaluate([{"episode_id": "a"}, {"episode_id": "a"}], tmp_path / "x", runner=SYN)
    with pytest.raises(ConfigError, match=r"episodes\[1\]"):
        evaluate([{"episode_id": "a"}, {}], tmp_path / "x", runner=SYN)
    with pytest.raises(ConfigError, match="JSON"):
        evaluate([{"episode_id": "a"}], tmp_path / "x", config={"f": float("inf")}, runner=SYN)
    assert not (tmp_path / "x").exists()


def test_resume_after_crash_runs_only_the_rest(tmp_path: Path) -> None:
    out = tmp_path / "run"
    eps = _episodes(8)
    crash = {"synthetic": {"crash_once_at": "ep03", "crash_marker": str(tmp_path / "m")}}
    with pytest.raises(SystemExit):
        evaluate(eps, out, config=crash, runner=SYN, progress=False)
    first = (out / "results.jsonl").read_text()
    assert first.count("\n") == 3
    # Same settings required: a different config is refused, nothing is lost.
    with pytest.raises(ConfigError, match="config differs"):
        evaluate(eps, out, config={}, runner=SYN, resume=True, progress=False)
    with pytest.raises(ConfigError, match=r"base_seed \(--seed\) differs"):
        evaluate(eps, out, config=crash, base_seed=1, runner=SYN, resume=True, progress=False)
    with pytest.raises(ConfigError, match="episode set"):
        evaluate(eps[:5], out, config=crash, runner=SYN, resume=True, progress=False)
    assert (out / "results.jsonl").read_text() == first
    s = evaluate(eps, out, config=crash, runner=SYN, resume=True, progress=False)
    text = (out / "results.jsonl").read_text()
    assert text.startswith(first)
    ids = [r["episode_id"] for r in read_results(out / "results.jsonl")]
    assert ids == [e["episode_id"] for e in eps]  # each exactly once, none redone
    assert s["n_episodes"] == 8 and s["n_ok"] == 8
    # A clean full run gives the same per-episode results.
    evaluate(eps, tmp_path / "ref", config=crash, runner=SYN, progress=False)
    assert _by_id(out / "results.jsonl") == _by_id(tmp_path / "ref/results.jsonl")


def test_resume_retries_errors_only(tmp_path: Path) -> None:
    out = tmp_path / "run"
    eps = _episodes(4)
    s1 = evaluate(
        eps, out, config={"synthetic": {"fail_ids": ["ep02"]}}, runner=SYN, progress=False
    )
    assert s1["n_errors"] == 1
    # Same config: the error is retried (and fails again), the others are skipped.
    s2 = evaluate(
        eps, out, config={"synthetic": {"fail_ids": ["ep02"]}}, runner=SYN, resume=True,
        progress=False,
    )  # fmt: skip
    recs = read_results(out / "results.jsonl")
    assert [r["episode_id"] for r in recs] == ["ep00", "ep01", "ep02", "ep03", "ep02"]
    assert s2["n_errors"] == 1 and s2["n_episodes"] == 4


def test_serial_and_process_executors_agree(tmp_path: Path) -> None:
    eps = _episodes(7)
    cfg = {"synthetic": {"fail_ids": ["ep04"]}}
    evaluate(eps, tmp_path / "s", config=cfg, runner=SYN, executor="serial", progress=False)
    evaluate(eps, tmp_path / "p", config=cfg, runner=SYN, executor="process", workers=2,
             progress=False)  # fmt: skip
    s, p = _by_id(tmp_path / "s/results.jsonl"), _by_id(tmp_path / "p/results.jsonl")
    # Tracebacks name the same error; compare everything else exactly.
    for d in (s, p):
        d["ep04"]["error"] = d["ep04"]["error"].strip().splitlines()[-1]
    assert s == p
    workers = {r["worker"] for r in read_results(tmp_path / "p/results.jsonl")}
    assert len(workers) >= 1 and all(w.startswith("pid:") for w in workers)


@pytest.mark.slow
def test_ray_executor_agrees_on_a_local_two_cpu_cluster(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    eps = _episodes(6)
    evaluate(eps, tmp_path / "s", runner=SYN, progress=False)
    home = Path.home() / ".ray" / "auth_token"
    existed = home.exists()
    evaluate(eps, tmp_path / "r", runner=SYN, executor="ray", workers=2, progress=False)
    assert _by_id(tmp_path / "s/results.jsonl") == _by_id(tmp_path / "r/results.jsonl")
    # A second local cluster in the same process (Ray caches its auth token per process).
    evaluate(eps[:2], tmp_path / "r2", runner=SYN, executor="ray", workers=1, progress=False)
    assert len(read_results(tmp_path / "r2/results.jsonl")) == 2
    assert home.exists() == existed  # our local cluster writes no token to the home dir


def test_make_executor_names() -> None:
    assert isinstance(make_executor("serial"), SerialExecutor)
    assert isinstance(make_executor("process", 2), ProcessExecutor)
    with pytest.raises(ConfigError, match="unknown executor"):
        make_executor("threads")
    with pytest.raises(ConfigError, match="workers"):
        make_executor("process", 0)


def test_unreachable_ray_address_is_one_clear_error() -> None:
    pytest.importorskip("ray")
    from anyimagenav.eval.records import EvalError

    with pytest.raises(EvalError, match=r"cannot reach the Ray cluster at '127\.0\.0\.1:9'"):
        make_executor("ray", 2, "127.0.0.1:9")
    with pytest.raises(ConfigError, match="host:port"):
        make_executor("ray", 2, "nonsense")


def test_progress_bar_shows_live_sr_and_errors() -> None:
    buf = io.StringIO()
    bar = ProgressBar(4, stream=buf)
    bar.update({"status": "ok", "metrics": {"success": 1.0, "eps_pos_m": 0.2, "eps_head_deg": 3}})
    bar.update({"status": "error"})
    bar.update({"status": "ok", "metrics": {"success": 0.0, "eps_pos_m": 2.0, "eps_head_deg": 9}})
    line = bar.line()
    assert "3/4" in line and "SR 0.500" in line and "err 1" in line
    assert "\r" not in buf.getvalue()  # not a terminal: plain lines
