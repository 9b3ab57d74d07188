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
import math
import multiprocessing
import os
import secrets
import signal
import socket
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as mp_wait
from multiprocessing.process import BaseProcess
from types import TracebackType
from typing import Any, Protocol

from anyimagenav._optional import require
from anyimagenav.errors import ConfigError, format_choices
from anyimagenav.eval.records import ErrorKind, EvalError
from anyimagenav.eval.runner import (
    WORKER_ENV,
    EpisodeTask,
    error_record,
    execute_task,
    load_runner,
)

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
    """Runs episodes one after another in this process.

    Args:
        episode_timeout_s: Per-episode wall-clock limit in seconds (None: none),
            enforced with ``SIGALRM`` on POSIX when run from the main thread. It cannot
            stop a hang inside C code or a crash of the process: use
            :class:`ProcessExecutor` for that isolation.
    """

    name = "serial"

    def __init__(self, episode_timeout_s: float | None = None) -> None:
        self.workers = 1
        self.episode_timeout_s = _check_timeout(episode_timeout_s)

    def run(self, tasks: Sequence[EpisodeTask]) -> Iterator[dict[str, Any]]:
        """Yield each task's record, in order."""
        for task in tasks:
            yield execute_task(task, timeout_s=self.episode_timeout_s)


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


_PARENT_POLL_S = 0.5
"""How often a worker checks that the process that started it is still alive."""


def _exit_when_orphaned(parent_pid: int) -> None:
    # A worker in its own session gets no SIGHUP when the run is killed (kill -9 of
    # `anyimagenav eval`), and a blocking read on its task pipe never sees EOF while
    # it holds the pipe itself: watch the parent and leave when it is gone.
    while True:
        time.sleep(_PARENT_POLL_S)
        if os.getppid() != parent_pid:
            os._exit(3)


def _worker_main(conn: Connection, runner_path: str, parent_pid: int) -> None:
    """Body of one process-executor worker: run the tasks it is sent, one at a time."""
    threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True).start()
    _warm_worker(runner_path, new_session=True)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        conn.send(execute_task(task))


def _signal_name(exitcode: int | None) -> str:
    if exitcode is None:
        return "an unknown cause"
    if exitcode < 0:
        try:
            return f"signal {signal.Signals(-exitcode).name} (exit code {exitcode})"
        except ValueError:
            return f"signal {-exitcode} (exit code {exitcode})"
    return f"exit code {exitcode}"


@dataclass
class _Slot:
    """One worker process and the task it is running."""

    process: BaseProcess
    conn: Connection
    task: EpisodeTask | None = None
    started: float = 0.0


