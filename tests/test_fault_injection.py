"""Fault injection end to end (issue 14): backends that raise, hang, return NaN, wrong
shapes or confident poses far away, and a runner that segfaults, in real episodes of the
reference agent under the process executor.

Every episode must be recorded exactly once with a reason, the agent must survive every
backend fault it can see (the episode ends ``ok``), a hang and a crash become error
records of their own kind, and no process outlives the run.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from anyimagenav._optional import is_available

# Not pytest.importorskip: the process executor's workers import this module too, and
# only the library's door to open3d loads libusb where the system has none.
if not is_available("open3d"):
    pytest.skip("the built-in simulator needs open3d", allow_module_level=True)

RUNNER = "test_fault_injection:FaultyAgentRunner"
FAULTS = (
    "none",
    "geo_raise",
    "geo_nan",
    "geo_shape",
    "geo_far",
    "feat_raise",
    "geo_hang",
    "segfault",
)


class _FaultyGeometry:
    """The weight-free backend with one injected fault on every call."""

    def __init__(self, fault: str) -> None:
        from anyimagenav.backends.geometry.weightfree import WeightFreeGeometry

        self.inner = WeightFreeGeometry()
        self.fault = fault

    def infer(self, views: Sequence[Any]) -> Any:
        import dataclasses

        if self.fault == "geo_raise":
            raise RuntimeError("injected: the geometry backend raised")
        if self.fault == "geo_hang":
            while True:
                time.sleep(3600.0)
        pred = self.inner.infer(views)
        poses = np.array(pred.world_from_cam, dtype=np.float64)
        if self.fault == "geo_nan":
            poses[:] = np.nan
        elif self.fault == "geo_shape":
            poses = poses[:, :3, :]  # (N, 3, 4): a malformed output
        elif self.fault == "geo_far":
            poses[-1, :2, 3] += 1e4  # the goal, confidently 10 km away
        return dataclasses.replace(pred, world_from_cam=poses)


class _FaultyFeatures:
    def __init__(self) -> None:
        from anyimagenav.backends.features.handcrafted import HandcraftedFeatures

        self.inner = HandcraftedFeatures()
        self.calls = 0

    def extract(self, rgb: Any) -> Any:
        self.calls += 1
        if self.calls % 3 == 0:  # every third frame (the goal's first call works)
            raise RuntimeError("injected: the feature backend raised")
        return self.inner.extract(rgb)


class FaultyAgentRunner:
    """``runner(episode, config, seed)``: one short episode with the fault its id names."""

    def __init__(self) -> None:
        from anyimagenav.sim import MeshSimulator, ProceduralScene, SensorConfig, SimConfig

        self.sim_config = SimConfig(sensor=SensorConfig(width=96, height=96))
        self.scene = ProceduralScene(seed=0)
        self.sim = MeshSimulator(self.scene, self.sim_config, nthreads=1)
        from anyimagenav.sim import generate_episodes

        self.episode = generate_episodes(
            self.scene, "imagenav", 1, seed=0, difficulties=("easy",), sim_config=self.sim_config
        )[0]

    def __call__(self, episode: Mapping[str, Any], config: Mapping[str, Any], seed: int) -> dict:
        from anyimagenav.agent import AgentConfig, AnyImageNavAgent
        from anyimagenav.eval import run_episode

        fault = str(episode["episode_id"]).split("-", 1)[1]
        if fault == "segfault":
            os.kill(os.getpid(), signal.SIGSEGV)
        agent = AnyImageNavAgent(
            AgentConfig.from_preset("weightfree"),
            feature_backend=_FaultyFeatures() if fault == "feat_raise" else None,
            geometry_backend=_FaultyGeometry(fault),
        )
        res = run_episode(self.sim, self.episode, agent, success_distance_m=1.0, max_steps=25)
        rec = res.to_record()
        rec["extra"] = {"faults": int(agent.faults), "stop_reason": rec.get("stop_reason")}
        return rec


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_every_fault_is_recorded_once_with_a_reason(tmp_path: Path) -> None:
    from anyimagenav.eval.executors import ProcessExecutor
    from anyimagenav.eval.harness import evaluate
    from anyimagenav.eval.records import ErrorKind, read_results

    episodes = [{"episode_id": f"e{i}-{f}"} for i, f in enumerate(FAULTS)]
    ex = ProcessExecutor(workers=2, episode_timeout_s=30.0)
    try:
        evaluate(episodes, tmp_path / "run", runner=RUNNER, executor=ex, progress=False)
        pids = [s.process.pid for s in ex._slots]
    finally:
        ex.close()
    records = read_results(tmp_path / "run" / "results.jsonl")
    ids = sorted(str(r["episode_id"]) for r in records)
    assert ids == sorted(e["episode_id"] for e in episodes)  # each exactly once
    by = {str(r["episode_id"]).split("-", 1)[1]: r for r in records}
    for fault in ("none", "geo_raise", "geo_nan", "geo_shape", "geo_far", "feat_raise"):
        rec = by[fault]
        assert rec["status"] == "ok", (fault, rec.get("error"))
        assert rec["steps"] >= 1
        if fault != "none":
            assert rec["extra"]["faults"] > 0 or fault == "geo_far", fault
    # The far-away goal is refused, never accepted as an estimate.
    assert by["geo_far"]["metrics"]["estimate_error_m"] is None
    assert by["geo_hang"]["status"] == "error"
    assert by["geo_hang"]["error_kind"] == ErrorKind.TIMEOUT.value
    assert by["segfault"]["error_kind"] == ErrorKind.WORKER_DIED.value
    assert "SIGSEGV" in by["segfault"]["error"]
    time.sleep(0.5)
    assert not any(_alive(p) for p in pids)
