"""The unit of work: run one episode from a light, JSON-able description.

An *episode runner* is any callable ``runner(episode, config, seed) -> dict``:

- ``episode``: the episode record (a JSON-able dict with at least ``episode_id``),
- ``config``: the run's JSON-able configuration (agent and simulator overrides,
  task settings),
- ``seed``: the per-episode seed from :func:`~anyimagenav.eval.seeds.episode_seed`,

returning ``{"metrics": {...}, "failure": str | None, "geometry_calls": int,
"steps": int, ...}``. Executors never pickle simulators or models: they ship the
runner's *dotted path* (``"package.module:name"``) and each worker imports it and
builds whatever it needs itself. If the name is a class, each worker makes one
instance (no arguments) and calls it for every episode, so it may cache scenes.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from anyimagenav.errors import AnyImageNavError, ConfigError
from anyimagenav.eval.records import STATUS_ERROR, STATUS_OK, ErrorKind, encode_record

__all__ = [
    "DEFAULT_RUNNER",
    "WORKER_ENV",
    "EpisodeRunner",
    "EpisodeTask",
    "EpisodeTimeout",
    "error_record",
    "execute_task",
    "load_runner",
    "preflight",
]

EpisodeRunner = Callable[[Mapping[str, Any], Mapping[str, Any], int], Mapping[str, Any]]
"""``runner(episode, config, seed) -> result fields``."""

DEFAULT_RUNNER = "anyimagenav.apps.agent_runner:AgentEpisodeRunner"
"""The reference agent in the built-in simulator (a composition above ``eval``: named by
its dotted path, imported only by the worker that runs it, never by this package)."""

WORKER_ENV: dict[str, str] = {
    # One BLAS/OpenMP thread per worker: N workers on N cores, no oversubscription
    # (DESIGN.md section 5 measured 20-70x slowdowns from it on 2 cores).
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    # OpenCV's own thread pool (SIFT, PnP, resizing) reads this when cv2 is imported.
    "OPENCV_FOR_THREADS_NUM": "1",
    # Same string hashing in every worker.
    "PYTHONHASHSEED": "0",
    # The built-in simulator's ray casting: one thread per worker too.
    "ANYIMAGENAV_SIM_THREADS": "1",
}
"""Environment given to process-pool and Ray workers before they import numpy."""

# Runners already imported (and instantiated) in this process, by dotted path: a
# per-worker cache so a class-based runner keeps its loaded scenes between episodes.
_LOADED: dict[str, EpisodeRunner] = {}


@dataclass(frozen=True, slots=True)
class EpisodeTask:
    """Everything a worker needs to run one episode; small and picklable."""

    episode: dict[str, Any]
    """The episode record (JSON-able, with ``episode_id``)."""
    seed: int
    """Per-episode seed."""
    config: dict[str, Any] = field(default_factory=dict)
    """The run's configuration (JSON-able)."""
    runner: str = DEFAULT_RUNNER
    """Dotted path of the episode runner, ``"package.module:name"``."""

    @property
    def episode_id(self) -> str:
        """The episode's identifier."""
        return str(self.episode["episode_id"])


def load_runner(path: str) -> EpisodeRunner:
    """Import the runner named by ``path`` (``"pkg.mod:name"`` or ``"pkg.mod.name"``).

    A class is instantiated once per process; later calls return the same object.

    Raises:
        ConfigError: If the module or the name cannot be found, or is not callable.
    """
    cached = _LOADED.get(path)
    if cached is not None:
        return cached
    if ":" in path:
        mod_name, _, attr = path.partition(":")
    else:
        mod_name, _, attr = path.rpartition(".")
    if not mod_name or not attr:
        raise ConfigError(f"runner {path!r}: expected 'package.module:name'")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ConfigError(f"runner {path!r}: cannot import {mod_name!r} ({exc})") from exc
    obj = getattr(module, attr, None)
    if obj is None or not callable(obj):
        raise ConfigError(f"runner {path!r}: {mod_name!r} has no callable {attr!r}")
    runner: EpisodeRunner = obj() if isinstance(obj, type) else obj
    _LOADED[path] = runner
    return runner


class EpisodeTimeout(AnyImageNavError, TimeoutError):
    """An episode ran past its wall-clock limit (raised inside a serial run)."""


def _episode_meta(episode: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "task": episode.get("task"),
        "difficulty": episode.get("difficulty"),
        "scene_id": episode.get("scene_id"),
    }


