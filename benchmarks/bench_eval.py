"""Evaluation throughput: episodes per minute with 1 and 2 workers, process pool and Ray.

The same episode set (generated once: one procedural apartment, small camera and
step budget so the run stays short) is evaluated by

- a process pool of 1 worker (the baseline),
- a process pool of 2 workers,
- Ray with 2 actors on a local cluster of 2 CPUs,

each worker with one BLAS/OpenMP thread and one ray-casting thread. Every
executor first runs a warm-up pass (one episode per worker: imports, the scene,
the navigability grid), then the timed pass on the set, so the numbers are the
steady-state rate a long evaluation sees. The timed passes must agree exactly on
every episode's metrics (checked). Target: 2 workers >= 1.7 x one worker on a
2-core machine (the work per episode is independent, CPU-bound and single-threaded).

Run:  python benchmarks/bench_eval.py [--episodes 8] [--resolution 64x64] [--max-steps 40]
The final line is one JSON object with the keys ``episodes_per_min_1``,
``episodes_per_min_2_process``, ``episodes_per_min_2_ray``, ``speedup_process``,
``speedup_ray``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from anyimagenav.eval.episode_io import load_episode_file
from anyimagenav.eval.executors import Executor, ProcessExecutor, RayExecutor
from anyimagenav.eval.harness import evaluate
from anyimagenav.eval.records import comparable, read_results
from anyimagenav.eval.sim_episodes import generate_episode_set


def _timed(
    name: str, ex: Executor, warm: list[dict[str, Any]], eps: list[dict[str, Any]],
    config: dict[str, Any], root: Path,
) -> tuple[float, dict[str, Any]]:  # fmt: skip
    try:
        evaluate(warm, root / f"{name}-warm", config=config, executor=ex, progress=False)
        t0 = time.perf_counter()
        evaluate(eps, root / name, config=config, executor=ex, progress=False)
        wall = time.perf_counter() - t0
    finally:
        ex.close()
    recs = {r["episode_id"]: comparable(r) for r in read_results(root / name / "results.jsonl")}
    return wall, recs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=8, help="timed episodes (default 8)")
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
        rows: list[tuple[str, int, float]] = []
        t1, r1 = _timed("process-1", ProcessExecutor(1), warm[:1], eps, config, root)
        rows.append(("process", 1, t1))
        t2, r2 = _timed("process-2", ProcessExecutor(2), warm, eps, config, root)
        rows.append(("process", 2, t2))
        agree = r1 == r2
        t3 = float("nan")
        if not args.no_ray:
            t3, r3 = _timed("ray-2", RayExecutor(2), warm, eps, config, root)
            rows.append(("ray", 2, t3))
            agree = agree and r1 == r3
    n = len(eps)
    print(f"{n} episodes, {w}x{h} camera, {args.max_steps} steps max, one procedural scene")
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
