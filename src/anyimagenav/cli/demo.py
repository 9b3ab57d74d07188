"""``anyimagenav demo``: one episode with a video, a map and metrics (:mod:`anyimagenav.apps.demo`)."""

from __future__ import annotations

import argparse

from anyimagenav.cli._common import SubParsers, positive_int, resolution

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    """Run ``anyimagenav demo`` with the parsed ``args``; 0 on success (errors raise, ``main`` prints them)."""
    from anyimagenav.apps.demo import run_demo

    result = run_demo(
        out_dir=args.out,
        seed=args.seed,
        difficulty=args.difficulty,
        action_space=args.action_space,
        resolution=args.resolution,
        max_steps=args.max_steps,
        video=not args.no_video,
        fps=args.fps,
        config=args.config,
    )
    print(result["paragraph"])
    return 0


def register(sub: SubParsers[argparse.ArgumentParser]) -> None:
    """Add the command to ``sub``."""
    p = sub.add_parser(
        "demo",
        help="one episode on a generated scene with the weight-free backends, with a video",
        description="Run one ImageNav episode on a generated apartment with the default "
        "(weight-free) backends and write DIR/episode.mp4 (or .gif without a video codec: RGB, "
        "the BEV map with relevance, frontiers, path, goal estimate vs ground truth, state), "
        "DIR/bev.png and DIR/metrics.json, then print a one-paragraph summary.",
    )
    p.add_argument("--out", default="demo", metavar="DIR", help="output directory (default: demo)")
    p.add_argument(
        "--seed", type=int, default=3,
        help="scene and episode seed (default 3, an apartment where the goal is a few rooms "
        "away; other seeds give other apartments, docs/results.md has rates over many)",
    )  # fmt: skip
    p.add_argument(
        "--difficulty", choices=("easy", "medium", "hard"), default="easy",
        help="start-to-goal geodesic distance band: easy 1.5-3 m, medium 3-5 m, hard 5-10 m",
    )  # fmt: skip
    p.add_argument(
        "--action-space", choices=("discrete", "continuous"), default="continuous",
        help="continuous (MoveBy; the finest last meter, default) or discrete (0.25 m, 30 deg)",
    )  # fmt: skip
    p.add_argument(
        "--resolution",
        type=resolution,
        default=(256, 256),
        metavar="WxH",
        help="camera resolution (default 256x256, as docs/results.md)",
    )
    p.add_argument("--max-steps", type=positive_int, default=300, help="step budget (default 300)")
    p.add_argument(
        "--config", default="weightfree", metavar="NAME|FILE",
        help="run configuration: a preset name (default 'weightfree': verify every second "
        "step, as docs/results.md measures) or a JSON file of agent/sim overrides",
    )  # fmt: skip
    p.add_argument("--fps", type=positive_int, default=8, help="video frame rate (default 8)")
    p.add_argument("--no-video", action="store_true", help="skip the video (faster)")
    p.set_defaults(func=run)
