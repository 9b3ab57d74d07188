"""``anyimagenav episodes``: generate an episode set with its task settings."""

from __future__ import annotations

import argparse
from pathlib import Path

from anyimagenav.cli._common import SubParsers, difficulties, positive_int, resolution
from anyimagenav.errors import ConfigError

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    """Run ``anyimagenav episodes`` with the parsed ``args``; 0 on success (errors raise, ``main`` prints them)."""
    from anyimagenav.eval.sim_episodes import generate_episode_set

    out = Path(args.out)
    if out.exists() and not args.force:
        raise ConfigError(f"{str(out)!r} already exists; pass --force to overwrite it")
    info = generate_episode_set(
        out,
        task=args.task,
        count=args.count,
        seed=args.seed,
        difficulties=args.difficulty,
        action_space=args.action_space,
        scenes=args.scene or None,
        n_scenes=args.n_scenes,
        resolution=args.resolution,
        max_steps=args.max_steps,
        success_distance_m=args.success_distance,
    )
    print(info)
    return 0


def register(sub: SubParsers[argparse.ArgumentParser]) -> None:
    """Add the command to ``sub``."""
    p = sub.add_parser(
        "episodes",
        help="generate an episode set (task settings included) to a file",
        description="Generate ImageNav or Instance ImageNav episodes on procedural scenes or "
        "mesh files. The file records the task settings (sensor, action space and step sizes, "
        "success distance, step budget), so 'anyimagenav eval' needs nothing else.",
    )
    p.add_argument(
        "--task",
        choices=("imagenav", "instance_imagenav"),
        default="imagenav",
        help="task (default imagenav)",
    )
    p.add_argument(
        "--count", type=positive_int, required=True, metavar="N", help="number of episodes"
    )
    p.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    p.add_argument(
        "--difficulty", type=difficulties, default=("easy", "medium", "hard"), metavar="LIST",
        help="comma list of easy, medium, hard, cycled over the episodes (default all three)",
    )  # fmt: skip
    p.add_argument(
        "--action-space", choices=("discrete", "continuous"), default="discrete",
        help="action space recorded in the task settings (default discrete: 0.25 m, 30 deg)",
    )  # fmt: skip
    p.add_argument(
        "--scene",
        action="append",
        metavar="FILE",
        help="mesh file (.glb/.gltf/.ply/.obj) to use; repeat for several; default procedural scenes",
    )
    p.add_argument(
        "--n-scenes",
        type=positive_int,
        default=None,
        metavar="K",
        help="procedural scenes to spread the episodes over (default: one per 5 episodes)",
    )
    p.add_argument(
        "--resolution",
        type=resolution,
        default=None,
        metavar="WxH",
        help="agent camera resolution (default: the simulator's)",
    )
    p.add_argument(
        "--max-steps",
        type=positive_int,
        default=None,
        help="step budget recorded in the settings (default 500)",
    )
    p.add_argument(
        "--success-distance",
        type=float,
        default=1.0,
        metavar="M",
        help="success radius in metres (default 1.0, the papers' value)",
    )
    p.add_argument("--out", required=True, metavar="FILE", help="output .json or .json.gz")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.set_defaults(func=run)
