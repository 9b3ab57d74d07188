"""The paper's tables from results files: results per task and difficulty, failures.

``anyimagenav report RUN_DIR ...`` builds, for each run:

- the results table (SR, SPL, mean and median ``eps_pos`` in m and ``eps_head``
  in degrees) over all episodes, per task and per difficulty,
- the failure-case table (the paper's five modes, counts and shares of the failed
  episodes), from the failure label each episode carries (labelled against ground
  truth by the episode runner),

as JSON (:func:`build_report`), Markdown (:func:`report_markdown`) and the error
distributions behind the CDF picture (:func:`error_distributions`). Everything here
is data: the CLI draws the picture (:func:`anyimagenav.viz.plots.error_cdf_image`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from anyimagenav.errors import ConfigError
from anyimagenav.eval.records import FAILURE_LABELS, STATUS_OK, latest_by_id, read_results
from anyimagenav.eval.summary import summarize

__all__ = [
    "FAILURE_TITLES",
    "build_report",
    "error_distributions",
    "load_runs",
    "report_markdown",
]

FAILURE_TITLES: dict[str, str] = {
    "wrong_pose": "Wrong pose estimation",
    "goal_not_found": "Goal not found",
    "stuck": "Agent stuck",
    "premature_acceptance": "Premature acceptance",
    "correct_region_rejected": "Correct region rejected",
    "other": "Other",
}
"""Row titles of the failure table, as the paper words them."""

DIFFICULTY_ORDER = ("easy", "medium", "hard")


def load_runs(paths: Sequence[str | os.PathLike[str]]) -> dict[str, list[dict[str, Any]]]:
    """Read runs given as run directories or ``results.jsonl`` files.

    Returns:
        Run name (the directory name) -> its latest record per episode, in file order.

    Raises:
        ConfigError: A path holds no results file, or two runs share a name.
    """
    runs: dict[str, list[dict[str, Any]]] = {}
    for raw in paths:
        p = Path(raw)
        file = p / "results.jsonl" if p.is_dir() else p
        if not file.is_file():
            raise ConfigError(f"{str(p)!r}: no results.jsonl there (pass a run directory)")
        name = file.parent.name or str(file.parent)
        if name in runs:
            name = str(file.parent)
        if name in runs:
            raise ConfigError(f"results {str(file)!r} given twice")
        runs[name] = list(latest_by_id(read_results(file)).values())
    return runs


def _row(group: str, records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    s = summarize(records)
    return {
        "group": group,
        "n": s["n_episodes"],
        "n_errors": s["n_errors"],
        "sr": s["success_rate"],
        "spl": s["spl"],
        "eps_pos_m_mean": s["eps_pos_m_mean"],
        "eps_pos_m_median": s["eps_pos_m_median"],
        "eps_head_deg_mean": s["eps_head_deg_mean"],
        "eps_head_deg_median": s["eps_head_deg_median"],
        "geometry_calls_mean": s["geometry_calls_mean"],
    }


def _ordered(values: set[str], order: Sequence[str] = ()) -> list[str]:
    first = [v for v in order if v in values]
    return first + sorted(values - set(first))


def build_report(runs: Mapping[str, Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """Tables for each run: results by group, and failure counts and shares.

    Args:
        runs: Run name -> result records (one per episode).

    Returns:
        ``{"runs": {name: {"results": [row, ...], "failures": [row, ...],
        "n_failed": int}}}``; result rows have ``group`` (``"all"``,
        ``"task=imagenav"``, ``"difficulty=easy"``, ...), ``n``, ``n_errors``,
        ``sr``, ``spl``, ``eps_pos_m_mean``/``_median``, ``eps_head_deg_mean``/
        ``_median``, ``geometry_calls_mean``; failure rows have ``failure``,
        ``title``, ``count`` and ``share`` (of the failed episodes; ``null`` if none).
    """
    out: dict[str, Any] = {"runs": {}}
    for name, recs in runs.items():
        rows = [_row("all", recs)]
        tasks = {str(r["task"]) for r in recs if r.get("task")}
        for t in _ordered(tasks):
            rows.append(_row(f"task={t}", [r for r in recs if r.get("task") == t]))
        diffs = {str(r["difficulty"]) for r in recs if r.get("difficulty")}
        for d in _ordered(diffs, DIFFICULTY_ORDER):
            rows.append(_row(f"difficulty={d}", [r for r in recs if r.get("difficulty") == d]))
        if len(tasks) > 1:
            for t in _ordered(tasks):
                for d in _ordered(diffs, DIFFICULTY_ORDER):
                    sub = [r for r in recs if r.get("task") == t and r.get("difficulty") == d]
                    if sub:
                        rows.append(_row(f"task={t},difficulty={d}", sub))
        s = summarize(recs)
        n_failed = int(s["n_failed"])
        failures = [
            {
                "failure": label,
                "title": FAILURE_TITLES[label],
                "count": int(s["failures"][label]),
                "share": (s["failures"][label] / n_failed) if n_failed else None,
            }
            for label in (*FAILURE_LABELS, "other")
            if label != "other" or s["failures"]["other"]
        ]
        out["runs"][name] = {"results": rows, "failures": failures, "n_failed": n_failed}
    return out


def _fmt(v: Any, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def report_markdown(report: Mapping[str, Any]) -> str:
    """Render :func:`build_report`'s output as Markdown tables (one section per run)."""
    lines: list[str] = []
    for name, run in report["runs"].items():
        lines += [f"## {name}", ""]
        lines += [
            "| group | n | errors | SR | SPL | eps_pos mean (m) | eps_pos median (m) "
            "| eps_head mean (deg) | eps_head median (deg) | geometry calls |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in run["results"]:
            lines.append(
                f"| {r['group']} | {r['n']} | {r['n_errors']} | {_fmt(r['sr'], 3)} "
                f"| {_fmt(r['spl'], 3)} | {_fmt(r['eps_pos_m_mean'], 2)} "
                f"| {_fmt(r['eps_pos_m_median'], 2)} | {_fmt(r['eps_head_deg_mean'], 2)} "
                f"| {_fmt(r['eps_head_deg_median'], 2)} | {_fmt(r['geometry_calls_mean'], 1)} |"
            )
        lines += ["", "| failure reason | N_fail | R_fail |", "|---|---:|---:|"]
        for f in run["failures"]:
            share = "-" if f["share"] is None else f"{100 * f['share']:.1f}%"
            lines.append(f"| {f['title']} | {f['count']} | {share} |")
        total = "-" if not run["n_failed"] else "100%"
        lines += [f"| Total | {run['n_failed']} | {total} |", ""]
    return "\n".join(lines)


def error_distributions(
    runs: Mapping[str, Sequence[Mapping[str, Any]]],
) -> dict[str, dict[str, list[float]]]:
    """The final errors of the finished episodes, per series, for the CDF picture.

    With one run the series are ``all`` and one per difficulty (easy, medium, hard
    first); with several runs, one series per run.

    Returns:
        ``{"eps_pos_m": {series: [metres, ...]}, "eps_head_deg": {series: [degrees, ...]}}``,
        in file order within each series.
    """

    def values(recs: Sequence[Mapping[str, Any]], key: str) -> list[float]:
        return [
            float(r["metrics"][key])
            for r in recs
            if r.get("status") == STATUS_OK and r.get("metrics", {}).get(key) is not None
        ]

    series: dict[str, Sequence[Mapping[str, Any]]] = {}
    if len(runs) == 1:
        (recs,) = runs.values()
        series["all"] = recs
        diffs = {str(r["difficulty"]) for r in recs if r.get("difficulty")}
        for d in _ordered(diffs, DIFFICULTY_ORDER):
            series[d] = [r for r in recs if r.get("difficulty") == d]
    else:
        series = dict(runs)
    return {
        key: {name: values(recs, key) for name, recs in series.items()}
        for key in ("eps_pos_m", "eps_head_deg")
    }
