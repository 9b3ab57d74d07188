"""RelevanceMap and FrontierScorer fed from a recorded sequence of RGB-D frames.

The components need no simulator: only arrays. This script records a short sequence once with
the built-in simulator and saves it as a plain ``.npz``. It then reloads the arrays and replays
them through the occupancy map, the BEV relevance map (paper Eq. 1-4) and the frontier scorer
(Eq. 5), as you would replay a robot's log. It draws the map with the relevance G in red, the
frontiers coloured by score, the chosen one in magenta, the path and the goal.

Bring your own log with ``--recording FILE.npz``. The file needs these keys (world Z-up in
metres, OpenCV camera axes, see docs/conventions.md):
    rgb (N, H, W, 3) uint8,  depth_m (N, H, W) float32 z-depth (0 = invalid),
    world_from_cam (N, 4, 4) float64,  intrinsics (6,) = fx, fy, cx, cy, width, height,
    goal_rgb (h, w, 3) uint8,  and optionally goal_xy (2,) to draw the true goal.

Run:  python examples/03_relevance_map_from_frames.py [--out DIR] [--recording FILE] [--quick]
Writes DIR/recording.npz (unless --recording) and DIR/relevance_bev.png
(default DIR = out/03_relevance_map_from_frames).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from anyimagenav.actions import DiscreteAction
from anyimagenav.backends import create_feature_backend
from anyimagenav.exploration import FrontierScorer
from anyimagenav.mapping import (
    OccupancyMap,
    RelevanceMap,
    draw_map,
    extract_frontiers,
    heading_deviation_deg,
)
from anyimagenav.planning import SafeFMMPlanner
from anyimagenav.types import CameraIntrinsics, Observation
from anyimagenav.viz import save_png


def record(path: Path, *, seed: int, frames: int, size: int) -> None:
    """Drive the built-in simulator through a look-around and a short walk; save plain arrays."""
    from anyimagenav.sim import (
        MeshSimulator,
        ProceduralScene,
        ProceduralSceneConfig,
        SensorConfig,
        SimConfig,
        generate_episodes,
    )

    small = ProceduralSceneConfig(width_range_m=(6.0, 7.0), depth_range_m=(5.0, 6.0), max_rooms=3)
    scene = ProceduralScene(seed=seed, config=small)
    config = SimConfig(sensor=SensorConfig(width=size, height=size))
    episode = generate_episodes(
        scene, count=1, seed=seed, difficulties=("easy",), sim_config=config
    )[0]
    sim = MeshSimulator(scene, config)
    obs = sim.reset(episode)
    log: list[Observation] = [obs]
    # 12 turns of 30 deg (a full look-around), then walk forward, turning left at walls.
    for k in range(frames - 1):
        action = DiscreteAction.TURN_LEFT if k < 12 or obs.collided else DiscreteAction.MOVE_FORWARD
        obs = sim.step(action)
        log.append(obs)
    k0 = log[0].intrinsics
    goal = sim.goal_image()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path,
        rgb=np.stack([o.rgb for o in log]),
        depth_m=np.stack([o.depth_m for o in log]),
        world_from_cam=np.stack([o.world_from_cam for o in log]),
        intrinsics=np.array([k0.fx, k0.fy, k0.cx, k0.cy, k0.width, k0.height]),
        goal_rgb=goal.rgb,
        goal_xy=goal.world_from_cam_gt[:2, 3],  # ground truth, only to draw it
    )
    sim.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/03_relevance_map_from_frames"))
    parser.add_argument("--recording", type=Path, help="replay this .npz instead of recording one")
    parser.add_argument("--seed", type=int, default=0, help="scene and episode seed")
    parser.add_argument("--frames", type=int, default=30, help="frames to record")
    parser.add_argument("--size", type=int, default=128, help="camera width = height (pixels)")
    parser.add_argument("--features", default="handcrafted", help="feature backend registry key")
    parser.add_argument("--quick", action="store_true", help="a short recording (for CI)")
    args = parser.parse_args()
    if args.quick:
        args.frames, args.size = 16, 96

    path = args.recording
    if path is None:
        path = args.out / "recording.npz"
        record(path, seed=args.seed, frames=args.frames, size=args.size)
        print(f"recorded {args.frames} frames to {path}")

    # From here on, nothing but arrays: this is where a robot log would come in.
    data = np.load(path)
    fx, fy, cx, cy, width, height = data["intrinsics"].tolist()
    intrinsics = CameraIntrinsics(fx, fy, cx, cy, int(width), int(height))
    features = create_feature_backend(args.features)
    goal_features = features.extract(data["goal_rgb"])  # once per goal
    occupancy, relevance = OccupancyMap(), RelevanceMap()
    for t in range(len(data["rgb"])):
        obs = Observation(
            rgb=data["rgb"][t],
            depth_m=data["depth_m"][t],
            world_from_cam=data["world_from_cam"][t],
            intrinsics=intrinsics,
            step=t,
        )
        occupancy.update(obs)  # first: G lives on the occupancy grid, masked by what was seen
        relevance.update(
            obs, current=features.extract(obs.rgb), goal=goal_features, occupancy=occupancy
        )
        print(
            f"frame {t:2d}: S_rel {relevance.s_rel:.3f}, view score {relevance.last_gate_score:.3f}"
        )

    # Frontiers with the Eq. 5 inputs: S from G, D from the planner's geodesic field, A, E.
    spec = occupancy.spec
    pose = data["world_from_cam"][-1]
    xy = pose[:2, 3].copy()
    yaw = math.atan2(pose[1, 2], pose[0, 2])  # the optical axis (camera z) projected on the floor
    distance = SafeFMMPlanner().distance_from(occupancy.obstacles, spec, xy)
    frontiers = extract_frontiers(
        occupancy.explored,
        occupancy.traversable,
        spec,
        relevance=relevance.value,
        distance_field=distance,
    )
    frontiers = [f for f in frontiers if math.isfinite(f.distance_m)]
    choice = FrontierScorer().select(
        frontiers, xy, heading_deviation_deg=heading_deviation_deg(xy, yaw, frontiers)
    )
    for i, f in enumerate(frontiers):
        mark = "  <- chosen" if i == choice.index else ""
        print(
            f"frontier {i}: S={f.relevance:.2f} D={f.distance_m:.2f} m E={f.info_gain:.2f} "
            f"score={choice.scores.score[i]:.3f}{mark}"
        )

    # G holds calibrated relevance in [0, 1] (RelevanceMapConfig.calibration, the default):
    # 1 where a ray beat this goal's 95th percentile. draw_map tints it by its maximum.
    picture = draw_map(
        spec,
        obstacles=occupancy.obstacles,
        explored=occupancy.explored,
        relevance=relevance.value,
        frontiers=frontiers,
        scores=choice.scores.score if frontiers else None,
        chosen=choice.index,
        path_xy=data["world_from_cam"][:, :2, 3],
        agent_xy=xy,
        agent_yaw_rad=yaw,
        target_xy=data["goal_xy"] if "goal_xy" in data else None,
        scale=3,
    )
    # Crop to the explored area (plus a margin) so the picture is not mostly grey.
    rows, cols = np.nonzero(occupancy.explored)
    if rows.size:
        m, s = 20, 3
        r0, r1 = max(rows.min() - m, 0), min(rows.max() + m, spec.rows)
        c0, c1 = max(cols.min() - m, 0), min(cols.max() + m, spec.cols)
        # draw_map is north-up: picture row 0 is grid row rows-1.
        picture = picture[(spec.rows - r1) * s : (spec.rows - r0) * s, c0 * s : c1 * s]
    args.out.mkdir(parents=True, exist_ok=True)
    out_png = save_png(args.out / "relevance_bev.png", picture)
    print(
        f"picture: {out_png} (tint = relevance G, magenta = chosen frontier, "
        "blue-green = other frontiers by score, red dot = true goal)"
    )


if __name__ == "__main__":
    main()
