"""Run an episode set to disk: ``results.jsonl``, ``summary.json`` and ``run.json``.

:func:`evaluate` is what ``anyimagenav eval`` calls. It refuses to overwrite an
existing run unless asked to resume it, writes every finished episode at once
(crash-safe), skips episodes that already finished when resuming, and checks that
a resumed run uses the same runner, seed, config and episode set, so one results
file never mixes two setups.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from anyimagenav.errors import ConfigError
from anyimagenav.eval.executors import Executor, make_executor
from anyimagenav.eval.progress import ProgressBar
from anyimagenav.eval.records import (
    RETRIED_ON_RESUME,
    STATUS_OK,
    ResultsWriter,
    latest_by_id,
    read_results,
)
from anyimagenav.eval.runner import DEFAULT_RUNNER, EpisodeTask
from anyimagenav.eval.seeds import episode_seed
from anyimagenav.eval.summary import summarize

__all__ = [
    "RESULTS_FILE",
    "RUN_FILE",
    "SUMMARY_FILE",
    "check_out_dir",
    "evaluate",
    "write_json_atomic",
]

RESULTS_FILE = "results.jsonl"
SUMMARY_FILE = "summary.json"
RUN_FILE = "run.json"
RUN_FORMAT = "anyimagenav-eval-run/1"


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` as indented JSON through a temporary file and ``os.replace``,
    so a reader never sees half a file and a crash never destroys the old one."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, sort_keys=False, allow_nan=False)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, p)


def check_out_dir(out_dir: str | os.PathLike[str], *, resume: bool) -> Path:
    """Refuse to write into a non-empty directory unless resuming.

    Raises:
        ConfigError: ``out_dir`` is a file, or non-empty without ``resume``, or
            ``resume`` and it holds no run to resume.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists and is not a directory")
    non_empty = out.is_dir() and any(out.iterdir())
    if non_empty and not resume:
        raise ConfigError(
            f"output directory {str(out)!r} already exists; pass --resume to continue that "
            "run, or choose another --out"
        )
    if resume and non_empty and not (out / RUN_FILE).is_file():
        raise ConfigError(f"--resume: {str(out)!r} holds no {RUN_FILE}; it is not an eval run")
    return out


def _json_clean(name: str, value: Any) -> Any:
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name} must be JSON-serialisable without NaN ({exc})") from exc


def _ids_digest(ids: Sequence[str]) -> str:
    return hashlib.sha256("\n".join(ids).encode()).hexdigest()


def _check_resume(saved: Mapping[str, Any], current: Mapping[str, Any]) -> None:
    what = {
        "runner": "runner",
        "base_seed": "base_seed (--seed)",
        "config": "config",
        "episodes_sha256": "episode set (its ids; same file and --limit?)",
    }
    for key, name in what.items():
        if saved.get(key) != current.get(key):
            raise ConfigError(
                f"--resume: this run's {name} differs from the one recorded in {RUN_FILE}; "
                "resume with the same settings or choose another --out"
            )