def error_record(
    task: EpisodeTask, kind: ErrorKind, message: str, *, wall_time_s: float = 0.0, worker: str = ""
) -> dict[str, Any]:
    """The record of an episode that produced no result.

    Args:
        task: The episode's task.
        kind: Why (see :class:`~anyimagenav.eval.records.ErrorKind`).
        message: The traceback or the reason, naming the episode.
        wall_time_s: Seconds it ran.
        worker: Which worker ran it (``"pid:N"``).
    """
    record: dict[str, Any] = {"episode_id": task.episode_id, "seed": int(task.seed)}
    record.update(_episode_meta(task.episode))
    record["worker"] = worker
    record.update(
        {
            "status": STATUS_ERROR,
            "metrics": {},
            "failure": None,
            "geometry_calls": 0,
            "steps": 0,
            "error": message,
            "error_kind": kind.value,
            "wall_time_s": round(float(wall_time_s), 6),
        }
    )
    return record


@contextlib.contextmanager
def _alarm(timeout_s: float | None, episode_id: str) -> Iterator[None]:
    """Raise :class:`EpisodeTimeout` in this thread after ``timeout_s`` (POSIX main thread).

    Elsewhere (a non-main thread, Windows) there is no in-process limit: the process
    executor enforces it from outside instead. A hang inside C code that never returns
    to the interpreter cannot be interrupted this way either.
    """
    usable = (
        timeout_s is not None
        and hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
    )
    if not usable:
        yield
        return

    def on_alarm(signum: int, frame: Any) -> None:
        raise EpisodeTimeout(
            f"episode {episode_id!r} exceeded the per-episode limit of {timeout_s:g} s"
        )

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, float(timeout_s))  # type: ignore[arg-type]
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def execute_task(task: EpisodeTask, timeout_s: float | None = None) -> dict[str, Any]:
    """Run one episode and return its result record; never raises for the episode.

    Any ``Exception`` from the runner (a broken scene, a backend fault) becomes a
    record with ``status="error"``, ``error_kind="exception"`` and the traceback, so
    the run goes on. ``SystemExit`` and ``KeyboardInterrupt`` propagate: they stop
    the run.

    Args:
        task: The episode, its seed, the config and the runner's dotted path.
        timeout_s: Wall-clock limit for this episode in seconds, enforced in-process
            with ``SIGALRM`` where possible (POSIX, main thread); past it the record has
            ``error_kind="timeout"``. None: no limit.

    Returns:
        The record described in :mod:`anyimagenav.eval.records`.
    """
    t0 = time.perf_counter()
    worker = f"pid:{os.getpid()}"
    try:
        with _alarm(timeout_s, task.episode_id):
            runner = load_runner(task.runner)
            out = dict(runner(task.episode, task.config, int(task.seed)))
            body: dict[str, Any] = {
                "status": STATUS_OK,
                "metrics": dict(out.pop("metrics", {})),
                "failure": out.pop("failure", None),
                "geometry_calls": int(out.pop("geometry_calls", 0)),
                "steps": int(out.pop("steps", 0)),
                "error": None,
                "error_kind": None,
            }
            extra = out.pop("extra", None)
            if out:
                body["extra"] = {**(extra or {}), **out}
            elif extra is not None:
                body["extra"] = extra
            encode_record(body)  # fail here (as an episode error) on NaN or non-JSON values
    except EpisodeTimeout as exc:
        return error_record(
            task, ErrorKind.TIMEOUT, str(exc), wall_time_s=time.perf_counter() - t0, worker=worker
        )
    except Exception:
        return error_record(
            task,
            ErrorKind.EXCEPTION,
            traceback.format_exc(),
            wall_time_s=time.perf_counter() - t0,
            worker=worker,
        )
    record: dict[str, Any] = {"episode_id": task.episode_id, "seed": int(task.seed)}
    record.update(_episode_meta(task.episode))
    record["worker"] = worker
    record.update(body)
    record["wall_time_s"] = round(time.perf_counter() - t0, 6)
    return record


def preflight(path: str, config: Mapping[str, Any]) -> None:
    """Check, before a run starts, that the runner can be loaded and accepts ``config``.

    A runner may define ``preflight(config)`` (a function attribute, or a method of a
    class runner) that raises :class:`~anyimagenav.errors.ConfigError` or
    :class:`~anyimagenav.errors.MissingDependencyError` for settings it cannot run,
    so a typo fails in one line instead of once per episode.

    Raises:
        ConfigError: The runner cannot be imported, or rejects ``config``.
        MissingDependencyError: The config needs a package that is not installed.
    """
    runner = load_runner(path)
    check = getattr(runner, "preflight", None)
    if callable(check):
        check(config)
