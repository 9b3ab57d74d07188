"""The robustness figure: success and last-meter errors per noise level and action space.

Reads run directories of ``benchmarks/bench_generalization.py`` (each with its
``results.jsonl``), one per noise level and action space, and draws SR with its 95 %
bootstrap interval and the median eps_pos / eps_head per level::

    python benchmarks/bench_generalization.py --split test --mode continuous \\
        --config '{"sim": {"noise": "standard"}}' --out gen-test-cont-standard
    python benchmarks/plot_robustness.py --run clean:continuous:gen-test-cont \\
        --run standard:continuous:gen-test-cont-standard --out robustness.png

Needs matplotlib (``pip install 'anyimagenav[plot]'``). Prints one JSON object with
the plotted numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from anyimagenav.eval.bootstrap import ci_summary
from anyimagenav.eval.harness import RESULTS_FILE
from anyimagenav.eval.records import latest_by_id, read_results


def _load(spec: str) -> tuple[str, str, dict[str, Any]]:
    try:
        level, mode, path = spec.split(":", 2)
    except ValueError:
        raise SystemExit(f"--run wants LEVEL:MODE:DIR, got {spec!r}") from None
    recs = list(latest_by_id(read_results(Path(path) / RESULTS_FILE)).values())
    if not recs:
        raise SystemExit(f"{path}: no results")
    return level, mode, ci_summary(recs, n_resamples=2000, seed=0)["all"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", action="append", required=True, help="LEVEL:MODE:DIR")
    ap.add_argument("--out", type=Path, required=True, help="figure file (.png)")
    args = ap.parse_args()
    runs = [_load(s) for s in args.run]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = list(dict.fromkeys(level for level, _, _ in runs))
    modes = list(dict.fromkeys(mode for _, mode, _ in runs))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    width = 0.8 / max(1, len(modes))
    table: dict[str, Any] = {}
    for j, mode in enumerate(modes):
        xs, sr, lo, hi, pos, head = [], [], [], [], [], []
        for i, level in enumerate(levels):
            hit = [e for lv, md, e in runs if lv == level and md == mode]
            if not hit:
                continue
            e = hit[0]
            est, a, b = e["success"]["mean"]
            xs.append(i + (j - (len(modes) - 1) / 2) * width)
            sr.append(est)
            lo.append(est - a)
            hi.append(b - est)
            pos.append(e["eps_pos_m"]["median"][0])
            head.append(e["eps_head_deg"]["median"][0])
            table[f"{level}/{mode}"] = {"n": e["n"], "sr": [est, a, b], "median_pos_m": pos[-1],
                                        "median_head_deg": head[-1]}  # fmt: skip
        axes[0].bar(xs, sr, width, yerr=[lo, hi], capsize=3, label=mode)
        axes[1].bar(xs, pos, width, label=mode)
        axes[2].bar(xs, head, width, label=mode)
    for ax, title in zip(
        axes, ("success rate (95 % CI)", "median eps_pos (m)", "median eps_head (deg)"), strict=True
    ):
        ax.set_xticks(range(len(levels)), levels)
        ax.set_title(title)
        ax.set_xlabel("noise level")
    axes[0].set_ylim(0, 1)
    axes[0].legend(loc="lower left")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(json.dumps(table))


if __name__ == "__main__":
    main()