def evaluate(
    episodes: Sequence[Mapping[str, Any]],
    out_dir: str | os.PathLike[str],
    *,
    config: Mapping[str, Any] | None = None,
    base_seed: int = 0,
    executor: str | Executor = "serial",
    workers: int = 1,
    ray_address: str | None = None,
    resume: bool = False,
    runner: str = DEFAULT_RUNNER,
    progress: bool | TextIO = True,
    episode_timeout_s: float | None = None,
    retry_crashed: bool = False,
) -> dict[str, Any]:
    """Run ``episodes`` and write the run to ``out_dir``.

    Args:
        episodes: Episode records (JSON-able dicts with a unique ``episode_id``),
            in the order of the set.
        out_dir: Output directory; must not exist or be empty unless ``resume``.
        config: The run's JSON-able configuration passed to every episode.
        base_seed: Per-episode seeds are ``episode_seed(base_seed, episode_id)``.
        executor: ``"serial"``, ``"process"``, ``"ray"`` or an :class:`Executor`
            instance (not closed here).
        workers: Worker count for a named executor.
        ray_address: Ray cluster address for ``executor="ray"``.
        resume: Continue the run in ``out_dir``: episodes whose last record has
            ``status="ok"`` are skipped, and so are episodes that timed out or killed
            their worker (unless ``retry_crashed``); episodes that raised are retried.
        runner: Dotted path of the episode runner.
        progress: ``True`` draws a progress bar on stderr, a stream draws there,
            ``False`` draws nothing.
        episode_timeout_s: Per-episode wall-clock limit for a named executor; an
            episode past it is recorded as an error (``error_kind="timeout"``) and the
            run goes on. None: no limit.
        retry_crashed: With ``resume``, also run again the episodes that timed out or
            whose worker died.

    Returns:
        The summary (also written to ``out_dir/summary.json``); see
        :mod:`anyimagenav.eval.summary`.

    Raises:
        ConfigError: Duplicate or missing episode ids, a non-JSON config, an output
            directory in the way, or a resume with different settings.
        EvalError: The executor could not start or lost a worker; finished results
            stay on disk.
    """
    records = [dict(e) for e in episodes]
    ids: list[str] = []
    for i, rec in enumerate(records):
        if "episode_id" not in rec:
            raise ConfigError(f"episodes[{i}] has no 'episode_id'")
        ids.append(str(rec["episode_id"]))
    if len(set(ids)) != len(ids):
        dup = next(x for x in ids if ids.count(x) > 1)
        raise ConfigError(f"episode ids must be unique; {dup!r} appears more than once")
    cfg = _json_clean("config", dict(config or {}))
    clean_eps = _json_clean("episodes", records)

    out = check_out_dir(out_dir, resume=resume)
    run_info = {
        "format": RUN_FORMAT,
        "runner": runner,
        "base_seed": int(base_seed),
        "config": cfg,
        "n_episodes": len(ids),
        "episodes_sha256": _ids_digest(ids),
    }
    results_path = out / RESULTS_FILE
    done: set[str] = set()
    if resume and (out / RUN_FILE).is_file():
        saved = json.loads((out / RUN_FILE).read_text(encoding="utf-8"))
        _check_resume(saved, run_info)
        if results_path.exists():
            latest = latest_by_id(read_results(results_path))
            done = {
                k
                for k, r in latest.items()
                if r.get("status") == STATUS_OK
                or (
                    not retry_crashed
                    and r.get("error_kind") is not None
                    and r.get("error_kind") not in RETRIED_ON_RESUME
                )
            }
    # Start the executor before writing anything: an unreachable cluster must leave
    # no half-made run directory behind.
    own = isinstance(executor, str)
    ex: Executor = (
        make_executor(executor, workers, ray_address, episode_timeout_s)
        if isinstance(executor, str)
        else executor
    )
    stream = None if isinstance(progress, bool) else progress
    bar = ProgressBar(0, stream=stream, enabled=False)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not (out / RUN_FILE).is_file():
            write_json_atomic(out / RUN_FILE, run_info)
        tasks = [
            EpisodeTask(episode=ep, seed=episode_seed(base_seed, eid), config=cfg, runner=runner)
            for ep, eid in zip(clean_eps, ids)
            if eid not in done
        ]
        bar = ProgressBar(len(tasks), done=len(done), stream=stream, enabled=progress is not False)
        with ResultsWriter(results_path) as writer:
            for record in ex.run(tasks):
                writer.write(record)
                bar.update(record)
    finally:
        bar.close()
        if own:
            ex.close()

    latest = latest_by_id(read_results(results_path))
    summary = summarize(latest[i] for i in ids if i in latest)
    summary["n_episodes"] = len(ids)
    write_json_atomic(out / SUMMARY_FILE, summary)
    return summary
