"""How the agent step's costly stages scale: keyframe count, image size, map size.

Measures, with process-CPU time (the better estimate of the uncontended cost on
a shared machine) and one BLAS thread:

1. the weight-free geometry backend's call (:func:`anyimagenav.testing.make_geometry_case`
   goals, 256 x 256) against the number of keyframes, with a cold feature cache
   (every image's SIFT computed) and a warm one (a sliding window: one new keyframe
   per call);
2. the geometry call (4 keyframes, cold and warm) and the hand-crafted feature
   backend against the image side;
3. the safe FMM planner's distance field (``distance_from``, the explorer's field)
   and one ``plan`` across the map, against the side of a square map of 5 cm cells
   (rooms of 4 m with doorways, the agent in a corner).

Run:  python benchmarks/plot_scaling.py [--out docs/assets/performance_scaling.png]

Prints one JSON object with every measured point and writes the figure.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _cpu_ms(fn: Callable[[], object], repeats: int) -> float:
    import numpy as np

    out = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return 1e3 * float(np.median(out))


def geometry_vs_keyframes(counts: list[int], cases: int) -> dict[str, list[float]]:
    """Median CPU ms of a geometry call with ``n`` keyframes (cold and warm cache)."""
    import numpy as np

    from anyimagenav.backends.geometry.weightfree import WeightFreeGeometry
    from anyimagenav.testing import SyntheticRoom, make_geometry_case

    room = SyntheticRoom.generate(1000)
    cold, warm = [], []
    for n in counts:
        c_ms, w_ms = [], []
        for seed in range(cases):
            case = make_geometry_case(seed, n_keyframes=n + 1, image_size=(256, 256), room=room)
            views = list(case.views)
            goal = views[-1]
            c_ms.append(
                _cpu_ms(lambda v=[*views[:n], goal]: WeightFreeGeometry().infer(v), 1)  # type: ignore[misc]
            )
            backend = WeightFreeGeometry()
            backend.infer([*views[:n], goal])
            w_ms.append(_cpu_ms(lambda v=[*views[1 : n + 1], goal], b=backend: b.infer(v), 1))  # type: ignore[misc]
        cold.append(float(np.median(c_ms)))
        warm.append(float(np.median(w_ms)))
    return {"keyframes": [float(n) for n in counts], "cold_ms": cold, "warm_ms": warm}


def cost_vs_image_size(sides: list[int], cases: int) -> dict[str, list[float]]:
    """Geometry call (4 keyframes) and hand-crafted features against the image side."""
    import numpy as np

    from anyimagenav.backends.features.handcrafted import HandcraftedFeatures
    from anyimagenav.backends.geometry.weightfree import WeightFreeGeometry
    from anyimagenav.testing import SyntheticRoom, make_geometry_case

    room = SyntheticRoom.generate(1000)
    feats = HandcraftedFeatures()
    cold, warm, hand = [], [], []
    for side in sides:
        c_ms, w_ms, h_ms = [], [], []
        for seed in range(cases):
            case = make_geometry_case(seed, n_keyframes=5, image_size=(side, side), room=room)
            views = list(case.views)
            goal = views[-1]
            c_ms.append(
                _cpu_ms(lambda v=[*views[:4], goal]: WeightFreeGeometry().infer(v), 1)  # type: ignore[misc]
            )
            backend = WeightFreeGeometry()
            backend.infer([*views[:4], goal])
            w_ms.append(_cpu_ms(lambda v=[*views[1:5], goal], b=backend: b.infer(v), 1))  # type: ignore[misc]
            h_ms.append(_cpu_ms(lambda r=goal.rgb: feats.extract(r), 3))  # type: ignore[misc]
        cold.append(float(np.median(c_ms)))
        warm.append(float(np.median(w_ms)))
        hand.append(float(np.median(h_ms)))
    return {
        "side_px": [float(s) for s in sides],
        "geometry_cold_ms": cold,
        "geometry_warm_ms": warm,
        "handcrafted_ms": hand,
    }


def _rooms_grid(side_m: float, cell_m: float) -> Any:
    """Obstacles of a square map tiled with 4 m rooms (0.1 m walls, 1 m doorways)."""
    import numpy as np

    n = round(side_m / cell_m)
    grid = np.zeros((n, n), bool)
    room = round(4.0 / cell_m)
    wall = max(1, round(0.1 / cell_m))
    door = round(1.0 / cell_m)
    for k in range(0, n, room):
        grid[k : k + wall, :] = True
        grid[:, k : k + wall] = True
    for k in range(0, n, room):
        for j in range(0, n, room):
            mid = j + room // 2
            grid[k : k + wall, mid - door // 2 : mid + door // 2] = False
            grid[mid - door // 2 : mid + door // 2, k : k + wall] = False
    grid[0:wall, :] = grid[-wall:, :] = True
    grid[:, 0:wall] = grid[:, -wall:] = True
    return grid


def planning_vs_map_size(sides_m: list[float]) -> dict[str, list[float]]:
    """Distance field and one plan across the map, against the map side."""
    from anyimagenav.mapping.grid import GridSpec
    from anyimagenav.planning.safe_fmm import SafeFMMPlanner

    planner = SafeFMMPlanner()
    start = (2.0, 2.0)
    field_ms, plan_ms = [], []
    for side in sides_m:
        spec = GridSpec.centered_at((side / 2.0, side / 2.0), side, 0.05)
        grid = _rooms_grid(side, 0.05)
        target = (side - 2.0, side - 2.0)
        field_ms.append(_cpu_ms(lambda g=grid, s=spec: planner.distance_from(g, s, start), 3))  # type: ignore[misc]
        plan_ms.append(
            _cpu_ms(lambda g=grid, s=spec, t=target: planner.plan(g, s, start, 0.0, t), 3)  # type: ignore[misc]
        )
    return {"side_m": sides_m, "distance_field_ms": field_ms, "plan_ms": plan_ms}


def plot(data: dict[str, Any], out: Path) -> None:
    """The three panels, written to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    k = data["keyframes"]
    axes[0].plot(k["keyframes"], k["cold_ms"], "o-", label="cold cache (every SIFT)")
    axes[0].plot(k["keyframes"], k["warm_ms"], "s-", label="sliding window (1 new keyframe)")
    axes[0].set(xlabel="keyframes per call", ylabel="CPU ms per geometry call", title="Keyframes")
    s = data["image"]
    axes[1].plot(s["side_px"], s["geometry_cold_ms"], "o-", label="geometry, cold (4 kf)")
    axes[1].plot(s["side_px"], s["geometry_warm_ms"], "s-", label="geometry, sliding window")
    axes[1].plot(s["side_px"], s["handcrafted_ms"], "^-", label="hand-crafted features")
    axes[1].set(xlabel="image side (px, square)", ylabel="CPU ms", title="Image size")
    m = data["map"]
    axes[2].plot(m["side_m"], m["distance_field_ms"], "o-", label="distance field (explorer)")
    axes[2].plot(m["side_m"], m["plan_ms"], "s-", label="plan across the map")
    axes[2].set(xlabel="map side (m, 5 cm cells)", ylabel="CPU ms", title="Map size")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", type=Path, default=Path("docs/assets/performance_scaling.png"))
    p.add_argument("--cases", type=int, default=3, help="geometry cases per point")
    args = p.parse_args(argv)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    data = {
        "keyframes": geometry_vs_keyframes([2, 4, 8, 16], args.cases),
        "image": cost_vs_image_size([128, 256, 384, 512], args.cases),
        "map": planning_vs_map_size([12.0, 24.0, 36.0, 48.0]),
    }
    plot(data, args.out)
    print(json.dumps(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
