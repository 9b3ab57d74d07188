"""``anyimagenav navigate``: the agent on your own scan and goal photo (:mod:`anyimagenav.apps.navigate`)."""

from __future__ import annotations

import argparse

from anyimagenav.cli._common import SubParsers, positive_int, resolution

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    """Run ``anyimagenav navigate`` with the parsed ``args``; 0 on success (errors raise)."""
    from anyimagenav.apps.navigate import navigate_cli

    result = navigate_cli(
        scene=args.scene, goal=args.goal, start=args.start, out=args.out,
        goal_pose=args.goal_pose, goal_hfov=args.goal_hfov, goal_intrinsics=args.goal_intrinsics,
        up_axis=args.up_axis, floor_z=args.floor_z, resolution=args.resolution,
        hfov_deg=args.hfov, action_space=args.action_space, max_steps=args.max_steps,
        config=args.config, video=not args.no_video, fps=args.fps,
    )  # fmt: skip
    print(result["paragraph"])
    return 0


def register(sub: SubParsers[argparse.ArgumentParser]) -> None:
    """Add the command to ``sub``."""
    p = sub.add_parser(
        "navigate",
        help="the agent on your own scan and goal photo: video, map and metrics",
        description="Run the reference agent in your own mesh (.glb/.gltf/.obj/.ply) from "
        "--start toward the goal photo --goal, and write DIR/episode.mp4, DIR/bev.png, "
        "DIR/scene_topdown.png and DIR/metrics.json (scored when --goal-pose is given). "
        "Nothing is written next to the mesh (its cache goes to the per-user cache "
        "directory, $ANYIMAGENAV_CACHE_DIR to move it). Poses are in the mesh's Z-up world "
        "(docs/conventions.md), headings in degrees counter-clockwise from +x; write "
        "--start=-1.2,0.4,90 (with '=') when the first number is negative.",
    )
    p.add_argument("--scene", required=True, metavar="MESH", help="your mesh file")
    p.add_argument("--goal", required=True, metavar="IMAGE", help="the goal photo (PNG, JPEG...)")
    p.add_argument(
        "--start", required=True, metavar="X,Y,YAW_DEG",
        help="start floor point and heading (X,Y,Z,YAW_DEG on a multi-storey scan)",
    )  # fmt: skip
    p.add_argument("--out", default="navigate", metavar="DIR", help="output directory")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--goal-hfov", type=float, default=None, metavar="DEG",
        help="the photo's horizontal field of view; without it and --goal-intrinsics the "
        "agent gets no intrinsics and the weight-free backend searches the field of view",
    )  # fmt: skip
    g.add_argument(
        "--goal-intrinsics", default=None, metavar="FX,FY,CX,CY",
        help="the photo's pinhole intrinsics in pixels (pixel centres at +0.5)",
    )  # fmt: skip
    p.add_argument(
        "--goal-pose", default=None, metavar="X,Y,YAW_DEG",
        help="where the photo was taken, to score the episode (success, SPL, errors)",
    )  # fmt: skip
    p.add_argument("--up-axis", choices=("z", "y"), default="z", help="the mesh's up axis")
    p.add_argument("--floor-z", type=float, default=None, help="floor height (default: detected)")
    p.add_argument(
        "--resolution", type=resolution, default=(256, 256), metavar="WxH",
        help="agent camera resolution (default 256x256)",
    )  # fmt: skip
    p.add_argument("--hfov", type=float, default=90.0, help="agent camera field of view (90)")
    p.add_argument(
        "--action-space", choices=("discrete", "continuous"), default="continuous",
        help="continuous (MoveBy, default) or discrete (0.25 m, 30 deg)",
    )  # fmt: skip
    p.add_argument("--max-steps", type=positive_int, default=300, help="step budget (300)")
    p.add_argument("--config", default="weightfree", metavar="NAME|FILE", help="run preset")
    p.add_argument("--fps", type=positive_int, default=8, help="video frame rate (default 8)")
    p.add_argument("--no-video", action="store_true", help="skip the video (faster)")
    p.set_defaults(func=run)
