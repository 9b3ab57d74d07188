"""Evaluate the agent on a mesh file: your HM3D / Gibson / MP3D / Replica scan, or any .glb/.ply.

``--scene PATH`` loads a scan with ``load_scene`` (Z-up as HM3D, Gibson and MP3D store it;
``--up-axis y`` for Y-up glTF). For HM3D use the raw ``*.glb`` files, not the
basis-compressed ``*.basis.glb`` ones (see docs/simulator.md). Without ``--scene``, the
script exports a generated apartment to ``.glb`` with ``export_glb`` and loads it back, so
the same code path runs. It then samples episodes on the mesh, saves them (they reference
the file, so ``anyimagenav eval`` can rerun them), and evaluates the reference agent on each.

Run:  python examples/07_real_mesh.py [--scene PATH] [--episodes N] [--max-steps N] [--quick]
Writes DIR/episodes.json and DIR/results.json (default DIR = out/07_real_mesh), plus
DIR/generated_scene.glb without --scene.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from anyimagenav.agent import AgentConfig, AnyImageNavAgent
from anyimagenav.eval import run_episode
from anyimagenav.sim import (
    MeshSimulator,
    ProceduralScene,
    ProceduralSceneConfig,
    SensorConfig,
    SimConfig,
    export_glb,
    generate_episodes,
    load_scene,
    save_episodes,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=Path, help=".glb/.gltf/.obj/.ply mesh (default: generated)")
    parser.add_argument("--up-axis", choices=("z", "y"), default="z", help="the file's up axis")
    parser.add_argument("--out", type=Path, default=Path("out/07_real_mesh"))
    parser.add_argument("--episodes", type=int, default=2, help="episodes to sample and run")
    parser.add_argument("--difficulty", default="easy", help="comma list of easy, medium, hard")
    parser.add_argument("--max-steps", type=int, default=150, help="step budget per episode")
    parser.add_argument("--size", type=int, default=128, help="camera width = height (pixels)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="one short episode (for CI)")
    args = parser.parse_args()
    if args.quick:
        args.episodes, args.max_steps, args.size = 1, 30, 96
    args.out.mkdir(parents=True, exist_ok=True)

    path = args.scene
    if path is None:
        # Stand-in for a scan: a generated apartment written as a binary glTF (Z-up, like HM3D).
        # A mesh file carries no object ids, so goal photos must see far to count as
        # informative: use a full-size apartment (8-12 x 6-9 m) rather than a small one.
        scene_in = ProceduralScene(seed=args.seed, config=ProceduralSceneConfig())
        path = export_glb(scene_in, args.out / "generated_scene.glb")
        print(f"exported a generated apartment to {path}")
    t0 = time.perf_counter()
    # The .npz cache makes the second load of a big scan fast; keep it out of the data folder.
    scene = load_scene(path, up_axis=args.up_axis, cache_dir=args.out / "scene_cache")
    lo, hi = scene.bounds
    print(
        f"loaded {path.name}: {scene.num_triangles} triangles, floor at z = {scene.floor_z:.2f} m, "
        f"extent {(hi - lo).round(1).tolist()} m ({time.perf_counter() - t0:.1f} s)"
    )

    sim_config = SimConfig(sensor=SensorConfig(width=args.size, height=args.size))
    episodes = generate_episodes(
        scene,
        count=args.episodes,
        seed=args.seed,
        difficulties=tuple(args.difficulty.split(",")),
        sim_config=sim_config,
    )
    save_episodes(episodes, args.out / "episodes.json")
    sim = MeshSimulator(scene, sim_config)
    rows: list[dict[str, Any]] = []
    for ep in episodes:
        agent = AnyImageNavAgent(AgentConfig(max_steps=args.max_steps))
        r = run_episode(sim, ep, agent, success_distance_m=1.0)  # the papers' 1.0 m, explicit
        rows.append(
            {
                "episode_id": r.episode_id,
                "difficulty": r.difficulty,
                "geodesic_m": r.geodesic_distance_m,
                "success": r.success,
                "spl": r.spl,
                "eps_pos_m": r.eps_pos_m,
                "eps_head_deg": r.eps_head_deg,
                "steps": r.steps,
                "geometry_calls": r.geometry_calls,
                "failure": r.failure,
            }
        )
        print(
            f"{r.episode_id}: success={r.success} eps_pos={r.eps_pos_m:.2f} m "
            f"eps_head={r.eps_head_deg:.1f} deg steps={r.steps} failure={r.failure}"
        )
    sim.close()
    n = len(rows)
    summary = {
        "scene": str(path),
        "episodes": n,
        "max_steps": args.max_steps,
        "success_distance_m": 1.0,
        "SR": sum(r["success"] for r in rows) / n if n else 0.0,
        "SPL": sum(r["spl"] for r in rows) / n if n else 0.0,
        "results": rows,
    }
    (args.out / "results.json").write_text(json.dumps(summary, indent=2))
    print(
        f"SR {summary['SR']:.2f}, SPL {summary['SPL']:.2f} over {n} episodes; {args.out / 'results.json'}"
    )
    print(
        "the same with the harness (resumable, parallel):\n"
        f"  anyimagenav eval --episodes {args.out / 'episodes.json'} --out {args.out / 'run'}"
    )


if __name__ == "__main__":
    main()
