"""Evaluation throughput: episodes per minute with 1 and 2 workers, process pool and Ray.

The same episode set (generated once: one procedural apartment, small camera and
step budget so the run stays short) is evaluated by

- a process pool of 1 worker (the baseline),
- a process pool of 2 workers,
- Ray with 2 actors on a local cluster of 2 CPUs,

each worker with one BLAS/OpenMP thread and one ray-casting thread. Every
executor first runs a warm-up pass (one episode per worker: imports, the scene,
the navigability grid), then ``--repeats`` timed passes on the set, interleaved
between the executors, of which the fastest counts: the steady-state rate a long
evaluation sees, with as little noise from other programs as possible. The timed
passes must agree exactly on every episode's metrics (checked). Target: 2 workers
>= 1.7 x one worker on an otherwise idle 2-core machine (episodes are independent,
CPU-bound and single-threaded). On a machine shared with other busy programs the
second worker gains only the CPU the others leave; the load average is printed.

Run:  python benchmarks/bench_eval.py [--episodes 16] [--repeats 2] [--resolution 64x64]
      [--max-steps 40] [--no-ray]
The final line is one JSON object with the keys ``episodes_per_min_1``,
``episodes_per_min_2_process``, ``episodes_per_min_2_ray``, ``speedup_process``,
``speedup_ray``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from anyimagenav.eval.episode_io import load_episode_file
from anyimagenav.eval.executors import Executor, ProcessExecutor, RayExecutor
from anyimagenav.eval.harness import evaluate
from anyimagenav.eval.records import comparable, read_results
from anyimagenav.eval.sim_episodes import generate_episode_set


def _measure(
    executors: dict[str, Executor], warm: dict[str, list[dict[str, Any]]],
    eps: list[dict[str, Any]], config: dict[str, Any], root: Path, repeats: int,
) -> tuple[dict[str, float], dict[str, dict[str, Any]]]:  # fmt: skip
    """Best wall time per executor over ``repeats`` interleaved passes on warm workers.

    Passes alternate between executors (A B C A B C ...), so a change in the load from
    other programs hits all of them alike.
    """
    best = {name: float("inf") for name in executors}
    try:
        for name, ex in executors.items():
            evaluate(warm[name], root / f"{name}-warm", config=config, executor=ex, progress=False)
        for k in range(repeats):
            for name, ex in executors.items():
                t0 = time.perf_counter()
                evaluate(eps, root / f"{name}-{k}", config=config, executor=ex, progress=False)
                best[name] = min(best[name], time.perf_counter() - t0)
    finally:
        for ex in executors.values():
            ex.close()
    recs = {
        name: {
            r["episode_id"]: comparable(r)
            for r in read_results(root / f"{name}-0" / "results.jsonl")
        }
        for name in executors
    }
    return best, recs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=16, help="timed episodes (default 16)")
    ap.add_argument(
        "--repeats",
        type=int,
        default=2,
        help="timed passes per executor; the best counts (default 2)",
    )
    ap.add_argument("--resolution", default="64x64", help="camera WxH (default 64x64)")
    ap.add_argument("--max-steps", type=int, default=40, help="step budget (default 40)")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray measurement")
    args = ap.parse_args()
    w, h = (int(v) for v in args.resolution.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        n_total = args.episodes + 2
        generate_episode_set(
            root / "eps.json", count=n_total, seed=0, difficulties=("easy", "medium"),
            resolution=(w, h), max_steps=args.max_steps, n_scenes=1,
        )  # fmt: skip
        eset = load_episode_file(root / "eps.json")
        config = {"task": eset.settings}
        warm, eps = eset.records[:2], eset.records[2:]
        executors: dict[str, Executor] = {
            "process-1": ProcessExecutor(1),
            "process-2": ProcessExecutor(2),
        }
        if not args.no_ray:
            executors["ray-2"] = RayExecutor(2)
        warm_sets = {"process-1": warm[:1], "process-2": warm, "ray-2": warm}
        best, recs = _measure(executors, warm_sets, eps, config, root, args.repeats)
        agree = all(r == recs["process-1"] for r in recs.values())
    t1, t2 = best["process-1"], best["process-2"]
    t3 = best.get("ray-2", float("nan"))
    rows = [("process", 1, t1), ("process", 2, t2)] + ([("ray", 2, t3)] if not args.no_ray else [])
    n = len(eps)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{n} episodes, {w}x{h} camera, {args.max_steps} steps max, one procedural scene, "
        f"best of {args.repeats} passes; load average {load:.1f} on {os.cpu_count()} CPUs"
    )
    print("| executor | workers | wall (s) | episodes/min | speedup vs 1 |")
    print("|---|---:|---:|---:|---:|")
    for name, k, t in rows:
        print(f"| {name} | {k} | {t:.1f} | {60 * n / t:.1f} | {t1 / t:.2f} |")
    print(f"per-episode metrics identical across executors: {agree}")
    out = {
        "episodes_per_min_1": round(60 * n / t1, 2),
        "episodes_per_min_2_process": round(60 * n / t2, 2),
        "episodes_per_min_2_ray": None if args.no_ray else round(60 * n / t3, 2),
        "speedup_process": round(t1 / t2, 3),
        "speedup_ray": None if args.no_ray else round(t1 / t3, 3),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
