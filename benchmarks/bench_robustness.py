"""Robustness of the reference agent to sensor and motion noise.

Runs the same seeded episodes at the simulator's noise levels ``clean``,
``standard`` (habitat-like: Redwood-like depth, Gaussian RGB noise with exposure,
white balance and motion blur, LoCoBot actuation noise, drifting odometry; see
:mod:`anyimagenav.sim.noise`) and ``2x`` (twice the standard magnitudes), for both
tasks (ImageNav, Instance ImageNav) and both action spaces (discrete, continuous),
with the weight-free backends, and prints per level, task and action space the
success rate, mean and median eps_pos / eps_head and the failure funnel, then one
summary per level and, last, one JSON object::

    python benchmarks/bench_robustness.py                      # 24 episodes, ~10 min on 2 cores
    python benchmarks/bench_robustness.py --episodes 12 --scenes 4 --out robustness-out

Episodes come from ``anyimagenav.eval.generate_episode_set`` (procedural scenes
``seed .. seed + scenes - 1``, easy and medium by default) and run through
``anyimagenav.eval.harness.evaluate`` with the process executor and the default
episode runner; the noise level is the episode set's ``"noise"`` task setting, so
this is exactly what ``anyimagenav eval`` does with such a set. The agent
configuration is an eval preset (``--config``, default ``weightfree``, the one
docs/results.md measures); nothing here tunes the agent. Everything is seeded: the
same command gives the same episodes and the same noise (per episode, from the
run's seed and the episode id, in any worker). ``--out`` keeps every run directory
(``LEVEL-TASK-MODE/results.jsonl``) and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

LEVELS = ("clean", "standard", "2x")
TASKS = ("imagenav", "instance_imagenav")
MODES = ("discrete", "continuous")


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """SR, mean / median eps over every episode that ran, the failure funnel, errors."""
    ok = [r for r in records if r.get("status") == "ok"]
    m = [r.get("metrics") or {} for r in ok]
    pos = [float(x["eps_pos_m"]) for x in m if x.get("eps_pos_m") is not None]
    head = [float(x["eps_head_deg"]) for x in m if x.get("eps_head_deg") is not None]
    succ = sum(float(x.get("success") or 0.0) > 0.5 for x in m)
    funnel: dict[str, int] = {}
    for r in ok:
        if r.get("failure"):
            funnel[str(r["failure"])] = funnel.get(str(r["failure"]), 0) + 1
    errors = len(records) - len(ok)
    if errors:
        funnel["error"] = errors

    def _stat(f: Any, v: list[float]) -> float:
        return float(f(v)) if v else math.nan

    return {
        "episodes": len(records),
        "successes": succ,
        "sr": succ / len(records) if records else math.nan,
        "mean_pos_m": _stat(statistics.fmean, pos),
        "median_pos_m": _stat(statistics.median, pos),
        "mean_head_deg": _stat(statistics.fmean, head),
        "median_head_deg": _stat(statistics.median, head),
        "mean_steps": _stat(statistics.fmean, [float(r.get("steps") or 0) for r in ok]),
        "failures": funnel,
    }


def _row(name: str, s: dict[str, Any]) -> str:
    return (
        f"{name:<38} {s['successes']:>3}/{s['episodes']:<3} {100 * s['sr']:5.1f}% "
        f"{s['mean_pos_m']:8.3f} {s['median_pos_m']:8.3f} {s['mean_head_deg']:8.2f} "
        f"{s['median_head_deg']:8.2f} {s['mean_steps']:6.1f}  {s['failures']}"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--levels", nargs="+", choices=LEVELS, default=list(LEVELS))
    p.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    p.add_argument(
        "--episodes", type=int, default=2, help="episodes per level, task and mode (default 2)"
    )
    p.add_argument("--scenes", type=int, default=2, help="procedural scenes (default 2)")
    p.add_argument("--seed", type=int, default=0, help="episode and scene seed (default 0)")
    p.add_argument("--difficulties", nargs="+", default=["easy", "medium"])
    p.add_argument("--max-steps", type=int, default=300)
    p.add_argument("--resolution", default="256x256", help="agent camera WxH (default 256x256)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--config", default="weightfree", help="agent run configuration: an eval preset or JSON"
    )
    p.add_argument("--episode-timeout", type=float, default=600.0, help="seconds per episode")
    p.add_argument("--out", type=Path, default=None, help="keep the runs here (default: temp)")
    args = p.parse_args(argv)
    # One BLAS thread per process (workers inherit it): numpy right after open3d ray
    # casts is 20-70x slower with oversubscribed threads (DESIGN.md section 5).
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    os.environ.setdefault("ANYIMAGENAV_SIM_THREADS", "1")

    from anyimagenav.eval.episode_io import load_episode_file
    from anyimagenav.eval.executors import ProcessExecutor
    from anyimagenav.eval.harness import evaluate
    from anyimagenav.eval.presets import resolve_config
    from anyimagenav.eval.records import latest_by_id, read_results
    from anyimagenav.eval.sim_episodes import generate_episode_set

    w, h = (int(v) for v in args.resolution.split("x"))
    run_config = resolve_config(args.config)
    t0 = time.perf_counter()
    tmp = tempfile.TemporaryDirectory() if args.out is None else None
    root = Path(tmp.name) if tmp is not None else args.out
    root.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, dict[str, Any]]] = {lv: {} for lv in args.levels}
    all_records: dict[str, list[dict[str, Any]]] = {lv: [] for lv in args.levels}
    mix: dict[str, int] = {}
    executor = ProcessExecutor(args.workers, episode_timeout_s=args.episode_timeout)
    try:
        for task in args.tasks:
            ep_file = root / f"episodes-{task}.json"
            if not ep_file.exists():
                print(
                    generate_episode_set(
                        ep_file,
                        task=task,
                        count=args.episodes,
                        seed=args.seed,
                        difficulties=args.difficulties,
                        n_scenes=args.scenes,
                        resolution=(w, h),
                        max_steps=args.max_steps,
                    ),
                    flush=True,
                )
            eset = load_episode_file(ep_file)
            for rec in eset.records:
                mix[str(rec["difficulty"])] = mix.get(str(rec["difficulty"]), 0) + 1
            for mode in args.modes:
                for level in args.levels:
                    settings = {**eset.settings, "action_space": mode, "noise": level}
                    config = {**run_config, "task": settings}
                    run_dir = root / f"{level}-{task}-{mode}"
                    evaluate(
                        eset.records,
                        run_dir,
                        config=config,
                        base_seed=args.seed,
                        executor=executor,
                        progress=False,
                        resume=run_dir.exists(),
                    )
                    recs = list(latest_by_id(read_results(run_dir / "results.jsonl")).values())
                    s = summarize(recs)
                    results[level].setdefault(task, {})[mode] = s
                    all_records[level] += recs
                    print(_row(f"{level} {task} {mode}", s), flush=True)
    finally:
        executor.close()
        if tmp is not None:
            tmp.cleanup()
    wall = time.perf_counter() - t0

    header = (
        f"{'level task mode':<38} {'succ':>7} {'SR':>6} {'mean_pos':>8} {'med_pos':>8} "
        f"{'mean_hd':>8} {'med_hd':>8} {'steps':>6}  failure funnel"
    )
    print()
    print(
        f"{args.episodes} episodes per level/task/mode "
        f"({', '.join(f'{v} {k}' for k, v in mix.items())} over the tasks), "
        f"{args.scenes} procedural scene(s) from seed {args.seed}, {w}x{h} camera, "
        f"{args.max_steps} steps, agent config {args.config!r}; pos in m, head in deg, "
        f"mean / median over all episodes"
    )
    print(header)
    for level in args.levels:
        for task in args.tasks:
            for mode in args.modes:
                print(_row(f"{level} {task} {mode}", results[level][task][mode]))
    print()
    print(header)
    per_level = {lv: summarize(all_records[lv]) for lv in args.levels}
    for level in args.levels:
        print(_row(f"{level} (all)", per_level[level]))
    out = {
        "wall_time_s": round(wall, 1),
        "episodes_per_cell": args.episodes,
        "scenes": args.scenes,
        "seed": args.seed,
        "resolution": [w, h],
        "max_steps": args.max_steps,
        "config": args.config,
        "levels": results,
        "per_level": per_level,
    }
    if args.out is not None:
        (args.out / "summary.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
