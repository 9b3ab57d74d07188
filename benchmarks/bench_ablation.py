"""The paper's ablation table on the generalization suite, with the weight-free backends.

Runs ``benchmarks/bench_generalization.py`` once per ablation preset
(:data:`anyimagenav.agent.presets.ABLATIONS`: single-factor frontier scoring, plain
FMM, the relevance threshold theta, tau, the short memory length, no refinement, and
``gated``, the paper's relevance gate where the default verifies every second step)
on the same episodes, each into ``--out/<preset>/`` (so ``--resume`` continues), and
prints one markdown table: SR, SPL, mean eps_pos / eps_head and geometry calls with
95 % intervals (Wilson's for SR, the bootstrap for the rest), each row's SR difference
to ``full``, and the paper's (Table 3, HM3D val) difference for the same row. Last, one JSON object::

    python benchmarks/bench_ablation.py --split test --scenes 4 --mode continuous \\
        --workers 2 --out ablation-test

The ``clip`` row needs local CLIP weights and is skipped unless ``--presets`` names it.
Like every figure in docs/results.md, report the test split and tune on the dev split.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from anyimagenav.agent.presets import ABLATIONS

HERE = Path(__file__).resolve().parent

PAPER_SR = {
    "full": 0.826,
    "s_only": 0.786,
    "d_only": 0.751,
    "e_only": 0.749,
    "plain_fmm": 0.787,
    "theta_0010": 0.828,
    "theta_0018": 0.764,
    "clip": 0.757,
    "tau_005": 0.815,
    "tau_015": 0.807,
    "short_mem_2": 0.724,
    "short_mem_6": 0.761,
    "no_refinement": 0.772,
}
"""The paper's SR per row (Table 3, HM3D val, Instance ImageNav)."""


BENCH_NEEDS_ARGS = "--split {dev,test} and --out DIR"
"""What ``anyimagenav bench`` (all benchmarks) says instead of running this script."""


def _run(preset: str, args: argparse.Namespace) -> dict[str, Any]:
    cmd = [
        sys.executable,
        str(HERE / "bench_generalization.py"),
        "--split", args.split, "--mode", args.mode, "--workers", str(args.workers),
        "--config", preset, "--out", str(args.out / preset), "--seed", str(args.seed),
    ]  # fmt: skip
    if args.scenes is not None:
        cmd += ["--scenes", str(args.scenes)]
    if (args.out / preset).exists():
        cmd.append("--resume")
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"{preset}: bench_generalization failed:\n{proc.stderr[-2000:]}")
    last = proc.stdout.strip().splitlines()[-1]
    result: dict[str, Any] = json.loads(last)
    return result


def _cell(v: list[float], digits: int) -> str:
    return f"{v[0]:.{digits}f} [{v[1]:.{digits}f}, {v[2]:.{digits}f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", choices=("dev", "test"), required=True)
    ap.add_argument("--mode", choices=("continuous", "discrete"), default="continuous")
    ap.add_argument("--scenes", type=int, default=None, help="only the first N scenes")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--presets", default=None, help="comma list (default: all but clip)")
    args = ap.parse_args()
    names = (
        args.presets.split(",") if args.presets else [p.name for p in ABLATIONS if p.name != "clip"]
    )
    titles = {p.name: p.title for p in ABLATIONS}
    unknown = [n for n in names if n not in titles]
    if unknown:
        ap.error(f"unknown presets {unknown}; choose from {sorted(titles)}")
    if "full" not in names:
        names.insert(0, "full")
    args.out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[str, Any]] = {}
    for name in names:
        rows[name] = _run(name, args)["summary"]["all"]
        print(f"{name}: SR {rows[name]['success_mean'][0]:.3f}", file=sys.stderr, flush=True)
    full_sr = rows["full"]["success_mean"][0]
    print(
        "| row | n | SR | SPL | eps_pos mean (m) | eps_head mean (deg) | geometry calls "
        "| SR - full | paper: SR - full |"
    )
    print("|---|---:|---|---|---|---|---|---:|---:|")
    for name, e in rows.items():
        paper = (
            f"{PAPER_SR[name] - PAPER_SR['full']:+.3f}"
            if name in PAPER_SR and name != "full"
            else "-"
        )
        delta = "-" if name == "full" else f"{e['success_mean'][0] - full_sr:+.3f}"
        title = titles[name].replace("|", "")  # a pipe would split the markdown cell
        print(
            f"| {title} (`{name}`) | {e['n']} | {_cell(e['success_mean'], 2)} "
            f"| {_cell(e['spl_mean'], 2)} | {_cell(e['eps_pos_m_mean'], 2)} "
            f"| {_cell(e['eps_head_deg_mean'], 1)} | {e['geometry_calls_mean'][0]:.1f} "
            f"| {delta} | {paper} |"
        )
    print(json.dumps({"split": args.split, "mode": args.mode, "scenes": args.scenes,
                      "rows": rows}))  # fmt: skip


if __name__ == "__main__":
    main()
