"""``anyimagenav ablate``: the paper's ablation rows on the same episodes, one table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from anyimagenav.cli._common import SubParsers, add_run_options, prepare_run
from anyimagenav.errors import ConfigError

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    """Run ``anyimagenav ablate`` with the parsed ``args``; 0 on success (errors raise, ``main`` prints them)."""
    from anyimagenav.eval.ablation import ablation_markdown, run_ablation
    from anyimagenav.eval.presets import ABLATIONS

    if args.list:
        for p in ABLATIONS:
            print(f"{p.name:14s} {p.title}  {json.dumps(p.config)}")
        return 0
    if not args.episodes or not args.out:
        raise ConfigError("ablate needs --episodes FILE and --out DIR (or --list)")
    records, settings, runner = prepare_run(args)
    names = (
        None if args.presets == "all" else [n.strip() for n in args.presets.split(",") if n.strip()]
    )
    table = run_ablation(
        records,
        args.out,
        presets=names,
        settings=settings,
        base_seed=args.seed,
        executor=args.executor,
        workers=args.workers,
        ray_address=args.ray_address,
        resume=args.resume,
        runner=runner,
        progress=not args.no_progress,
        clip_weights=args.clip_weights,
        episode_timeout_s=args.episode_timeout,
        retry_crashed=args.retry_crashed,
    )
    print(ablation_markdown(table))
    print(f"Wrote {Path(args.out) / 'ablation.md'} and {Path(args.out) / 'ablation.json'}.")
    return 0


def register(sub: SubParsers[argparse.ArgumentParser]) -> None:
    """Add the command to ``sub``."""
    p = sub.add_parser(
        "ablate",
        help="run the paper's ablation rows on the same episodes; one table",
        description="Run each ablation preset (S/D/E-only scoring, plain FMM, theta, CLIP, tau, "
        "short memory, no refinement) on the same episodes into DIR/<preset>/ and write "
        "DIR/ablation.md and DIR/ablation.json. Presets whose backend cannot be built here "
        "(e.g. CLIP without local weights) are listed as skipped, with the reason.",
    )
    p.add_argument(
        "--list", action="store_true", help="list the presets and their config overrides"
    )
    p.add_argument(
        "--presets", default="all", metavar="LIST",
        help="comma list of preset names, or 'all' (default)",
    )  # fmt: skip
    p.add_argument(
        "--clip-weights",
        default=None,
        metavar="DIR",
        help="local CLIP weights (a save_pretrained directory) for the 'clip' row; "
        "without it that row is skipped (nothing is downloaded)",
    )
    add_run_options(p)
    for action in p._actions:
        if action.dest in ("episodes", "out"):
            action.required = False
    p.set_defaults(func=run)
