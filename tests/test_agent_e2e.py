"""End-to-end: the reference agent in built-in procedural scenes with weight-free backends.

One seeded run of ``benchmarks/bench_agent.py`` (20 ImageNav episodes, easy and
medium, continuous action, in a subprocess with one BLAS thread per worker) is
shared by the tests below. The issue's targets are: success (STOP within
1.0 m) in >= 18 of 20, median position error <= 0.10 m and median heading error
<= 2 deg. docs/results.md has the measured numbers and the command.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench_agent.py"
MAX_GEOMETRY_CALLS = 150  # CascadeConfig.max_geometry_calls default

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def e2e(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("bench_agent")
    cmd = [
        sys.executable,
        str(BENCH),
        "--mode",
        "continuous",
        "--difficulties",
        "easy",
        "medium",
        "--scenes",
        "0",
        "1",
        "2",
        "3",
        "4",
        "--per-scene",
        "4",
        "--max-steps",
        "300",
        "--always-verify",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    summary["records"] = records
    return summary


def test_run_is_complete_and_bounded(e2e: dict[str, Any]) -> None:
    assert e2e["all"]["episodes"] == 20
    assert {r["difficulty"] for r in e2e["records"]} == {"easy", "medium"}
    # The geometry-call budget holds in every episode.
    assert all(0 < r["geometry_calls"] <= MAX_GEOMETRY_CALLS for r in e2e["records"])
    assert all(r["failure"] is None for r in e2e["records"] if r["success"])


def test_issue_targets(e2e: dict[str, Any]) -> None:
    """Measured: 18 / 20, 0.011 m, 0.15 deg (docs/results.md)."""
    s = e2e["all"]
    assert s["successes"] >= 18, s
    assert s["median_pos_m"] <= 0.10, s
    assert s["median_head_deg"] <= 2.0, s
