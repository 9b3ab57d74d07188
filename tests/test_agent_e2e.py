"""End-to-end: the reference agent, default configuration, weight-free backends.

One seeded run of ``benchmarks/bench_generalization.py`` on the first three scenes of
the development split (15 episodes: ImageNav easy / medium / hard and Instance
ImageNav, continuous actions, two worker processes) is shared by the tests below.
The thresholds keep a margin below what the run measured when they were set
(2026-12-18): 13 of 15 successes, median position error 0.007 m, median
heading error 0.15 deg. A change that loses three episodes, or the centimetre
precision, fails here. The reported figures come from the test split, never from
this subset.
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
BENCH = ROOT / "benchmarks" / "bench_generalization.py"
# The call budget: CascadeConfig.geometry_calls_per_step (0.4) x the task's step budget.
MAX_GEOMETRY_CALLS = {"imagenav": 200, "instance_imagenav": 400}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def e2e(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("gen_dev") / "run"
    cmd = [
        sys.executable, str(BENCH), "--split", "dev", "--scenes", "3",
        "--mode", "continuous", "--workers", "2", "--out", str(out),
    ]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    summary["records"] = records
    return summary


def test_run_is_complete_and_bounded(e2e: dict[str, Any]) -> None:
    recs = e2e["records"]
    assert e2e["n_episodes"] == 15 and len(recs) == 15
    assert all(r["status"] == "ok" for r in recs)
    assert {r["task"] for r in recs} == {"imagenav", "instance_imagenav"}
    assert all(0 < r["geometry_calls"] <= MAX_GEOMETRY_CALLS[r["task"]] for r in recs)
    assert all(r["failure"] is None for r in recs if r["metrics"]["success"])
    # Every episode carries its ground-truth funnel.
    assert all("stage" in r["extra"]["funnel"] for r in recs)


def test_success_and_last_meter_precision_with_a_margin(e2e: dict[str, Any]) -> None:
    s = e2e["summary"]["all"]
    successes = round(s["success_mean"][0] * s["n"])
    assert successes >= 13, s  # measured 15 of 15 (13 before USAC and the band-pass)
    assert s["eps_pos_m_median"][0] <= 0.05, s  # measured 0.008 m
    assert s["eps_head_deg_median"][0] <= 1.0, s  # measured 0.13 deg
