"""What the ``anyimagenav`` commands share: argument types, run options, one-line errors."""

from __future__ import annotations

import argparse
import os
from typing import Any

__all__ = [
    "PROG",
    "SubParsers",
    "add_run_options",
    "difficulties",
    "one_line",
    "positive_int",
    "prepare_run",
    "resolution",
]

PROG = "anyimagenav"

SubParsers = argparse._SubParsersAction  # the type of ``parser.add_subparsers()``


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or exc.__class__.__name__


def difficulties(text: str) -> tuple[str, ...]:
    vals = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in vals if v not in ("easy", "medium", "hard")]
    if bad or not vals:
        raise argparse.ArgumentTypeError(
            f"difficulties must be a comma list of easy, medium, hard; got {text!r}"
        )
    return vals


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT, e.g. 128x128; got {text!r}"
        ) from exc
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"resolution must be at least 16x16, got {text!r}")
    return w, h


def add_run_options(p: argparse.ArgumentParser) -> None:
    """Options shared by ``eval`` and ``ablate``."""
    p.add_argument(
        "--episodes",
        required=True,
        metavar="FILE",
        help="episode set from 'anyimagenav episodes', a habitat-lab episode file "
        "(.json/.json.gz: PointNav-v1/ImageNav, Mezghani's bare list, InstanceImageNav-v1), "
        "or a list of records for a custom --runner",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output directory (must not exist unless --resume)",
    )
    p.add_argument(
        "--executor",
        choices=("serial", "process", "ray"),
        default="serial",
        help="serial: in this process (default); process: a pool of spawned worker "
        "processes; ray: Ray actors (local cluster unless --ray-address/RAY_ADDRESS)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="worker processes or Ray actors (default: the CPU count; ignored by serial)",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="an existing Ray cluster (host:port, ray://host:port or auto); default "
        "$RAY_ADDRESS, else a local cluster of --workers CPUs with the dashboard off",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out: skip episodes already finished (status ok) and "
        "those that timed out or killed their worker, retry episodes that raised; the "
        "settings must match the original run",
    )
    p.add_argument(
        "--retry-crashed",
        action="store_true",
        help="with --resume, also rerun episodes that timed out or whose worker died",
    )
    p.add_argument(
        "--episode-timeout",
        type=float,
        default=None,
        metavar="S",
        help="per-episode wall-clock limit in seconds: an episode past it is recorded as "
        "an error and the run goes on (serial and process executors; the process "
        "executor also stops hangs inside C code)",
    )
    p.add_argument(
        "--scene-dir",
        default=None,
        metavar="DIR",
        help="where habitat-lab scene_ids (e.g. gibson/Cantwell.glb) are found as local "
        "mesh files, to run published episode files in the built-in simulator",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="base seed; per-episode seeds are hash(seed, episode_id)",
    )
    p.add_argument(
        "--limit", type=positive_int, default=None, metavar="N", help="only the first N episodes"
    )
    p.add_argument(
        "--runner",
        default=None,
        metavar="MODULE:NAME",
        help="episode runner to call per episode (advanced; default: the reference agent in "
        "the built-in simulator). 'anyimagenav.eval.synthetic:SyntheticRunner' plays no "
        "episode and is for checking a setup",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="do not draw the progress bar on stderr"
    )


def prepare_run(args: argparse.Namespace) -> tuple[list[dict[str, Any]], dict[str, Any], str]:
    from anyimagenav.eval.episode_io import load_episode_file
    from anyimagenav.eval.runner import DEFAULT_RUNNER

    eps = load_episode_file(args.episodes, scene_dir=args.scene_dir)
    records = eps.records[: args.limit] if args.limit else eps.records
    if eps.source_format in ("habitat", "anyimagenav"):
        from anyimagenav.eval.sim_episodes import check_scene_files

        check_scene_files(records)
    runner = args.runner or DEFAULT_RUNNER
    return records, dict(eps.settings), runner
