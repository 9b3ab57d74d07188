"""The ``anyimagenav`` command: demo, episodes, eval, report, ablate, bench.

Run ``anyimagenav COMMAND --help`` for each command's options. Every error a
user can cause (a malformed file, an unknown preset, an unreachable cluster, an
output directory in the way) ends the command with one line on stderr and exit
status 1; nothing already written is lost.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from anyimagenav.errors import AnyImageNavError, ConfigError

__all__ = ["build_parser", "main"]

_PROG = "anyimagenav"


# --- helpers -------------------------------------------------------------------------


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or exc.__class__.__name__


def _difficulties(text: str) -> tuple[str, ...]:
    vals = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in vals if v not in ("easy", "medium", "hard")]
    if bad or not vals:
        raise argparse.ArgumentTypeError(
            f"difficulties must be a comma list of easy, medium, hard; got {text!r}"
        )
    return vals


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT, e.g. 128x128; got {text!r}"
        ) from exc
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"resolution must be at least 16x16, got {text!r}")
    return w, h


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


def _add_run_options(p: argparse.ArgumentParser) -> None:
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
        type=_positive_int,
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
        help="continue the run in --out: skip episodes already finished (status ok), "
        "retry errors; the settings must match the original run",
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
        "--limit", type=_positive_int, default=None, metavar="N", help="only the first N episodes"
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


# --- commands --------------------------------------------------------------------------


def _cmd_demo(args: argparse.Namespace) -> int:
    from anyimagenav.viz.demo import run_demo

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


def _cmd_navigate(args: argparse.Namespace) -> int:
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


def _cmd_episodes(args: argparse.Namespace) -> int:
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


def _prepare_run(args: argparse.Namespace) -> tuple[list[dict[str, Any]], dict[str, Any], str]:
    from anyimagenav.eval.episode_io import load_episode_file
    from anyimagenav.eval.runner import DEFAULT_RUNNER

    eps = load_episode_file(args.episodes, scene_dir=args.scene_dir)
    records = eps.records[: args.limit] if args.limit else eps.records
    if eps.source_format in ("habitat", "anyimagenav"):
        from anyimagenav.eval.sim_episodes import check_scene_files

        check_scene_files(records)
    runner = args.runner or DEFAULT_RUNNER
    return records, dict(eps.settings), runner


def _cmd_eval(args: argparse.Namespace) -> int:
    from anyimagenav.eval.harness import check_out_dir, evaluate
    from anyimagenav.eval.presets import resolve_config
    from anyimagenav.eval.runner import preflight

    records, settings, runner = _prepare_run(args)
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
    )
    _print_summary(summary, out)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from anyimagenav.eval.harness import write_json_atomic
    from anyimagenav.eval.report import (
        build_report,
        error_distribution_image,
        load_runs,
        report_markdown,
    )
    from anyimagenav.viz.canvas import save_png

    runs = load_runs(args.results)
    report = build_report(runs)
    md = report_markdown(report)
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.md").write_text(md + "\n", encoding="utf-8")
        write_json_atomic(out / "report.json", report)
        save_png(out / "errors.png", error_distribution_image(runs))
    print(md)
    if out is not None:
        print(f"Wrote {out / 'report.md'}, {out / 'report.json'} and {out / 'errors.png'}.")
    return 0


def _cmd_ablate(args: argparse.Namespace) -> int:
    from anyimagenav.eval.ablation import ablation_markdown, run_ablation
    from anyimagenav.eval.presets import ABLATIONS

    if args.list:
        for p in ABLATIONS:
            print(f"{p.name:14s} {p.title}  {json.dumps(p.config)}")
        return 0
    if not args.episodes or not args.out:
        raise ConfigError("ablate needs --episodes FILE and --out DIR (or --list)")
    records, settings, runner = _prepare_run(args)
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
    )
    print(ablation_markdown(table))
    print(f"Wrote {Path(args.out) / 'ablation.md'} and {Path(args.out) / 'ablation.json'}.")
    return 0


def _benchmarks_dir(given: str | None) -> Path:
    candidates = (
        [Path(given)]
        if given
        else [Path.cwd() / "benchmarks", Path(__file__).resolve().parents[2] / "benchmarks"]
    )
    for c in candidates:
        if c.is_dir() and any(c.glob("bench_*.py")):
            return c
    raise ConfigError(
        "no benchmarks found (looked in " + ", ".join(str(c) for c in candidates) + "); "
        "run from a source checkout or pass --dir"
    )


def _cmd_bench(args: argparse.Namespace) -> int:
    bench_dir = _benchmarks_dir(args.dir)
    available = {p.stem.removeprefix("bench_"): p for p in sorted(bench_dir.glob("bench_*.py"))}
    if args.list:
        for name, path in available.items():
            print(f"{name:10s} {path}")
        return 0
    names = args.names or list(available)
    unknown = [n for n in names if n not in available]
    if unknown:
        raise ConfigError(f"unknown benchmark(s) {unknown}; available: {sorted(available)}")
    finals: dict[str, Any] = {}
    status = 0
    for name in names:
        print(f"== {name} ({available[name]})", flush=True)
        proc = subprocess.run(
            [sys.executable, str(available[name]), *args.bench_args],
            stdout=subprocess.PIPE,
            text=True,
            check=False,
        )
        sys.stdout.write(proc.stdout)
        lines = [ln for ln in proc.stdout.strip().splitlines() if ln.strip()]
        if proc.returncode != 0:
            status = 1
            print(f"   {name} failed with exit status {proc.returncode}", file=sys.stderr)
            continue
        try:
            finals[name] = json.loads(lines[-1]) if lines else None
        except json.JSONDecodeError:
            finals[name] = None
    if len(names) > 1:
        print("== final lines")
        for name, final in finals.items():
            print(f"{name}: {json.dumps(final)}")
    return status


# --- parser --------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``anyimagenav`` command (all subcommands)."""
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description="Precise, last-meter image-goal navigation: run the demo, make episode "
        "sets, evaluate them on one machine or a Ray cluster, and build the paper's tables.",
        epilog="Run 'anyimagenav COMMAND --help' for a command's options. "
        "Documentation: docs/evaluation.md.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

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
        type=_resolution,
        default=(256, 256),
        metavar="WxH",
        help="camera resolution (default 256x256, as docs/results.md)",
    )
    p.add_argument("--max-steps", type=_positive_int, default=300, help="step budget (default 300)")
    p.add_argument(
        "--config", default="weightfree", metavar="NAME|FILE",
        help="run configuration: a preset name (default 'weightfree': verify every second "
        "step, as docs/results.md measures) or a JSON file of agent/sim overrides",
    )  # fmt: skip
    p.add_argument("--fps", type=_positive_int, default=8, help="video frame rate (default 8)")
    p.add_argument("--no-video", action="store_true", help="skip the video (faster)")
    p.set_defaults(func=_cmd_demo)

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
        "--resolution", type=_resolution, default=(256, 256), metavar="WxH",
        help="agent camera resolution (default 256x256)",
    )  # fmt: skip
    p.add_argument("--hfov", type=float, default=90.0, help="agent camera field of view (90)")
    p.add_argument(
        "--action-space", choices=("discrete", "continuous"), default="continuous",
        help="continuous (MoveBy, default) or discrete (0.25 m, 30 deg)",
    )  # fmt: skip
    p.add_argument("--max-steps", type=_positive_int, default=300, help="step budget (300)")
    p.add_argument("--config", default="weightfree", metavar="NAME|FILE", help="run preset")
    p.add_argument("--fps", type=_positive_int, default=8, help="video frame rate (default 8)")
    p.add_argument("--no-video", action="store_true", help="skip the video (faster)")
    p.set_defaults(func=_cmd_navigate)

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
        "--count", type=_positive_int, required=True, metavar="N", help="number of episodes"
    )
    p.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    p.add_argument(
        "--difficulty", type=_difficulties, default=("easy", "medium", "hard"), metavar="LIST",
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
        type=_positive_int,
        default=None,
        metavar="K",
        help="procedural scenes to spread the episodes over (default: one per 5 episodes)",
    )
    p.add_argument(
        "--resolution",
        type=_resolution,
        default=None,
        metavar="WxH",
        help="agent camera resolution (default: the simulator's)",
    )
    p.add_argument(
        "--max-steps",
        type=_positive_int,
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
    p.set_defaults(func=_cmd_episodes)

    p = sub.add_parser(
        "eval",
        help="run an episode set; write results.jsonl and summary.json",
        description="Evaluate the agent on an episode set. Writes DIR/results.jsonl (one line "
        "per episode, appended and fsync-ed as each finishes), DIR/summary.json and "
        "DIR/run.json. Per-episode results are identical with every executor and worker count.",
    )
    _add_run_options(p)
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
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser(
        "report",
        help="the paper's tables and an error plot from results files",
        description="Build, for each run: SR, SPL, mean and median eps_pos (m) and eps_head "
        "(deg) over all episodes, per task and per difficulty; the failure-case table (counts "
        "and shares); printed as Markdown, and with --out also report.json and errors.png.",
    )
    p.add_argument(
        "results", nargs="+", metavar="RUN", help="run directories (or their results.jsonl)"
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="write report.md, report.json and errors.png here",
    )
    p.set_defaults(func=_cmd_report)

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
    _add_run_options(p)
    for action in p._actions:
        if action.dest in ("episodes", "out"):
            action.required = False
    p.set_defaults(func=_cmd_ablate)

    p = sub.add_parser(
        "bench",
        help="run the benchmarks under benchmarks/ and print their tables",
        description="Run benchmarks/bench_NAME.py scripts (all by default) and print their "
        "tables and final JSON lines.",
    )
    p.add_argument(
        "names", nargs="*", metavar="NAME", help="benchmarks to run (e.g. eval, sim); default all"
    )
    p.add_argument("--list", action="store_true", help="list the benchmarks found")
    p.add_argument(
        "--dir",
        default=None,
        help="benchmarks directory (default ./benchmarks or the source checkout's)",
    )
    p.add_argument(
        "--bench-args",
        nargs=argparse.REMAINDER,
        default=[],
        help="arguments passed to every benchmark script",
    )
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``anyimagenav`` console command.

    Args:
        argv: Arguments without the program name (default ``sys.argv[1:]``).

    Returns:
        0 on success, 1 on an error (one line on stderr), 2 on a usage error,
        130 when interrupted.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        code: int = args.func(args)
        return code
    except KeyboardInterrupt:
        print(
            f"{_PROG} {args.command}: interrupted; finished results are saved "
            "(rerun with --resume to continue)",
            file=sys.stderr,
        )
        return 130
    except (AnyImageNavError, OSError) as exc:
        print(f"{_PROG} {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
