"""Executors map :func:`~anyimagenav.eval.runner.execute_task` over episodes.

- :class:`SerialExecutor`: in this process, in order (the default).
- :class:`ProcessExecutor`: a pool of ``spawn``-ed processes; each worker imports
  the runner by its dotted path and builds its own simulator and backends.
- :class:`RayExecutor`: one Ray actor per worker, on a local cluster started for the
  run or on an existing one (``address`` / ``RAY_ADDRESS``).

All yield records as episodes finish (any order); the harness writes each one to
disk at once. Workers get :data:`~anyimagenav.eval.runner.WORKER_ENV` (one BLAS
thread each) so N workers use N cores, and per-episode seeds do not depend on the
executor, so every executor gives the same per-episode results.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import secrets
import socket
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from types import TracebackType
from typing import Any, Protocol

from anyimagenav._optional import require
from anyimagenav.errors import ConfigError, format_choices
from anyimagenav.eval.records import EvalError
from anyimagenav.eval.runner import WORKER_ENV, EpisodeTask, execute_task, load_runner

__all__ = [
    "EXECUTORS",
    "Executor",
    "ProcessExecutor",
    "RayExecutor",
    "SerialExecutor",
    "make_executor",
    "worker_environment",
]

EXECUTORS: tuple[str, ...] = ("serial", "process", "ray")


class Executor(Protocol):
    """Runs episode tasks and yields their records as they finish."""

    name: str
    workers: int

    def run(self, tasks: Sequence[EpisodeTask]) -> Iterator[dict[str, Any]]:
        """Yield one record per task, in completion order."""
        ...

    def close(self) -> None:
        """Release workers and clusters this executor started."""
        ...


class _Closing:
    def close(self) -> None:
        """Release resources (nothing to release by default)."""

    def __enter__(self) -> _Closing:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@contextlib.contextmanager
def worker_environment(env: Mapping[str, str]) -> Iterator[None]:
    """Set ``env`` in ``os.environ`` for the duration, then restore it.

    Spawned children copy the parent's environment when they start, before they
    import numpy, which is the only moment BLAS thread counts can be set. Values
    the user already set (e.g. ``OMP_NUM_THREADS=2``) are kept.
    """
    saved = {k: os.environ.get(k) for k in env}
    try:
        for k, v in env.items():
            os.environ.setdefault(k, v)
        yield
    finally:
        for k, old in saved.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old


class SerialExecutor(_Closing):
    """Runs episodes one after another in this process."""

    name = "serial"

    def __init__(self) -> None:
        self.workers = 1

    def run(self, tasks: Sequence[EpisodeTask]) -> Iterator[dict[str, Any]]:
        """Yield each task's record, in order."""
        for task in tasks:
            yield execute_task(task)


def _warm_worker(runner_path: str, new_session: bool = False) -> None:
    # A worker in its own session (as Ray's workers are): on Linux with autogroup
    # scheduling (the default on desktops and shared servers) all processes of one
    # session share one CPU share, so N workers started from one terminal would
    # together get the CPU of one busy program. Ctrl-C then reaches only the parent,
    # which stops the workers itself.
    if new_session and hasattr(os, "setsid"):
        with contextlib.suppress(OSError):
            os.setsid()
    # Import (and instantiate) the runner once per worker, before the first episode.
    with contextlib.suppress(Exception):  # a broken runner is reported per episode instead
        load_runner(runner_path)