class ProcessExecutor(_Closing):
    """``workers`` spawned processes (``spawn``: safe with open3d and torch).

    Each worker runs one episode at a time; the parent hands out the next one when
    a worker returns. A fault stays with its episode:

    - an episode that runs past ``episode_timeout_s`` is recorded as an error
      (``error_kind="timeout"``) and its worker is killed and replaced;
    - a worker that dies (a segfault, the OOM killer, ``kill``) is recorded as an
      error naming the episode and the signal (``error_kind="worker_died"``) and
      replaced; the run goes on.

    Workers leave by themselves when the parent dies (``kill -9`` of the run): each
    polls its parent every 0.5 s. Each worker starts its own session (see
    :func:`_warm_worker`), so Ctrl-C reaches only the parent, which stops them. The
    workers are kept for later runs (an ablation runs many presets on the same
    workers, which keep their scenes cached) until :meth:`close`.

    Args:
        workers: Number of worker processes (>= 1).
        episode_timeout_s: Per-episode wall-clock limit in seconds (None: none).
    """

    name = "process"

    def __init__(self, workers: int = 2, episode_timeout_s: float | None = None) -> None:
        if workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)
        self.episode_timeout_s = _check_timeout(episode_timeout_s)
        self._ctx = multiprocessing.get_context("spawn")
        self._slots: list[_Slot] = []
        self._runner: str | None = None

    def _spawn(self, runner: str) -> _Slot:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(
            target=_worker_main, args=(child, runner, os.getpid()), daemon=True
        )
        with worker_environment(WORKER_ENV):
            proc.start()
        child.close()
        return _Slot(process=proc, conn=parent)

    def _replace(self, slot: _Slot) -> None:
        _stop(slot.process)
        with contextlib.suppress(OSError):
            slot.conn.close()
        assert self._runner is not None
        fresh = self._spawn(self._runner)
        slot.process, slot.conn, slot.task = fresh.process, fresh.conn, None

    def run(self, tasks: Sequence[EpisodeTask]) -> Iterator[dict[str, Any]]:
        """Yield one record per task as workers finish them.

        Never raises for an episode: time-outs and dead workers become error
        records. Interrupted (Ctrl-C, the generator closed), it stops its workers.
        """
        if not tasks:
            return
        if self._runner != tasks[0].runner:
            self.close()
            self._runner = tasks[0].runner
        while len(self._slots) < self.workers:
            self._slots.append(self._spawn(self._runner))
        queue = list(tasks)[::-1]
        finished = False
        try:
            while queue or any(s.task is not None for s in self._slots):
                for slot in self._slots:
                    if slot.task is None and queue:
                        task = queue.pop()
                        try:
                            slot.conn.send(task)
                        except (OSError, EOFError):  # the idle worker died: replace, retry
                            self._replace(slot)
                            slot.conn.send(task)
                        slot.task, slot.started = task, time.monotonic()
                yield from self._collect()
            finished = True
        finally:
            if not finished:  # interrupted: stop the workers now
                self.close()

    def _collect(self) -> Iterator[dict[str, Any]]:
        busy = [s for s in self._slots if s.task is not None]
        timeout = None
        if self.episode_timeout_s is not None and busy:
            now = time.monotonic()
            timeout = max(0.0, min(s.started + self.episode_timeout_s - now for s in busy))
        handles: list[Any] = [s.conn for s in busy] + [s.process.sentinel for s in busy]
        ready = set(mp_wait(handles, timeout=timeout))
        now = time.monotonic()
        for slot in busy:
            task = slot.task
            assert task is not None
            if slot.conn in ready:
                try:
                    record: dict[str, Any] = slot.conn.recv()
                except (EOFError, OSError):
                    pass  # died while sending: handled as a dead worker below
                else:
                    slot.task = None
                    yield record
                    continue
            if slot.conn in ready or slot.process.sentinel in ready:
                slot.process.join(timeout=1.0)
                reason = _signal_name(slot.process.exitcode)
                pid = slot.process.pid
                self._replace(slot)
                yield error_record(
                    task,
                    ErrorKind.WORKER_DIED,
                    f"the worker process (pid {pid}) died with {reason} while running "
                    f"episode {task.episode_id!r}; it was replaced and the run went on",
                    wall_time_s=now - slot.started,
                    worker=f"pid:{pid}",
                )
            elif (
                self.episode_timeout_s is not None and now - slot.started >= self.episode_timeout_s
            ):
                pid = slot.process.pid
                self._replace(slot)
                yield error_record(
                    task,
                    ErrorKind.TIMEOUT,
                    f"episode {task.episode_id!r} exceeded the per-episode limit of "
                    f"{self.episode_timeout_s:g} s; its worker (pid {pid}) was stopped and "
                    "replaced",
                    wall_time_s=now - slot.started,
                    worker=f"pid:{pid}",
                )

    def close(self) -> None:
        """Stop the worker processes (idempotent)."""
        slots, self._slots = self._slots, []
        for slot in slots:
            if slot.task is None:
                with contextlib.suppress(OSError, EOFError, BrokenPipeError):
                    slot.conn.send(None)
        for slot in slots:
            slot.process.join(timeout=0.0 if slot.task is not None else 5.0)
            _stop(slot.process)
            with contextlib.suppress(OSError):
                slot.conn.close()


def _stop(proc: BaseProcess) -> None:
    """Terminate, then kill, a worker process and reap it."""
    if proc.exitcode is not None:
        proc.join(timeout=0)
        return
    with contextlib.suppress(Exception):
        proc.terminate()
    proc.join(timeout=3.0)
    if proc.exitcode is None:
        with contextlib.suppress(Exception):
            proc.kill()
        proc.join(timeout=3.0)


def _check_timeout(value: float | None) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"episode_timeout_s must be a number of seconds, got {value!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"episode_timeout_s must be finite and > 0, got {value!r}")
    return v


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


def make_executor(
    name: str,
    workers: int = 1,
    ray_address: str | None = None,
    episode_timeout_s: float | None = None,
) -> Executor:
    """Build an executor by name: ``"serial"``, ``"process"`` or ``"ray"``.

    Args:
        name: The executor.
        workers: Worker count (``"process"``, ``"ray"``).
        ray_address: Cluster address for ``"ray"``.
        episode_timeout_s: Per-episode wall-clock limit (``"serial"``, ``"process"``).

    Raises:
        ConfigError: Unknown name, ``workers < 1``, a bad time limit, or a time limit
            with ``"ray"`` (use Ray's own task time-outs, or the process executor).
        MissingDependencyError: ``"ray"`` without ray installed.
        EvalError: ``"ray"`` with an unreachable address.
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if name == "serial":
        return SerialExecutor(episode_timeout_s)
    if name == "process":
        return ProcessExecutor(workers, episode_timeout_s)
    if name == "ray":
        if episode_timeout_s is not None:
            raise ConfigError(
                "a per-episode time limit is enforced by the serial and process executors; "
                "the Ray executor has none (use --executor process)"
            )
        return RayExecutor(workers, ray_address)
    raise ConfigError(f"unknown executor {name!r}; choose one of {format_choices(EXECUTORS)}")
