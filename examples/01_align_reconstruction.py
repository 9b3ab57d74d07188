"""Recover a goal camera pose from a foundation-model-style reconstruction with Sim3Aligner.

A multi-view model (VGGT, Pi3, DA3, ...) returns camera poses in its own frame, at its own
scale. The robot knows where its keyframes were (odometry). Sim3Aligner fits the similarity
between the two (paper Eq. 9 plus the orientation correction) and carries the goal camera,
which only the model has seen, into the robot's map.

Run:  python examples/01_align_reconstruction.py [--out DIR] [--noise 0.01]
Writes DIR/alignment.json (default DIR = out/01_align_reconstruction).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from anyimagenav.eval.metrics import heading_error_deg, position_error_m
from anyimagenav.geometry import Sim3, Sim3Aligner, Sim3AlignerConfig, look_at, yaw_of
from anyimagenav.geometry.transforms import rot_z


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/01_align_reconstruction"))
    parser.add_argument(
        "--noise", type=float, default=0.01, help="pose noise of the 'model' (m, rad)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    # The robot drove along a gentle arc, camera 0.88 m above the floor (world Z-up, metres).
    keyframes = []
    for k in range(8):
        a = 0.15 * k
        eye = np.array([2.0 * math.cos(a), 2.0 * math.sin(a), 0.88])
        keyframes.append(look_at(eye, eye + [math.cos(a + 1.8), math.sin(a + 1.8), 0.0]))
    world_from_keyframes = np.stack(keyframes)
    # The goal photo was taken here; only the model "sees" it.
    world_from_goal = look_at([0.6, 1.5, 0.88], [0.0, 3.0, 0.88])

    # The model's frame: an arbitrary similarity of the world (scale 0.37), plus a little noise.
    model_from_world = Sim3(scale=0.37, rotation=rot_z(1.1), translation=np.array([3.0, -1.0, 0.5]))

    def predict(world_from_cam: np.ndarray) -> np.ndarray:
        pose = model_from_world.apply_pose(world_from_cam)
        pose[:3, 3] += rng.normal(0.0, args.noise * 0.37, 3)
        return pose

    pred_keyframes = np.stack([predict(t) for t in world_from_keyframes])
    pred_goal = predict(world_from_goal)

    alignment = Sim3Aligner(Sim3AlignerConfig()).align(pred_keyframes, world_from_keyframes)
    goal_estimate = alignment.apply(pred_goal)

    pos_err = position_error_m(goal_estimate[:2, 3], world_from_goal[:2, 3])
    yaw_err = heading_error_deg(yaw_of(goal_estimate), yaw_of(world_from_goal))
    report = {
        "scale": alignment.scale,
        "residual_rms_m": alignment.residual_rms_m,
        "conditioning": alignment.conditioning,
        "collinear": alignment.collinear,
        "predicted_goal_error_m": alignment.predicted_goal_error_m(goal_estimate[:3, 3]),
        "goal_position_error_m": pos_err,
        "goal_yaw_error_deg": yaw_err,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "alignment.json").write_text(json.dumps(report, indent=2))
    print(
        f"Sim(3) scale {alignment.scale:.3f} (true {1 / 0.37:.3f}); goal recovered to "
        f"{pos_err * 100:.1f} cm and {yaw_err:.2f} deg; report in {args.out / 'alignment.json'}"
    )


if __name__ == "__main__":
    main()
