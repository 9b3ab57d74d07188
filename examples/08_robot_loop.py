"""Drive the reference agent from a robot's own loop: plain arrays in, actions out.

A robot stack has no simulator API: it has a camera driver that gives an RGB
image and a depth image, an odometry or SLAM pose, a calibration file with the
intrinsics, and a base that takes velocity or displacement commands. This
example plays the robot with the built-in simulator *behind a thin bridge*:
the agent only ever sees numpy arrays and numbers, and answers with
:class:`~anyimagenav.actions.MoveBy` (drive this far, turn this much), which a
base controller would execute.

The camera is 320 x 240 with a 75 degree field of view, given as raw
calibration numbers (fx, fy, cx, cy), not as a simulator setting.

Run (CPU, well under a minute)::

    python examples/08_robot_loop.py [OUTPUT_DIR]

It writes to ``OUTPUT_DIR`` (default ``examples-out/08_robot_loop``):
``trace.jsonl`` (one line per step: state, S_rel, S_conf, estimate, action),
``summary.json`` (errors against the ground truth) and ``goal_vs_final.png``
(the goal photo beside the robot's last view).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

# One BLAS thread: numpy right after open3d's ray casts is slow with more (DESIGN.md section 5).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


class SimulatedRobot:
    """What a robot driver offers: ``read()`` arrays and ``drive(forward_m, turn_rad)``.

    Internally it is the built-in simulator; nothing of it leaks to the agent.
    """

    def __init__(self, scene_seed: int, width: int, height: int, hfov_deg: float) -> None:
        from anyimagenav.sim import (
            MeshSimulator,
            ProceduralScene,
            SensorConfig,
            SimConfig,
            generate_episodes,
        )

        cfg = SimConfig(sensor=SensorConfig(width=width, height=height, hfov_deg=hfov_deg))
        scene = ProceduralScene(seed=scene_seed)
        self._sim = MeshSimulator(scene, cfg, nthreads=1)
        self.episode = generate_episodes(
            scene, "imagenav", 1, seed=scene_seed, difficulties=["easy"], sim_config=cfg
        )[0]
        self._obs = self._sim.reset(self.episode)

    def goal_photo(self):  # type: ignore[no-untyped-def]
        """The photo the user hands the robot (and, for scoring only, where it was taken)."""
        g = self._sim.goal_image()
        return g.rgb, g.world_from_cam_gt

    def read(self):  # type: ignore[no-untyped-def]
        """(rgb uint8 (H, W, 3), depth float32 metres (H, W), world_from_cam (4, 4))."""
        o = self._obs
        return o.rgb.copy(), o.depth_m.copy(), o.world_from_cam.copy()

    def drive(self, forward_m: float, turn_rad: float) -> None:
        """Turn by ``turn_rad`` (CCW), then drive ``forward_m`` (the base clips both)."""
        from anyimagenav.actions import MoveBy

        self._obs = self._sim.step(MoveBy(forward_m=forward_m, turn_rad=turn_rad))


def main(out_dir: Path) -> int:
    import numpy as np

    from anyimagenav.actions import DiscreteAction, MoveBy
    from anyimagenav.agent import ActionConfig, AgentConfig, AnyImageNavAgent, CascadeConfig
    from anyimagenav.geometry import yaw_of
    from anyimagenav.types import CameraIntrinsics

    t0 = time.perf_counter()
    width, height, hfov = 320, 240, 75.0
    robot = SimulatedRobot(scene_seed=4, width=width, height=height, hfov_deg=hfov)
    # The calibration file: plain numbers (here those of the simulated camera).
    f = (width / 2) / math.tan(math.radians(hfov) / 2)
    intrinsics = CameraIntrinsics(
        fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height
    )

    config = AgentConfig(
        actions=ActionConfig(mode="continuous"),
        # The weight-free geometry backend is cheap: verify every other step.
        cascade=CascadeConfig(gate_always_open=True, verify_cooldown_steps=1),
        max_steps=200,
    )
    agent = AnyImageNavAgent(config)
    goal_rgb, goal_truth = robot.goal_photo()
    agent.reset(goal_rgb, intrinsics)  # the photo was taken with the same camera

    out_dir.mkdir(parents=True, exist_ok=True)
    steps = 0
    with open(out_dir / "trace.jsonl", "w") as trace:
        while True:
            rgb, depth, pose = robot.read()
            action = agent.act(
                {"rgb": rgb, "depth": depth, "world_from_cam": pose, "intrinsics": intrinsics}
            )
            rec = asdict(agent.trace[-1])
            rec["state"] = rec["state"].value
            rec["states"] = [s.value for s in rec["states"]]
            if rec["scan_match"] is not None:  # the odometry correction's outcome (an enum)
                rec["scan_match"] = rec["scan_match"].value
            rec["events"] = [
                {"kind": e.kind.value, "detail": e.detail} for e in agent.trace[-1].events
            ]
            trace.write(json.dumps(rec) + "\n")
            steps += 1
            if action is DiscreteAction.STOP:
                break
            if isinstance(action, MoveBy):
                robot.drive(action.forward_m, action.turn_rad)
            else:  # a discrete action, if configured: map it to the same base command
                robot.drive(0.25 if action is DiscreteAction.MOVE_FORWARD else 0.0, 0.0)

    rgb, _, pose = robot.read()
    pos_err = float(np.hypot(*(pose[:2, 3] - goal_truth[:2, 3])))
    head_err = abs(
        math.degrees((yaw_of(pose) - yaw_of(goal_truth) + math.pi) % (2 * math.pi) - math.pi)
    )
    summary = {
        "steps": steps,
        "stop_reason": str(agent.stop_reason),
        "position_error_m": pos_err,
        "heading_error_deg": head_err,
        "success_1m": pos_err < 1.0,
        "geometry_calls": agent.geometry_calls,
        "wall_time_s": round(time.perf_counter() - t0, 1),
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    try:
        from anyimagenav.sim.render import save_png

        save_png(out_dir / "goal_vs_final.png", np.concatenate([goal_rgb, rgb], axis=1))
    except Exception as exc:  # the picture is a nicety; the numbers are written already
        print(f"(no picture: {exc})")
    print(json.dumps(summary))
    print(f"outputs in {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("examples-out/08_robot_loop")))
