"""SafeFMMPlanner against SemExp's plain FMM planner on your own occupancy grid.

Give it a PNG (dark pixels = obstacles) or a ``.npy`` bool array (True = obstacle) and the
cell size; by default it builds a small map with a gap narrower than the robot, which the
plain planner squeezes through and the safe planner (paper Eq. 6) avoids.

Run:  python examples/02_plan_on_occupancy_grid.py [--grid map.png --cell 0.05] [--out DIR]
Writes DIR/paths.png (default DIR = out/02_plan_on_occupancy_grid) and prints both paths.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from anyimagenav.mapping import GridSpec
from anyimagenav.planning import FMMPlanner, PlanResult, SafeFMMPlanner, SafeFMMPlannerConfig


def default_grid() -> np.ndarray:
    """A 6 x 4 m room split by a wall with a 0.35 m gap (narrower than 2 x 0.18 m) and a
    1.2 m opening further away."""
    obstacles = np.zeros((80, 120), dtype=bool)  # rows = y, cols = x, 5 cm cells
    obstacles[[0, -1], :] = True
    obstacles[:, [0, -1]] = True
    obstacles[:, 58:62] = True  # the dividing wall at x = 2.9-3.1 m
    obstacles[36:43, 58:62] = False  # 0.35 m gap near the straight line
    obstacles[2:26, 58:62] = False  # 1.2 m opening near the bottom wall
    return obstacles


def load_grid(path: Path) -> np.ndarray:
    if path.suffix == ".npy":
        return np.load(path).astype(bool)
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise SystemExit(f"cannot read {path}")
    return np.flipud(image < 128)  # image row 0 is the top (north); grid row 0 is y = origin


def walk(
    planner: SafeFMMPlanner | FMMPlanner,
    grid: np.ndarray,
    spec: GridSpec,
    start: np.ndarray,
    goal: np.ndarray,
    max_steps: int = 400,
) -> np.ndarray:
    """Follow the planner's short-term waypoints until it reports the goal reached."""
    position, yaw, path = start.astype(float), 0.0, [start.astype(float)]
    for _ in range(max_steps):
        result: PlanResult = planner.plan(grid, spec, position, yaw, goal)
        if not result.ok or result.reached:
            break
        step = result.waypoint_xy - position
        yaw = float(np.arctan2(step[1], step[0]))
        position = result.waypoint_xy.copy()
        path.append(position)
    return np.array(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=Path, help="PNG (dark = obstacle) or .npy bool grid")
    parser.add_argument("--cell", type=float, default=0.05, help="cell size in metres")
    parser.add_argument("--start", type=float, nargs=2, default=(1.0, 1.95))
    parser.add_argument("--goal", type=float, nargs=2, default=(5.0, 1.95))
    parser.add_argument("--out", type=Path, default=Path("out/02_plan_on_occupancy_grid"))
    args = parser.parse_args()

    grid = load_grid(args.grid) if args.grid else default_grid()
    spec = GridSpec(origin_xy_m=(0.0, 0.0), cell_m=args.cell, shape=grid.shape)
    start, goal = np.array(args.start), np.array(args.goal)

    safe = walk(SafeFMMPlanner(SafeFMMPlannerConfig()), grid, spec, start, goal)
    plain = walk(FMMPlanner(), grid, spec, start, goal)
    for name, path in (("safe FMM", safe), ("plain FMM", plain)):
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        print(
            f"{name:9s}: {len(path) - 1:3d} waypoints, {length:.2f} m, ends at {path[-1].round(2)}"
        )

    # Picture: north up (flip rows), obstacles black, safe path green, plain path red.
    scale = 4
    canvas = np.where(grid[..., None], 0, 255).astype(np.uint8).repeat(3, axis=2)
    canvas = cv2.resize(
        np.flipud(canvas), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST
    )
    for path, colour in ((plain, (0, 0, 255)), (safe, (0, 160, 0))):
        rc = spec.world_to_cell(path)
        pts = np.stack(
            [rc[:, 1] * scale + scale // 2, (grid.shape[0] - 1 - rc[:, 0]) * scale + scale // 2], 1
        )
        cv2.polylines(canvas, [pts.astype(np.int32)], False, colour, 2)
    args.out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out / "paths.png"), canvas)
    print(f"picture: {args.out / 'paths.png'} (green = safe, red = plain)")


if __name__ == "__main__":
    main()