class ProcessExecutor(_Closing):
    """A pool of ``workers`` spawned processes (``spawn``: safe with open3d and torch).

    The pool starts with the first :meth:`run` and is kept for later runs (an
    ablation runs many presets on the same workers, which keep their scenes
    cached) until :meth:`close`. Each worker starts its own session (see
    :func:`_warm_worker`), so an interrupted run stops its workers itself.

    Args:
        workers: Number of worker processes (>= 1).
    """

    name = "process"

    def __init__(self, workers: int = 2) -> None:
        if workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)
        self._pool: ProcessPoolExecutor | None = None

    def run(self, tasks: Sequence[EpisodeTask]) -> Iterator[dict[str, Any]]:
        """Yield records as workers finish them.

        Raises:
            EvalError: If a worker process dies (killed, out of memory); records
                already yielded are unaffected.
        """
        if not tasks:
            return
        # Workers are spawned on demand while tasks are submitted: keep the one-thread
        # environment in place for the whole run.
        with worker_environment(WORKER_ENV):
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=self.workers,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_warm_worker,
                    initargs=(tasks[0].runner, True),
                )
            pool = self._pool
            finished = False
            try:
                pending: set[Future[dict[str, Any]]] = {pool.submit(execute_task, t) for t in tasks}
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        try:
                            record = fut.result()
                        except BrokenProcessPool as exc:
                            raise EvalError(
                                "a worker process died unexpectedly; finished results are "
                                "saved, rerun with --resume"
                            ) from exc
                        yield record
                finished = True
            finally:
                if not finished:  # interrupted, or a worker died: drop the pool
                    self._abort()

    def close(self) -> None:
        """Shut the worker processes down (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _abort(self) -> None:
        # Interrupted or broken: stop the workers now instead of waiting for the
        # episodes in flight (their results would not be written anyway).
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.terminate()
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.join(timeout=5)


class _RayWorker:
    """Body of one Ray actor: imports the runner once and runs tasks."""

    def __init__(self, runner_path: str) -> None:
        _warm_worker(runner_path)

    def run(self, task: EpisodeTask) -> dict[str, Any]:
        return execute_task(task)


def _check_reachable(address: str, timeout_s: float = 3.0) -> None:
    # ray.init on a dead address retries for a long time and prints pages of gRPC
    # warnings; a plain TCP connect gives the user one line in seconds.
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ConfigError(f"Ray address {address!r}: expected 'host:port' or 'ray://host:port'")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise EvalError(f"cannot reach the Ray cluster at {address!r} ({exc})") from exc


# One token per process: Ray's driver caches the first token it reads, so a second
# local cluster in the same process must be started with the same one.
_RAY_TOKEN: dict[str, str] = {}


def _local_ray_token() -> str:
    if "token" not in _RAY_TOKEN:
        _RAY_TOKEN["token"] = secrets.token_hex(32)
    return _RAY_TOKEN["token"]


class RayExecutor(_Closing):
    """One Ray actor per worker, each importing the runner itself.

    With no address (and no ``RAY_ADDRESS``) a local cluster of ``workers`` CPUs is
    started for the run (dashboard off) and shut down by :meth:`close`. Ray >= 2.59
    turns token authentication on for local clusters and writes
    ``~/.ray/auth_token``; for a cluster we start we pass a fresh random token in
    ``RAY_AUTH_TOKEN`` instead, so authentication stays on and nothing is written to
    the home directory. An existing ``ray.init`` in this process is reused.

    Args:
        workers: Number of actors (each reserves one CPU).
        address: Cluster address (``host:port``, ``ray://host:port`` or ``auto``);
            ``None`` uses ``RAY_ADDRESS`` or starts a local cluster.

    Raises:
        MissingDependencyError: If ray is not installed (``pip install 'anyimagenav[ray]'``).
        EvalError: If the cluster cannot be reached.
    """

    name = "ray"

    def __init__(self, workers: int = 2, address: str | None = None) -> None:
        if workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)
        self._ray = require("ray", extra="ray", purpose="the Ray executor")
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self._started = False
        self._saved_env: dict[str, str | None] = {}
        self._actors: list[Any] = []
        if self._ray.is_initialized():
            return
        if self.address:
            _check_reachable(self.address)
            try:
                self._ray.init(address=self.address, log_to_driver=False)
            except Exception as exc:  # ray raises ConnectionError, RuntimeError, ...
                raise EvalError(
                    f"cannot connect to the Ray cluster at {self.address!r} ({exc})"
                ) from exc
        else:
            env = dict(WORKER_ENV)
            if "RAY_AUTH_TOKEN" not in os.environ and "RAY_AUTH_TOKEN_PATH" not in os.environ:
                env["RAY_AUTH_TOKEN"] = _local_ray_token()
            self._saved_env = {k: os.environ.get(k) for k in env}
            for k, v in env.items():
                os.environ.setdefault(k, v)
            self._ray.init(
                address="local",
                num_cpus=self.workers,
                include_dashboard=False,
                log_to_driver=False,
                logging_level="ERROR",
            )
        self._started = True

    def run(self, tasks: Sequence[EpisodeTask]) -> Iterator[dict[str, Any]]:
        """Yield records as actors finish them (actors are kept for later runs).

        Raises:
            EvalError: If an actor dies (its node was lost); records already yielded
                are unaffected.
        """
        if not tasks:
            return
        ray = self._ray
        from ray.util import ActorPool  # ray is present: checked in __init__

        if not self._actors:
            actor_cls = ray.remote(num_cpus=1)(_RayWorker)
            opts: dict[str, Any] = {"runtime_env": {"env_vars": dict(WORKER_ENV)}}
            self._actors = [
                actor_cls.options(**opts).remote(tasks[0].runner) for _ in range(self.workers)
            ]
        pool = ActorPool(list(self._actors))
        finished = False
        try:
            yield from pool.map_unordered(lambda a, t: a.run.remote(t), list(tasks))
            finished = True
        except ray.exceptions.RayActorError as exc:
            raise EvalError(
                f"a Ray worker died ({exc.__class__.__name__}); finished results are saved, "
                "rerun with --resume"
            ) from exc
        finally:
            if not finished:
                self._kill_actors()

    def _kill_actors(self) -> None:
        for actor in self._actors:
            with contextlib.suppress(Exception):
                self._ray.kill(actor)
        self._actors = []

    def close(self) -> None:
        """Stop the actors and the cluster connection this executor opened (idempotent)."""
        self._kill_actors()
        if self._started:
            self._ray.shutdown()
            self._started = False
        for k, old in self._saved_env.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old
        self._saved_env = {}


def make_executor(name: str, workers: int = 1, ray_address: str | None = None) -> Executor:
    """Build an executor by name: ``"serial"``, ``"process"`` or ``"ray"``.

    Raises:
        ConfigError: Unknown name or ``workers < 1``.
        MissingDependencyError: ``"ray"`` without ray installed.
        EvalError: ``"ray"`` with an unreachable address.
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "ray":
        return RayExecutor(workers, ray_address)
    raise ConfigError(f"unknown executor {name!r}; choose one of {format_choices(EXECUTORS)}")
