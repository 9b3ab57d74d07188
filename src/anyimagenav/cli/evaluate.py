"""``anyimagenav eval``: run an episode set; results.jsonl and summary.json."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from anyimagenav.cli._common import SubParsers, add_run_options, prepare_run

__all__ = ["register"]


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    def f(v: Any, d: int) -> str:
        return "-" if v is None else f"{v:.{d}f}"

    fails = ", ".join(f"{k} {v}" for k, v in summary["failures"].items() if v)
    print(
        f"{summary['n_episodes']} episodes ({summary['n_errors']} errors): "
        f"SR {f(summary['success_rate'], 3)}, SPL {f(summary['spl'], 3)}, "
        f"eps_pos mean/median {f(summary['eps_pos_m_mean'], 3)}/"
        f"{f(summary['eps_pos_m_median'], 3)} m, eps_head mean/median "
        f"{f(summary['eps_head_deg_mean'], 2)}/{f(summary['eps_head_deg_median'], 2)} deg, "
        f"{f(summary['geometry_calls_mean'], 1)} geometry calls per episode"
        + (f"; failures: {fails}" if fails else "")
        + f". Results in {out / 'results.jsonl'}, summary in {out / 'summary.json'}."
    )


def run(args: argparse.Namespace) -> int:
    """Run ``anyimagenav eval`` with the parsed ``args``; 0 on success (errors raise, ``main`` prints them)."""
    from anyimagenav.eval.harness import check_out_dir, evaluate
    from anyimagenav.eval.presets import resolve_config
    from anyimagenav.eval.runner import preflight

    records, settings, runner = prepare_run(args)
    config = resolve_config(args.config)
    if settings:
        config["task"] = settings
    if args.rerun:
        config["rerun"] = {"dir": str(Path(args.out) / "rerun")}
    out = check_out_dir(args.out, resume=args.resume)
    preflight(runner, config)
    summary = evaluate(
        records,
        out,
        config=config,
        base_seed=args.seed,
        executor=args.executor,
        workers=args.workers,
        ray_address=args.ray_address,
        resume=args.resume,
        runner=runner,
        progress=not args.no_progress,
        episode_timeout_s=args.episode_timeout,
        retry_crashed=args.retry_crashed,
    )
    _print_summary(summary, out)
    return 0


def register(sub: SubParsers[argparse.ArgumentParser]) -> None:
    """Add the command to ``sub``."""
    p = sub.add_parser(
        "eval",
        help="run an episode set; write results.jsonl and summary.json",
        description="Evaluate the agent on an episode set. Writes DIR/results.jsonl (one line "
        "per episode, appended and fsync-ed as each finishes), DIR/summary.json and "
        "DIR/run.json. Per-episode results are identical with every executor and worker count.",
    )
    add_run_options(p)
    p.add_argument(
        "--config", default=None, metavar="PRESET|FILE",
        help="a preset name (default, continuous, weightfree, or an ablation row: see 'anyimagenav ablate "
        "--list') or a JSON file {\"agent\": {...AgentConfig overrides}, \"sim\": {...}}",
    )  # fmt: skip
    p.add_argument(
        "--rerun",
        action="store_true",
        help="log frames, maps and poses to DIR/rerun/*.rrd (needs the viz extra)",
    )
    p.set_defaults(func=run)
