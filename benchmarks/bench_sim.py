"""Benchmark the built-in simulator: ms per RGB-D frame and steps per second.

Renders from random navigable poses of a procedural apartment at 128x128,
256x256 and 640x480, and of the same apartment subdivided to >= 1 M
triangles at 256x256 and 640x480; then runs the full step loop (motion with
collisions + rendering) at 256x256. Prints a table, then one JSON line with
the keys ``procedural_128_ms``, ``procedural_256_ms``, ``procedural_640x480_ms``,
``mesh1m_256_ms``, ``mesh1m_640x480_ms``, ``steps_per_s`` (medians).

Usage::

    python benchmarks/bench_sim.py [--frames 40] [--steps 200] [--seed 0]

Targets on a 2-core machine: <= 10 ms at 256x256 (procedural) and <= 25 ms at
256x256 on a 1 M-triangle mesh. Numbers on a shared machine vary with load.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

import numpy as np

from anyimagenav.actions import DiscreteAction
from anyimagenav.sim import (
    AgentBodyConfig,
    MeshSimulator,
    ProceduralScene,
    Scene,
    SensorConfig,
    SimConfig,
    camera_world_from_cam,
    navigability_for,
)


def subdivide(scene: Scene, min_triangles: int) -> Scene:
    """Split every triangle into four (edge midpoints) until there are >= ``min_triangles``."""
    v = scene.vertices[scene.triangles].astype(np.float64)  # (T, 3, 3)
    uv = scene.tri_uv.astype(np.float64)
    tex, col, obj = scene.tri_texture, scene.tri_color, scene.tri_object
    while v.shape[0] < min_triangles:
        a, b, c = v[:, 0], v[:, 1], v[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        ua, ub, uc = uv[:, 0], uv[:, 1], uv[:, 2]
        uab, ubc, uca = (ua + ub) / 2, (ub + uc) / 2, (uc + ua) / 2
        v = np.concatenate(
            [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
        )
        uv = np.concatenate(
            [
                np.stack(t, axis=1)
                for t in ((ua, uab, uca), (uab, ub, ubc), (uca, ubc, uc), (uab, ubc, uca))
            ]
        )
        tex, col, obj = np.tile(tex, 4), np.tile(col, (4, 1)), np.tile(obj, 4)
    n = v.shape[0]
    return Scene(
        vertices=v.reshape(-1, 3).astype(np.float32),
        triangles=np.arange(3 * n, dtype=np.int32).reshape(n, 3),
        tri_uv=uv.astype(np.float32),
        tri_texture=tex,
        textures=scene.textures,
        tri_color=col,
        tri_object=obj,
        objects=scene.objects,
        floor_z=scene.floor_z,
        name=f"{scene.name}-subdivided",
    )


def _poses(scene: Scene, count: int, seed: int) -> list[np.ndarray]:
    nav = navigability_for(scene, AgentBodyConfig())
    rng = np.random.default_rng(seed)
    xy = nav.sample_cells(rng, nav.largest_component(), count)
    yaw = rng.uniform(-math.pi, math.pi, count)
    return [camera_world_from_cam([p[0], p[1], 0.88], float(y)) for p, y in zip(xy, yaw)]


def _frame_ms(
    scene: Scene, width: int, height: int, poses: list[np.ndarray]
) -> tuple[float, float]:
    """Median wall-clock and CPU (all threads) milliseconds per RGB-D frame."""
    sim = MeshSimulator(scene, SimConfig(sensor=SensorConfig(width=width, height=height)))
    for pose in poses[:3]:  # warm-up (ray tables, caches)
        sim.render(pose)
    wall, cpu = [], []
    for pose in poses:
        t0, c0 = time.perf_counter(), time.process_time()
        sim.render(pose)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def _steps_per_s(scene: Scene, steps: int, seed: int) -> float:
    sim = MeshSimulator(scene, SimConfig(sensor=SensorConfig(width=256, height=256)))
    nav = sim.navigability
    rng = np.random.default_rng(seed)
    start = nav.sample_cells(rng, nav.largest_component(), 1)[0]
    sim.reset_to([start[0], start[1], 0.0], 0.0)
    choices = [DiscreteAction.MOVE_FORWARD] * 3 + [
        DiscreteAction.TURN_LEFT,
        DiscreteAction.TURN_RIGHT,
    ]
    acts = [choices[int(k)] for k in rng.integers(0, len(choices), steps)]
    t0 = time.perf_counter()
    for a in acts:
        sim.step(a)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames per measurement")
    ap.add_argument("--steps", type=int, default=200, help="steps for steps_per_s")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    t0 = time.perf_counter()
    scene = ProceduralScene(args.seed)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    big = subdivide(scene, 1_000_000)
    sub_s = time.perf_counter() - t0
    poses = _poses(scene, args.frames, args.seed)

    results: dict[str, float] = {}
    rows = []
    for key, sc, w, h in (
        ("procedural_128_ms", scene, 128, 128),
        ("procedural_256_ms", scene, 256, 256),
        ("procedural_640x480_ms", scene, 640, 480),
        ("mesh1m_256_ms", big, 256, 256),
        ("mesh1m_640x480_ms", big, 640, 480),
    ):
        ms, cpu_ms = _frame_ms(sc, w, h, poses)
        results[key] = round(ms, 2)
        rows.append(
            (key, f"{sc.num_triangles:,}", f"{w}x{h}", f"{ms:8.2f} ms", f"{cpu_ms:8.2f} ms")
        )
    results["steps_per_s"] = round(_steps_per_s(scene, args.steps, args.seed), 1)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"# bench_sim on {platform.machine()} ({os.cpu_count()} CPUs, load average {load:.1f}), "
        f"procedural scene built in {build_s:.2f} s, subdivided in {sub_s:.2f} s"
    )
    print(f"{'measurement':<24}{'triangles':>12}{'size':>10}{'median wall':>14}{'median CPU':>14}")
    for r in rows:
        print(f"{r[0]:<24}{r[1]:>12}{r[2]:>10}{r[3]:>14}{r[4]:>14}")
    print(
        f"{'steps_per_s (256x256)':<24}{scene.num_triangles:>12,}{'256x256':>10}{results['steps_per_s']:>11.1f} /s"
    )
    print(json.dumps(results))


if __name__ == "__main__":
    main()
