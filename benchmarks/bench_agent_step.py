"""What a user waits for: the reference agent's full step, split by stage.

Runs :class:`anyimagenav.agent.AnyImageNavAgent` with the default CPU preset
(``weightfree``: hand-crafted features, SIFT + PnP geometry, verification every
second step) and continuous actions on seeded episodes of both tasks (ImageNav
and Instance ImageNav) in ``ProceduralScene(seed=11)`` at 256 x 256 on one
core (one BLAS thread, one OpenCV thread unless ``--opencv-threads`` says
otherwise, one ray-casting thread), and times, in the same run:

* the agent's ``act`` per step (everything the agent computes), as wall-clock
  time and as the process's CPU time (``agent_step_cpu_mean_ms``, less
  disturbed by other processes on a shared machine),
* the simulator's render per step (the yardstick: ``step_to_render_ratio`` is
  agent compute per step over render per step, so the figure survives a slower
  or busier machine),
* the stages, by wrapping from outside the agent (no agent code is changed):
  the geometry backend's ``infer``, the feature backend's ``extract``, the
  occupancy / relevance map updates, the odometry scan matching and keyframe
  memory ("mapping"), the safe planner's ``plan`` and ``distance_from``
  ("planning"); the rest of ``act`` is "other". Nested timed calls are counted once, in the innermost stage;
* each guarded geometry call by kind (``verify`` on the short window, ``localize``
  on the long one, ``confirm`` at arrival): ``calls_<kind>`` and
  ``call_<kind>_median_ms`` in the JSON line.

Run:  python benchmarks/bench_agent_step.py [--episodes 2] [--max-steps 200] [--profile]

It prints one line per episode, the per-stage table and, last, one JSON object
with ``agent_step_median_ms``, ``agent_step_p90_ms``, ``render_median_ms``,
``step_to_render_ratio``, ``geometry_call_median_ms``, ``share_<stage>`` for
each stage, ``sr`` and the episodes' mean errors. Everything is seeded: the same
command gives the same episodes and, on the same machine, the same actions.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import os
import pstats
import statistics
import time
from collections.abc import Callable
from typing import Any

STAGES = ("geometry", "features", "mapping", "planning", "other")


class StageClock:
    """Exclusive wall-clock time per stage; a nested timed call is charged to the inner one."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {s: 0.0 for s in STAGES}
        self.calls: dict[str, list[float]] = {s: [] for s in STAGES}
        self._stack: list[list[Any]] = []  # [stage, start, time spent in nested stages]

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            frame: list[Any] = [stage, time.perf_counter(), 0.0]
            self._stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                self._stack.pop()
                total = time.perf_counter() - frame[1]
                self.totals[stage] += total - frame[2]
                self.calls[stage].append(total)
                if self._stack:
                    self._stack[-1][2] += total

        return timed


class TimedGeometry:
    """A geometry backend proxy that times ``infer`` (what the agent is given)."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        self.inner = inner
        self.name = inner.name
        # The cascade decides its gate by the backend's cost: pass the declaration on.
        self.cheap_calls = bool(getattr(inner, "cheap_calls", False))
        self.parts: dict[str, list[float]] = {}
        """Per call, the backend's own ``extras["timing_ms"]`` parts (weight-free: SIFT
        features, matching, PnP, photometric check), where it reports them."""
        timed = clock.wrap("geometry", inner.infer)

        def infer(*args: Any, **kwargs: Any) -> Any:
            pred = timed(*args, **kwargs)
            timing = getattr(pred, "extras", {}).get("timing_ms")
            if isinstance(timing, dict):
                for part, ms in timing.items():
                    if part != "total":
                        self.parts.setdefault(part, []).append(float(ms))
            return pred

        self.infer = infer


class TimedFeatures:
    """A feature backend proxy that times ``extract``."""

    def __init__(self, inner: Any, clock: StageClock) -> None:
        self.inner = inner
        self.name = inner.name
        self.extract = clock.wrap("features", inner.extract)


def _instrument(agent: Any, clock: StageClock) -> None:
    """Time the agent's map updates and planner calls from outside (instance attributes)."""
    agent.occupancy.update = clock.wrap("mapping", agent.occupancy.update)
    agent.memory.add = clock.wrap("mapping", agent.memory.add)
    agent.scan_matcher.correct = clock.wrap("mapping", agent.scan_matcher.correct)
    relevance = agent.relevance
    relevance.update = clock.wrap("mapping", relevance.update)
    planners = {id(agent.planner): agent.planner, id(agent.local_planner): agent.local_planner}
    for planner in planners.values():
        planner.plan = clock.wrap("planning", planner.plan)
        if hasattr(planner, "distance_from"):
            planner.distance_from = clock.wrap("planning", planner.distance_from)


