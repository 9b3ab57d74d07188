"""Fault injection for the evaluation harness (issue 14): hangs, segfaults, killed runs.

Every episode is recorded exactly once with a reason, the run goes on, resume does not
retry a crashing episode unless asked, and no process outlives the run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.eval.executors import ProcessExecutor, SerialExecutor, make_executor
from anyimagenav.eval.harness import evaluate
from anyimagenav.eval.records import ErrorKind, read_results

SYN = "anyimagenav.eval.synthetic:SyntheticRunner"


def _episodes(n: int) -> list[dict[str, object]]:
    return [{"episode_id": f"ep{i:02d}", "task": "imagenav"} for i in range(n)]


def _children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _by_id(path: Path) -> dict[str, dict[str, object]]:
    return {str(r["episode_id"]): r for r in read_results(path)}


def test_process_executor_records_a_hang_and_a_segfault_and_goes_on(tmp_path: Path) -> None:
    log = tmp_path / "runs.log"
    cfg = {"synthetic": {"hang_ids": ["ep01"], "segfault_ids": ["ep03"], "run_log": str(log)}}
    eps = _episodes(6)
    s = evaluate(
        eps, tmp_path / "run", config=cfg, runner=SYN, executor="process", workers=2,
        progress=False, episode_timeout_s=3.0,
    )  # fmt: skip
    recs = read_results(tmp_path / "run" / "results.jsonl")
    ids = sorted(str(r["episode_id"]) for r in recs)
    assert ids == [e["episode_id"] for e in eps]  # each exactly once
    by = {str(r["episode_id"]): r for r in recs}
    assert by["ep01"]["status"] == "error" and by["ep01"]["error_kind"] == ErrorKind.TIMEOUT.value
    assert "ep01" in str(by["ep01"]["error"]) and "3 s" in str(by["ep01"]["error"])
    assert float(by["ep01"]["wall_time_s"]) >= 3.0
    assert by["ep03"]["error_kind"] == ErrorKind.WORKER_DIED.value
    assert "SIGSEGV" in str(by["ep03"]["error"]) and "ep03" in str(by["ep03"]["error"])
    for k in ("ep00", "ep02", "ep04", "ep05"):
        assert by[k]["status"] == "ok" and by[k]["error_kind"] is None
    assert s["n_errors"] == 2 and s["n_episodes"] == 6
    assert s["errors"] == {"exception": 0, "timeout": 1, "worker_died": 1}

    # Resume: the hung and the crashed episode are not run again unless asked.
    n_before = log.read_text().split().count("ep03")
    evaluate(eps, tmp_path / "run", config=cfg, runner=SYN, executor="process", workers=2,
             progress=False, episode_timeout_s=3.0, resume=True)  # fmt: skip
    assert log.read_text().split().count("ep03") == n_before
    assert len(read_results(tmp_path / "run" / "results.jsonl")) == 6
    evaluate(eps, tmp_path / "run", config=cfg, runner=SYN, executor="process", workers=2,
             progress=False, episode_timeout_s=3.0, resume=True, retry_crashed=True)  # fmt: skip
    assert log.read_text().split().count("ep03") == n_before + 1
    latest = _by_id(tmp_path / "run" / "results.jsonl")
    assert latest["ep03"]["error_kind"] == ErrorKind.WORKER_DIED.value


def test_process_executor_leaves_no_process_behind(tmp_path: Path) -> None:
    ex = ProcessExecutor(workers=2, episode_timeout_s=2.0)
    cfg = {"synthetic": {"hang_ids": ["ep00"], "segfault_ids": ["ep01"]}}
    from anyimagenav.eval.runner import EpisodeTask

    tasks = [EpisodeTask(e, seed=1, config=cfg, runner=SYN) for e in _episodes(4)]
    records = list(ex.run(tasks))
    assert len(records) == 4
    pids = [s.process.pid for s in ex._slots]
    ex.close()
    time.sleep(0.2)
    assert not any(_alive(p) for p in pids)


def test_serial_executor_time_limit(tmp_path: Path) -> None:
    cfg = {"synthetic": {"hang_ids": ["ep00"]}}
    s = evaluate(_episodes(2), tmp_path / "run", config=cfg, runner=SYN, progress=False,
                 episode_timeout_s=1.0)  # fmt: skip
    by = _by_id(tmp_path / "run" / "results.jsonl")
    assert by["ep00"]["error_kind"] == ErrorKind.TIMEOUT.value
    assert by["ep01"]["status"] == "ok"
    assert s["n_errors"] == 1


def test_time_limit_validation() -> None:
    with pytest.raises(ConfigError, match="episode_timeout_s"):
        SerialExecutor(episode_timeout_s=0)
    with pytest.raises(ConfigError, match="episode_timeout_s"):
        ProcessExecutor(1, episode_timeout_s=float("nan"))
    with pytest.raises(ConfigError, match="Ray executor has none"):
        make_executor("ray", 1, episode_timeout_s=5.0)


def test_killed_run_leaves_no_worker_behind_and_resumes(tmp_path: Path) -> None:
    # A run of slow episodes on 2 workers, killed with SIGKILL: the workers and the
    # resource tracker must go away by themselves, and --resume finishes the set with
    # every episode recorded exactly once.
    eps = [{"episode_id": f"ep{i}"} for i in range(6)]
    cfg = {"synthetic": {"sleep_s": 2.0}}
    script = textwrap.dedent(
        f"""
        from anyimagenav.eval.harness import evaluate
        evaluate({eps!r}, {str(tmp_path / "run")!r}, config={cfg!r},
                 runner={SYN!r}, executor="process", workers=2, progress=False)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        kids: list[int] = []
        while time.monotonic() < deadline:
            kids = _children_of(proc.pid)
            if len(kids) >= 2:
                break
            time.sleep(0.2)
        assert len(kids) >= 2, "the workers did not start"
        time.sleep(1.0)
        kids = _children_of(proc.pid)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    left = [k for k in kids if _alive(k)]
    for k in left:  # do not leak them into the rest of the test session
        os.kill(k, signal.SIGKILL)
    assert not left, f"processes outlived the killed run: {left}"
    results = tmp_path / "run" / "results.jsonl"
    before = len(read_results(results)) if results.exists() else 0
    assert before < len(eps)  # killed part-way
    s = evaluate(eps, tmp_path / "run", config=cfg, runner=SYN, executor="process", workers=2,
                 progress=False, resume=True)  # fmt: skip
    ids = [str(r["episode_id"]) for r in read_results(results)]
    assert sorted(ids) == sorted(e["episode_id"] for e in eps)  # each exactly once
    assert s["n_ok"] == len(eps) and s["n_errors"] == 0
