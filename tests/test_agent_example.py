"""examples/08_robot_loop.py runs as a robot would drive the agent, and succeeds."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_robot_loop_example(tmp_path: Path) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "08_robot_loop.py"), str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success_1m"] and summary["stop_reason"] == "aligned"
    assert summary["position_error_m"] < 0.10 and summary["heading_error_deg"] < 2.0
    lines = (tmp_path / "trace.jsonl").read_text().splitlines()
    assert len(lines) == summary["steps"]
    assert json.loads(lines[-1])["state"] == "stop"
    assert (tmp_path / "goal_vs_final.png").stat().st_size > 0
