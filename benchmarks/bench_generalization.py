"""The generalization benchmark: one split of the suite, with intervals and the funnel.

Runs the reference agent (the default episode runner,
``anyimagenav.apps.agent_runner:AgentEpisodeRunner``) on one split of the
generalization suite (:mod:`anyimagenav.eval.suites`: 12 procedural scenes per
split with varied textures, furniture density and camera height; ImageNav and
Instance ImageNav, easy / medium / hard) through
:func:`anyimagenav.eval.harness.evaluate` with the process executor, so
``--out`` gets ``results.jsonl``, ``summary.json`` and ``run.json`` and
``--resume`` continues a run. Every episode's ground-truth failure funnel is
stored in its record (``extra["funnel"]``).

Prints SR, SPL, mean and median eps_pos / eps_head and geometry calls per
episode with 95 % intervals over episodes (Wilson's for the success rate, the
percentile bootstrap with 2,000 seeded resamples for the rest),
per task and difficulty, then the funnel per task and, last, one JSON object::

    python benchmarks/bench_generalization.py --split dev --mode continuous \
        --config weightfree --workers 2 --out gen-dev-cont

``dev`` and ``dev2`` to ``dev6`` are development splits; the test split is for
final reporting only: never tune on it. ``--scenes N`` runs the first N scenes of the
split (a documented subset); ``--generate-only`` checks that the split generates and
prints its composition without running it; ``--camera 320x240@69`` runs the same
episodes with another robot camera (ImageNav goal photos follow it; with
``--suite-goal-camera`` they keep the suite's camera). ``--scene-seeds 9200-9223``
instead of ``--split`` runs the same recipe on scenes never used before (labelled
``fresh``; seeds of the named splits are refused): the unbiased check of a change
decided on the development splits, when the test split has been looked at.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any

from anyimagenav.errors import ConfigError
from anyimagenav.eval.bootstrap import ci_summary
from anyimagenav.eval.funnel import FUNNEL_STAGES, aggregate_funnel
from anyimagenav.eval.harness import RESULTS_FILE, evaluate
from anyimagenav.eval.presets import resolve_config
from anyimagenav.eval.records import latest_by_id, read_results
from anyimagenav.eval.suites import SPLITS, SUITE_VERSION, generalization_suite

RESAMPLES = 2000
"""Bootstrap resamples per statistic."""


BENCH_NEEDS_ARGS = "--split {dev,...,dev6,test} or --scene-seeds A-B, and --mode MODE"
"""What ``anyimagenav bench`` (all benchmarks) says instead of running this script."""


def _fmt(ci: list[float], digits: int) -> str:
    est, lo, hi = ci
    if not math.isfinite(est):
        return "-"
    return f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _table(summary: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| group | n | SR | SPL | eps_pos mean (m) | eps_pos median (m) | eps_head mean (deg) "
        "| eps_head median (deg) | geometry calls |",
        "|---|---:|---|---|---|---|---|---|---|",
    ]
    rank = {"easy": 0, "medium": 1, "hard": 2}

    def key(g: str) -> tuple[bool, str, int, int]:
        parts = g.split("/")
        return (g == "all", parts[0], len(parts), rank.get(parts[-1], 3))

    order = sorted(summary, key=key)
    for g in order:
        e = summary[g]
        err = f" ({e['n_errors']} errors)" if e["n_errors"] else ""
        lines.append(
            f"| {g}{err} | {e['n']} | {_fmt(e['success']['mean'], 2)} | {_fmt(e['spl']['mean'], 2)} "
            f"| {_fmt(e['eps_pos_m']['mean'], 2)} | {_fmt(e['eps_pos_m']['median'], 3)} "
            f"| {_fmt(e['eps_head_deg']['mean'], 1)} | {_fmt(e['eps_head_deg']['median'], 2)} "
            f"| {_fmt(e['geometry_calls']['mean'], 1)} |"
        )
    return lines


def _funnel_table(funnel: dict[str, dict[str, Any]]) -> list[str]:
    head = " | ".join(s.replace("_", " ") for s in FUNNEL_STAGES)
    lines = [
        f"| group | episodes | failed | {head} | wrong pose accepted | stopped on a wrong pose, by check |",
        "|---|---:|---:|" + "---:|" * len(FUNNEL_STAGES) + "---:|---|",
    ]
    for g in sorted(funnel, key=lambda k: (k == "all", k)):
        f = funnel[g]
        stages = " | ".join(str(f["stages"][s]) for s in FUNNEL_STAGES)
        by = ", ".join(f"{k} {v}" for k, v in sorted(f["stopped_wrong_by"].items())) or "-"
        lines.append(
            f"| {g} | {f['n']} | {f['n_failed']} | {stages} | {f['wrong_accepted']} | {by} |"
        )
    for g in sorted(funnel, key=lambda k: (k == "all", k)):
        why = funnel[g]["rejected_because"]
        if why:
            top = "; ".join(f"{k}: {v}" for k, v in sorted(why.items(), key=lambda kv: -kv[1]))
            lines.append(f"verified but rejected ({g}), episodes per on-goal rejection note: {top}")
    return lines


def _camera(text: str) -> tuple[int, int, float]:
    """``"320x240@69"`` -> (320, 240, 69.0)."""
    try:
        size, hfov = text.split("@")
        width, height = size.lower().split("x")
        return int(width), int(height), float(hfov)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--camera must look like 320x240@69 (width x height @ hfov_deg), got {text!r}"
        ) from None


def _seeds(text: str) -> tuple[int, ...]:
    """``"9200-9223"`` (inclusive) or ``"9200,9207"`` -> scene seeds."""
    try:
        if "-" in text:
            a, b = (int(v) for v in text.split("-"))
            if b < a:
                raise ValueError
            return tuple(range(a, b + 1))
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--scene-seeds must look like 9200-9223 or 9200,9207, got {text!r}"
        ) from None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", choices=sorted(SPLITS), default=None)
    ap.add_argument(
        "--scene-seeds",
        type=_seeds,
        default=None,
        metavar="A-B",
        help="scenes never used before instead of a split, e.g. 9200-9223 (inclusive) or "
        "9200,9207: the suite's recipe on fresh seeds, labelled 'fresh'",
    )
    ap.add_argument("--mode", choices=("continuous", "discrete"), required=True)
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument(
        "--config", default=None, help="preset name or JSON (default: the library defaults)"
    )
    ap.add_argument("--out", type=Path, help="run directory (results.jsonl, summary.json)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out")
    ap.add_argument("--scenes", type=int, default=None, help="only the first N scenes")
    ap.add_argument("--seed", type=int, default=0, help="base seed of the run (default 0)")
    ap.add_argument("--episode-timeout", type=float, default=None, help="seconds per episode")
    ap.add_argument(
        "--generate-only", action="store_true", help="generate the split, print it, run nothing"
    )
    ap.add_argument(
        "--camera",
        type=_camera,
        default=None,
        metavar="WxH@HFOV",
        help="the robot's RGB-D camera, e.g. 320x240@69 (default: the suite's 256x256@90; "
        "ImageNav goal photos follow it, Instance ImageNav photos keep their cameras)",
    )
    ap.add_argument(
        "--suite-goal-camera",
        action="store_true",
        help="with --camera: ImageNav goal photos keep the suite's 256x256@90 camera "
        "(a goal photo from another camera than the robot's)",
    )
    ap.add_argument(
        "--goal-appearance",
        action="store_true",
        help="goal photos through another camera's colour pipeline: exposure, white "
        "balance, tone curve and JPEG drawn per episode (the episodes are the same)",
    )
    ap.add_argument(
        "--person-photos",
        action="store_true",
        help="ImageNav goal photos taken by a person where the goal is: a 640x480 phone "
        "camera (hfov 60-75 deg) at eye height 1.4-1.7 m, a little pitched and rolled",
    )
    args = ap.parse_args()
    if (args.split is None) == (args.scene_seeds is None):
        ap.error("give one of --split and --scene-seeds")
    if args.scene_seeds is not None:
        args.split = "fresh"
    t0 = time.perf_counter()
    try:
        eset = generalization_suite(
            args.split,
            scene_seeds=args.scene_seeds,
            scenes=args.scenes,
            agent_camera=args.camera,
            imagenav_goal_follows=not args.suite_goal_camera,
            goal_appearance=args.goal_appearance,
            person_photos=args.person_photos,
        )
    except ConfigError as exc:
        ap.error(str(exc))
    comp = Counter((r["task"], r["difficulty"]) for r in eset.records)
    n_scenes = len({r["scene_id"] for r in eset.records})
    mix = ", ".join(f"{t} {d} {n}" for (t, d), n in sorted(comp.items()))
    print(
        f"generalization suite v{SUITE_VERSION}, {args.split} split: {len(eset.records)} episodes "
        f"on {n_scenes} scenes ({mix}); generated in {time.perf_counter() - t0:.1f} s"
    )
    if args.generate_only:
        ids = [r["episode_id"] for r in eset.records]
        print(json.dumps({"split": args.split, "episodes": len(ids), "scenes": n_scenes,
                          "unique_ids": len(set(ids)) == len(ids)}))  # fmt: skip
        return
    if args.out is None:
        ap.error("--out is required unless --generate-only")
    config = resolve_config(args.config)
    config["task"] = {**eset.settings, **dict(config.get("task") or {}), "action_space": args.mode}
    config["funnel"] = dict(config.get("funnel") or {})
    os.environ.setdefault("ANYIMAGENAV_SIM_THREADS", "1")
    t1 = time.perf_counter()
    evaluate(
        eset.records, args.out, config=config, base_seed=args.seed, executor="process",
        workers=args.workers, resume=args.resume, episode_timeout_s=args.episode_timeout,
    )  # fmt: skip
    wall = time.perf_counter() - t1
    latest = latest_by_id(read_results(args.out / RESULTS_FILE))
    recs = [latest[r["episode_id"]] for r in eset.records if r["episode_id"] in latest]
    summary = ci_summary(recs, by=("task", "difficulty"), n_resamples=RESAMPLES, seed=0)
    funnel = aggregate_funnel(recs, by="task")
    funnel.update(aggregate_funnel(recs))
    print(
        f"\n{args.mode} actions, config {args.config or 'default'}, {len(recs)} episodes, "
        f"{wall:.0f} s wall with {args.workers} workers; 95 % intervals over episodes "
        f"({RESAMPLES} resamples)"
    )
    print("\n".join(_table(summary)))
    print("\nfailure funnel (ground truth; a failed episode counts at the first stage it missed)")
    print("\n".join(_funnel_table(funnel)))
    out = {
        "split": args.split,
        "scene_seeds": list(args.scene_seeds) if args.scene_seeds else None,
        "mode": args.mode,
        "camera": list(args.camera) if args.camera else None,
        "suite_goal_camera": args.suite_goal_camera,
        "goal_appearance": args.goal_appearance,
        "person_photos": args.person_photos,
        "config": args.config,
        "suite_version": SUITE_VERSION,
        "n_episodes": len(recs),
        "wall_s": round(wall, 1),
        "summary": {
            g: {
                "n": e["n"],
                "n_errors": e["n_errors"],
                **{
                    f"{m}_{s}": [round(v, 4) for v in e[m][s]]
                    for m in ("success", "spl", "eps_pos_m", "eps_head_deg", "geometry_calls")
                    for s in ("mean", "median")
                    if not (m in ("success", "spl") and s == "median")
                },
            }
            for g, e in summary.items()
        },
        "funnel": funnel,
    }
    print(json.dumps(out, allow_nan=True))


if __name__ == "__main__":
    main()
