"""benchmarks/bench_agent_step.py: the stage clock charges nested calls once."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_agent_step.py"


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_agent_step", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_stage_clock_is_exclusive(monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _bench()
    now = [0.0]
    monkeypatch.setattr(bench.time, "perf_counter", lambda: now[0])
    clock = bench.StageClock()

    def field() -> str:
        now[0] += 3.0
        return "field"

    timed_field = clock.wrap("planning", field)

    def observe() -> str:
        now[0] += 2.0
        out: str = timed_field()  # planning inside mapping: charged to planning only
        now[0] += 1.0
        return out

    timed_observe = clock.wrap("mapping", observe)
    assert timed_observe() == "field"
    assert clock.totals["mapping"] == pytest.approx(3.0)
    assert clock.totals["planning"] == pytest.approx(3.0)
    assert clock.calls["mapping"] == [pytest.approx(6.0)]
    assert clock.calls["planning"] == [pytest.approx(3.0)]

    def boom() -> None:
        now[0] += 0.5
        raise RuntimeError("backend fault")

    with pytest.raises(RuntimeError):
        clock.wrap("geometry", boom)()
    assert clock.totals["geometry"] == pytest.approx(0.5)  # a failed call still counts


def test_timing_proxies_forward_calls() -> None:
    bench = _bench()
    clock = bench.StageClock()

    class Geometry:
        name = "fake"

        def infer(self, views: list[int]) -> int:
            return len(views)

    proxy = bench.TimedGeometry(Geometry(), clock)
    assert proxy.name == "fake" and proxy.infer([1, 2, 3]) == 3
    assert len(clock.calls["geometry"]) == 1


def test_render_is_timed_with_and_without_sensor_noise() -> None:
    """With depth noise the simulator renders observations through its renderer, not
    ``render``: the render yardstick must count them as it does without noise (it
    came out empty and the benchmark crashed), and not the goal photo."""
    bench = _bench()
    clean = bench.run(1, 3, 11, 0, config_spec='{"sim": {"noise": "clean"}}')
    noisy = bench.run(1, 3, 11, 0, config_spec='{"sim": {"noise": "standard"}}')
    assert clean["steps"] == noisy["steps"] == 6
    assert noisy["renders"] == clean["renders"] > 0
    assert noisy["render_median_ms"] > 0.0 and clean["render_median_ms"] > 0.0
