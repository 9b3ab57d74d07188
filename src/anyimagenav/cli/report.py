"""``anyimagenav report``: the paper's tables and the error picture from results files.

The tables and the error distributions are data from :mod:`anyimagenav.eval.report`;
the picture is drawn here, with :func:`anyimagenav.viz.plots.error_cdf_image`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from anyimagenav.cli._common import SubParsers

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    """Run ``anyimagenav report`` with the parsed ``args``; 0 on success (errors raise, ``main`` prints them)."""
    from anyimagenav.eval.harness import write_json_atomic
    from anyimagenav.eval.report import (
        build_report,
        error_distributions,
        load_runs,
        report_markdown,
    )
    from anyimagenav.viz.canvas import save_png
    from anyimagenav.viz.plots import error_cdf_image

    runs = load_runs(args.results)
    report = build_report(runs)
    md = report_markdown(report)
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.md").write_text(md + "\n", encoding="utf-8")
        write_json_atomic(out / "report.json", report)
        save_png(out / "errors.png", error_cdf_image(error_distributions(runs)))
    print(md)
    if out is not None:
        print(f"Wrote {out / 'report.md'}, {out / 'report.json'} and {out / 'errors.png'}.")
    return 0


def register(sub: SubParsers[argparse.ArgumentParser]) -> None:
    """Add the command to ``sub``."""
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
    p.set_defaults(func=run)
