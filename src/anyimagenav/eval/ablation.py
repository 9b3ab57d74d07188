"""Run the paper's ablation rows on the same episodes and build one table.

Each preset of :data:`~anyimagenav.eval.presets.ABLATIONS` runs into
``out_dir/<preset>/`` (a normal eval run: resumable, same per-episode seeds), and
the rows go to ``out_dir/ablation.json`` and ``out_dir/ablation.md``. A preset
whose configuration cannot be built here (CLIP without local weights, a missing
package) is listed as skipped with the reason instead of failing the whole table.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from anyimagenav.errors import AnyImageNavError, ConfigError, format_choices
from anyimagenav.eval.executors import make_executor
from anyimagenav.eval.harness import check_out_dir, evaluate, write_json_atomic
from anyimagenav.eval.presets import ABLATIONS, Preset
from anyimagenav.eval.runner import DEFAULT_RUNNER, preflight
from anyimagenav.overrides import merge_overrides

__all__ = ["ablation_markdown", "run_ablation"]


def _select(names: Sequence[str] | None) -> list[Preset]:
    by_name = {p.name: p for p in ABLATIONS}
    if names is None:
        return list(ABLATIONS)
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise ConfigError(
            f"unknown ablation preset(s) {unknown}; choose from {format_choices(list(by_name))}"
        )
    if not names:
        raise ConfigError("no ablation presets selected")
    wanted = set(names)
    return [p for p in ABLATIONS if p.name in wanted]  # the paper's order


def run_ablation(
    episodes: Sequence[Mapping[str, Any]],
    out_dir: str | os.PathLike[str],
    *,
    presets: Sequence[str] | None = None,
    settings: Mapping[str, Any] | None = None,
    base_seed: int = 0,
    executor: str = "serial",
    workers: int = 1,
    ray_address: str | None = None,
    resume: bool = False,
    runner: str = DEFAULT_RUNNER,
    progress: bool | TextIO = True,
    clip_weights: str | None = None,
    episode_timeout_s: float | None = None,
    retry_crashed: bool = False,
) -> dict[str, Any]:
    """Run each selected preset on ``episodes``; return and write the table.

    Args:
        episodes: Episode records (the same for every row).
        out_dir: Output directory; one sub-directory per preset.
        presets: Preset names (default: all, in the paper's order).
        settings: Task settings from the episode file (``config["task"]``).
        base_seed: Base seed for per-episode seeds (the same for every row).
        executor: ``"serial"``, ``"process"`` or ``"ray"`` (one executor serves all rows).
        workers: Worker count.
        ray_address: Ray cluster address.
        resume: Continue an interrupted ablation in ``out_dir``.
        runner: Episode runner's dotted path.
        progress: As :func:`~anyimagenav.eval.harness.evaluate`.
        clip_weights: Local CLIP weights directory for the ``clip`` row (without it
            the row is skipped: nothing is downloaded).
        episode_timeout_s: Per-episode wall-clock limit (see
            :func:`~anyimagenav.eval.harness.evaluate`).
        retry_crashed: With ``resume``, rerun episodes that timed out or killed their
            worker.

    Returns:
        ``{"rows": [{"name", "title", "group", "status", "reason", <summary keys>}, ...]}``.

    Raises:
        ConfigError: Unknown preset names or an output directory in the way.
    """
    chosen = _select(presets)
    out = check_out_dir(out_dir, resume=resume)
    base_task = dict(settings or {})
    rows: list[dict[str, Any]] = []
    runnable: list[tuple[Preset, dict[str, Any]]] = []
    for p in chosen:
        cfg: dict[str, Any] = dict(p.config)
        if p.name == "clip" and clip_weights:
            cfg = merge_overrides(
                cfg, {"agent": {"backends": {"feature_options": {"weights_path": clip_weights}}}}
            )
        if base_task:
            cfg["task"] = base_task
        try:
            preflight(runner, cfg)
        except AnyImageNavError as exc:
            reason = " ".join(str(exc).split())
            if p.name == "clip" and not clip_weights:
                reason += " (pass --clip-weights DIR)"
            rows.append({"name": p.name, "title": p.title, "group": p.group,
                         "status": "skipped", "reason": reason})  # fmt: skip
            continue
        runnable.append((p, cfg))
        rows.append({"name": p.name, "title": p.title, "group": p.group, "status": "pending"})
    out.mkdir(parents=True, exist_ok=True)
    ex = make_executor(executor, workers, ray_address, episode_timeout_s)
    try:
        for p, cfg in runnable:
            sub = out / p.name
            summary = evaluate(
                episodes, sub, config=cfg, base_seed=base_seed, executor=ex,
                resume=resume and sub.exists(), runner=runner, progress=progress,
                retry_crashed=retry_crashed,
            )  # fmt: skip
            row = next(r for r in rows if r["name"] == p.name)
            row.update({"status": "ok", "reason": None, **summary})
            write_json_atomic(out / "ablation.json", {"rows": rows})
    finally:
        ex.close()
    table = {"rows": rows}
    write_json_atomic(out / "ablation.json", table)
    (Path(out) / "ablation.md").write_text(ablation_markdown(table) + "\n", encoding="utf-8")
    return table


def _f(v: Any, d: int) -> str:
    return "-" if v is None else f"{v:.{d}f}"


def ablation_markdown(table: Mapping[str, Any]) -> str:
    """The ablation table as Markdown, grouped as in the paper."""
    lines = [
        "| configuration | SR | SPL | eps_pos mean (m) | eps_pos median (m) "
        "| eps_head mean (deg) | eps_head median (deg) | geometry calls | n | errors |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    group = None
    for r in table["rows"]:
        if r.get("group") and r["group"] != group:
            group = r["group"]
            lines.append(f"| *{group}* | | | | | | | | | |")
        title = r["title"] if not r.get("group") else f"&nbsp;&nbsp;{r['title']}"
        if r.get("status") != "ok":
            lines.append(
                f"| {title} | {r.get('status')}: {r.get('reason') or ''} | | | | | | | | |"
            )
            continue
        lines.append(
            f"| {title} | {_f(r['success_rate'], 3)} | {_f(r['spl'], 3)} "
            f"| {_f(r['eps_pos_m_mean'], 2)} | {_f(r['eps_pos_m_median'], 2)} "
            f"| {_f(r['eps_head_deg_mean'], 2)} | {_f(r['eps_head_deg_median'], 2)} "
            f"| {_f(r['geometry_calls_mean'], 1)} | {r['n_episodes']} | {r['n_errors']} |"
        )
    return "\n".join(lines)
