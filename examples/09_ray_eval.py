"""Evaluate the agent on a Ray cluster: a local one by default, or yours with --ray-address.

Generates a small ImageNav episode set on one procedural apartment, runs it on two Ray
actors (each builds its own simulator and agent; only the episode records travel), then
prints the summary and checks that a serial run gives the same per-episode results.

Run:  python examples/09_ray_eval.py [--out DIR] [--episodes 4] [--ray-address HOST:PORT]
Writes DIR/episodes.json.gz, DIR/ray/ and DIR/serial/ (results.jsonl, summary.json);
default DIR = out/09_ray_eval. Needs the ray extra: pip install 'anyimagenav[ray]'.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from anyimagenav.eval.episode_io import load_episode_file
from anyimagenav.eval.executors import RayExecutor
from anyimagenav.eval.harness import evaluate
from anyimagenav.eval.records import comparable, read_results
from anyimagenav.eval.sim_episodes import generate_episode_set


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/09_ray_eval"))
    parser.add_argument("--episodes", type=int, default=4, help="episodes (default 4)")
    parser.add_argument("--workers", type=int, default=2, help="Ray actors (default 2)")
    parser.add_argument(
        "--ray-address", default=None, help="existing cluster (default: $RAY_ADDRESS or local)"
    )
    args = parser.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)  # an example: start afresh every time
    args.out.mkdir(parents=True)

    # A small, fast set: 64x48 camera and a 30-step budget keep this under a minute.
    eps_file = args.out / "episodes.json.gz"
    print(generate_episode_set(
        eps_file, task="imagenav", count=args.episodes, seed=0, difficulties=("easy",),
        resolution=(64, 48), max_steps=30, n_scenes=1, action_space="continuous",
    ))  # fmt: skip
    eset = load_episode_file(eps_file)
    config = {"task": eset.settings}

    t0 = time.perf_counter()
    executor = RayExecutor(args.workers, args.ray_address)  # local cluster, dashboard off
    try:
        summary = evaluate(eset.records, args.out / "ray", config=config, executor=executor)
    finally:
        executor.close()
    print(f"Ray ({args.workers} actors): {time.perf_counter() - t0:.1f} s")
    keys = ("n_episodes", "success_rate", "spl", "eps_pos_m_median", "eps_head_deg_median",
            "geometry_calls_mean", "failures")  # fmt: skip
    print(json.dumps({k: summary[k] for k in keys}, indent=1))

    # The same episodes in this process: identical per-episode results (seeds depend only on
    # the episode id, never on the worker or the order).
    evaluate(eset.records, args.out / "serial", config=config, progress=False)

    def load(run: str) -> dict[str, dict[str, object]]:
        rows = read_results(args.out / run / "results.jsonl")
        return {r["episode_id"]: comparable(r) for r in rows}

    same = load("ray") == load("serial")
    print(f"per-episode results identical to a serial run: {same}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