def _by_kind(agent: Any) -> dict[str, list[float]]:
    """Time every guarded geometry call by its kind (``verify``, ``localize``, ``confirm``)."""
    times: dict[str, list[float]] = {}
    inner = agent.guard.call

    def call(kind: str, fn: Callable[[], Any], *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return inner(kind, fn, *args, **kwargs)
        finally:
            times.setdefault(kind, []).append(1e3 * (time.perf_counter() - t0))

    agent.guard.call = call
    return times


def _pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    k = (len(s) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def run(
    episodes_per_task: int,
    max_steps: int,
    scene_seed: int,
    episode_seed: int,
    opencv_threads: int = 1,
    config_spec: str = "weightfree",
) -> dict[str, Any]:
    """Run the episodes and return the figures (see the module docstring)."""
    import cv2
    import numpy as np

    cv2.setNumThreads(opencv_threads)

    from anyimagenav.actions import DiscreteAction
    from anyimagenav.agent import AnyImageNavAgent
    from anyimagenav.apps.agent_runner import build_configs
    from anyimagenav.backends import registry
    from anyimagenav.eval import metrics
    from anyimagenav.eval.presets import resolve_config
    from anyimagenav.geometry.transforms import camera_yaw_pitch
    from anyimagenav.sim import MeshSimulator, ProceduralScene, generate_episodes

    config = resolve_config(config_spec)
    config["task"] = {"action_space": "continuous", "max_steps": max_steps}
    agent_cfg, sim_cfg, task = build_configs(config)
    scene = ProceduralScene(seed=scene_seed)
    sim = MeshSimulator(scene, sim_cfg, nthreads=1)
    render_times: list[float] = []
    inner_render = sim.render
    inner_raw = sim.renderer.render
    inner_observe = sim._observe
    in_render = [False]
    observing = [False]

    def render(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        in_render[0] = True
        try:
            return inner_render(*args, **kwargs)
        finally:
            in_render[0] = False
            render_times.append(time.perf_counter() - t0)

    def observe(*args: Any, **kwargs: Any) -> Any:
        observing[0] = True
        try:
            return inner_observe(*args, **kwargs)
        finally:
            observing[0] = False

    def raw_render(*args: Any, **kwargs: Any) -> Any:
        # With depth noise the simulator renders an observation with its renderer
        # directly (not ``render``); the goal photo's render is not counted.
        if in_render[0] or not observing[0]:
            return inner_raw(*args, **kwargs)
        t0 = time.perf_counter()
        try:
            return inner_raw(*args, **kwargs)
        finally:
            render_times.append(time.perf_counter() - t0)

    sim.render = render  # type: ignore[method-assign]
    sim.renderer.render = raw_render  # type: ignore[method-assign]
    sim._observe = observe  # type: ignore[method-assign]

    clock = StageClock()
    feature = TimedFeatures(
        registry.create_feature_backend(
            agent_cfg.backends.feature, **agent_cfg.backends.feature_options
        ),
        clock,
    )
    geometry = TimedGeometry(
        registry.create_geometry_backend(
            agent_cfg.backends.geometry, **agent_cfg.backends.geometry_options
        ),
        clock,
    )
    agent = AnyImageNavAgent(agent_cfg, feature_backend=feature, geometry_backend=geometry)  # type: ignore[arg-type]
    _instrument(agent, clock)
    kinds = _by_kind(agent)

    step_ms: list[float] = []
    cpu_ms: list[float] = []
    records: list[dict[str, Any]] = []
    for task_name in ("imagenav", "instance_imagenav"):
        eps = generate_episodes(
            scene,
            task_name,
            episodes_per_task,
            seed=episode_seed,
            difficulties=["medium"],
            sim_config=sim_cfg,
        )
        for ep in eps:
            obs = sim.reset(ep)
            goal = sim.goal_image()
            agent.reset(goal.rgb, goal.intrinsics)
            steps, stopped, ep_ms = 0, False, []
            geo_before = len(clock.calls["geometry"])
            while steps < max_steps:
                t0, c0 = time.perf_counter(), time.process_time()
                action = agent.act(obs)
                ep_ms.append(1e3 * (time.perf_counter() - t0))
                cpu_ms.append(1e3 * (time.process_time() - c0))
                steps += 1
                if action is DiscreteAction.STOP:
                    stopped = True
                    break
                obs = sim.step(action)
            pose = sim.agent_world_from_cam()
            gt = goal.world_from_cam_gt
            pos = metrics.position_error_m(pose[:2, 3], gt[:2, 3])
            head = metrics.heading_error_deg(camera_yaw_pitch(pose)[0], camera_yaw_pitch(gt)[0])
            ok = metrics.success(stopped, pos, success_distance_m=float(task["success_distance_m"]))
            step_ms.extend(ep_ms)
            records.append(
                {
                    "episode_id": ep.episode_id,
                    "task": task_name,
                    "success": bool(ok),
                    "eps_pos_m": float(pos),
                    "eps_head_deg": float(head),
                    "steps": steps,
                    "geometry_calls": len(clock.calls["geometry"]) - geo_before,
                    "step_median_ms": statistics.median(ep_ms),
                }
            )
    agent_total = sum(step_ms) / 1e3
    timed = sum(v for k, v in clock.totals.items() if k != "other")
    clock.totals["other"] = max(0.0, agent_total - timed)
    render_ms = [1e3 * t for t in render_times]
    geo_ms = [1e3 * t for t in clock.calls["geometry"]]
    n_steps = len(step_ms)
    out: dict[str, Any] = {
        "episodes": len(records),
        "steps": n_steps,
        "agent_step_median_ms": statistics.median(step_ms),
        "agent_step_p90_ms": _pct(step_ms, 0.9),
        "agent_step_mean_ms": statistics.fmean(step_ms),
        "agent_step_cpu_mean_ms": statistics.fmean(cpu_ms),
        "opencv_threads": opencv_threads,
        "renders": len(render_ms),
        "render_median_ms": statistics.median(render_ms),
        "step_to_render_ratio": statistics.fmean(step_ms) / statistics.fmean(render_ms),
        "geometry_call_median_ms": statistics.median(geo_ms) if geo_ms else math.nan,
        "geometry_calls": len(geo_ms),
        "sr": sum(r["success"] for r in records) / max(len(records), 1),
        "mean_pos_m": float(np.mean([r["eps_pos_m"] for r in records])),
        "mean_head_deg": float(np.mean([r["eps_head_deg"] for r in records])),
    }
    for s in STAGES:
        out[f"share_{s}"] = clock.totals[s] / agent_total if agent_total > 0 else math.nan
        out[f"per_step_{s}_ms"] = 1e3 * clock.totals[s] / max(n_steps, 1)
    out["records"] = records
    out["_calls"] = {s: len(clock.calls[s]) for s in STAGES}
    out["_parts"] = sorted(geometry.parts)
    for part, ms in sorted(geometry.parts.items()):
        # A part missing from some calls (e.g. no PnP after too few matches) counts 0 there.
        full = ms + [0.0] * max(0, len(geo_ms) - len(ms))
        out[f"call_{part}_median_ms"] = statistics.median(full)
        out[f"call_{part}_mean_ms"] = statistics.fmean(full)
    for kind, ms in sorted(kinds.items()):
        out[f"calls_{kind}"] = len(ms)
        out[f"call_{kind}_median_ms"] = statistics.median(ms)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--episodes", type=int, default=2, help="episodes per task")
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--scene-seed", type=int, default=11)
    p.add_argument("--episode-seed", type=int, default=0)
    p.add_argument(
        "--opencv-threads",
        type=int,
        default=1,
        help="OpenCV threads (default 1: the one-core figure; -1: OpenCV's default, all cores)",
    )
    p.add_argument(
        "--config",
        default="weightfree",
        help="preset name or inline JSON of the agent (default: the weightfree preset)",
    )
    p.add_argument("--profile", action="store_true", help="print the top cProfile entries")
    args = p.parse_args(argv)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")

    prof = cProfile.Profile() if args.profile else None
    if prof is not None:
        prof.enable()
    res = run(
        args.episodes,
        args.max_steps,
        args.scene_seed,
        args.episode_seed,
        args.opencv_threads,
        args.config,
    )
    if prof is not None:
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(30)
        pstats.Stats(prof).sort_stats("cumulative").print_stats(45)

    print(
        f"{'episode':<32} {'task':<18} {'ok':<3} {'pos_m':>7} {'head':>7} {'steps':>5} "
        f"{'calls':>5} {'step_ms':>8}"
    )
    for r in res.pop("records"):
        print(
            f"{r['episode_id']:<32} {r['task']:<18} {'Y' if r['success'] else 'n':<3} "
            f"{r['eps_pos_m']:7.3f} {r['eps_head_deg']:7.2f} {r['steps']:5d} "
            f"{r['geometry_calls']:5d} {r['step_median_ms']:8.1f}"
        )
    calls = res.pop("_calls")
    print(f"\n{'stage':<10} {'share':>7} {'ms/step':>8} {'calls':>6}")
    for s in STAGES:
        n = calls[s] if s != "other" else res["steps"]
        print(f"{s:<10} {100 * res[f'share_{s}']:6.1f}% {res[f'per_step_{s}_ms']:8.1f} {n:6d}")
    kinds = sorted(k.removeprefix("calls_") for k in res if k.startswith("calls_"))
    if kinds:
        print(f"\n{'call kind':<10} {'calls':>6} {'median ms':>10}")
        for kind in kinds:
            print(f"{kind:<10} {res[f'calls_{kind}']:6d} {res[f'call_{kind}_median_ms']:10.1f}")
    parts = res.pop("_parts")
    if parts:
        print(f"\n{'call part':<12} {'median ms':>10} {'mean ms':>8}")
        for part in parts:
            print(
                f"{part:<12} {res[f'call_{part}_median_ms']:10.1f} "
                f"{res[f'call_{part}_mean_ms']:8.1f}"
            )
    print(
        f"\nagent step median {res['agent_step_median_ms']:.1f} ms (p90 "
        f"{res['agent_step_p90_ms']:.1f}), render median {res['render_median_ms']:.1f} ms, "
        f"step/render {res['step_to_render_ratio']:.2f}, geometry call median "
        f"{res['geometry_call_median_ms']:.1f} ms, SR {res['sr']:.2f}"
    )
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in res.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
