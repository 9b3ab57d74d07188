"""The ``anyimagenav`` command: demo, navigate, episodes, eval, report, ablate, bench.

One module per command (``cli/demo.py``, ``navigate.py``, ``episodes.py``, ``evaluate.py``,
``report.py``, ``ablate.py``), each with its ``register(sub)`` (the options) and
``run(args)``; this module assembles the parser and runs a command. Run
``anyimagenav COMMAND --help`` for each command's options. Every error a
user can cause (a malformed file, an unknown preset, an unreachable cluster, an
output directory in the way) ends the command with one line on stderr and exit
status 1; nothing already written is lost.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from anyimagenav.cli import ablate, demo, episodes, evaluate, navigate, report
from anyimagenav.cli._common import PROG as _PROG
from anyimagenav.cli._common import one_line as _one_line
from anyimagenav.errors import AnyImageNavError, ConfigError

__all__ = ["build_parser", "main"]


# --- bench ---------------------------------------------------------------------------


def _benchmarks_dir(given: str | None) -> Path:
    """The folder of ``bench_*.py`` scripts: ``--dir``, ``./benchmarks`` or the checkout's.

    The benchmarks are scripts of the source repository, not part of the installed
    package: after a wheel install only ``--dir`` or a checkout in the working
    directory can provide them.
    """
    if given:
        candidates = [Path(given)]
    else:
        candidates = [Path.cwd() / "benchmarks"]
        checkout = Path(__file__).resolve().parents[3]  # src/anyimagenav/cli/__init__.py
        if (checkout / "pyproject.toml").is_file():  # an editable install of a checkout
            candidates.append(checkout / "benchmarks")
    for c in candidates:
        if c.is_dir() and any(c.glob("bench_*.py")):
            return c
    raise ConfigError(
        "anyimagenav bench runs the bench_*.py scripts of a source checkout's benchmarks/ "
        "folder, which an installed wheel does not ship; found none in "
        + ", ".join(str(c) for c in candidates)
        + ". Run it from the root of a clone of the repository, or pass --dir PATH"
    )


_NEEDS_ARGS = re.compile(r"^BENCH_NEEDS_ARGS\s*=\s*[\"'](.+)[\"']\s*$", re.MULTILINE)


def _needs_args(script: Path) -> str | None:
    """The script's ``BENCH_NEEDS_ARGS`` string (the arguments it cannot run without)."""
    try:
        found = _NEEDS_ARGS.search(script.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        return None
    return found.group(1) if found else None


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
        needs = _needs_args(available[name])
        if needs and not args.names and not args.bench_args:
            # Running "all": a benchmark that cannot run without arguments is named,
            # not failed (it says what it needs in a module-level BENCH_NEEDS_ARGS).
            print(
                f"== {name}: skipped, needs {needs} (run: {_PROG} bench {name} --bench-args ...)",
                flush=True,
            )
            continue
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
        description="Precise, last-meter image-goal navigation: run the demo or your own scan "
        "and photo, make episode sets, evaluate them on one machine or a Ray cluster, and build the paper's tables.",
        epilog="Run 'anyimagenav COMMAND --help' for a command's options. "
        "Documentation: docs/evaluation.md.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    for command in (demo, navigate, episodes, evaluate, report, ablate):
        command.register(sub)

    p = sub.add_parser(
        "bench",
        help="run the benchmarks under benchmarks/ and print their tables",
        description="Run benchmarks/bench_NAME.py scripts (all by default) and print their "
        "tables and final JSON lines. The scripts live in the source repository, not in "
        "the installed package: run this from a checkout's root or pass --dir.",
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
