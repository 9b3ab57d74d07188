"""The per-episode result record and its crash-safe JSON-lines file.

One line of ``results.jsonl`` per finished episode::

    {"episode_id": "...", "status": "ok" | "error", "seed": 123,
     "task": "imagenav", "difficulty": "easy", "scene_id": "...",
     "metrics": {"success": 1.0, "spl": 0.8, "eps_pos_m": 0.05, "eps_head_deg": 1.2, ...},
     "failure": null | "wrong_pose" | "goal_not_found" | "stuck" |
                "premature_acceptance" | "correct_region_rejected" | "other",
     "geometry_calls": 3, "steps": 120, "wall_time_s": 4.2,
     "error": null | "<traceback or reason>",
     "error_kind": null | "exception" | "timeout" | "worker_died", "worker": "pid:1234"}

Each record is appended, flushed and ``fsync``-ed as soon as its episode ends,
so a killed run loses at most the episode in flight; ``--resume`` reads the file
back. The last record of an id wins (a retried error is replaced).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from enum import Enum
from pathlib import Path
from types import TracebackType
from typing import Any

from anyimagenav.errors import AnyImageNavError, ConfigError

__all__ = [
    "FAILURE_LABELS",
    "RETRIED_ON_RESUME",
    "STATUS_ERROR",
    "STATUS_OK",
    "VOLATILE_KEYS",
    "ErrorKind",
    "EvalError",
    "ResultsWriter",
    "comparable",
    "latest_by_id",
    "read_results",
]

FAILURE_LABELS: tuple[str, ...] = (
    "wrong_pose",
    "goal_not_found",
    "stuck",
    "premature_acceptance",
    "correct_region_rejected",
)
"""The paper's five failure modes (Table "Failure case statistics"), in its order."""

STATUS_OK = "ok"
STATUS_ERROR = "error"


class ErrorKind(str, Enum):
    """Why an episode has ``status="error"`` (the record's ``error_kind``)."""

    EXCEPTION = "exception"
    """The runner raised; ``error`` holds the traceback."""
    TIMEOUT = "timeout"
    """The episode ran past the per-episode wall-clock limit and was stopped."""
    WORKER_DIED = "worker_died"
    """The worker process died while running it (a segfault, the OOM killer, a kill)."""


RETRIED_ON_RESUME: frozenset[str] = frozenset({ErrorKind.EXCEPTION.value})
"""Error kinds ``--resume`` runs again by default. An episode that hung or killed its
worker would most likely do it again, so it is retried only when asked
(``retry_crashed=True``, ``anyimagenav eval --retry-crashed``)."""

VOLATILE_KEYS: tuple[str, ...] = ("wall_time_s", "worker")
"""Record keys that legitimately differ between two runs of the same episode."""


class EvalError(AnyImageNavError, RuntimeError):
    """An evaluation run cannot start or go on (unreachable cluster, broken worker pool,
    unreadable results file). Finished results already on disk are kept."""


def _check_finite(value: Any, where: str) -> None:
    # JSON has no NaN; a NaN metric is a bug upstream and must not pass silently.
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"non-finite value {value!r} at {where}")
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_finite(v, f"{where}.{k}")
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_finite(v, f"{where}[{i}]")


def encode_record(record: Mapping[str, Any]) -> str:
    """Serialise one record to a single JSON line (no trailing newline).

    Raises:
        ValueError: If the record holds NaN or inf, or is not JSON-serialisable.
    """
    _check_finite(dict(record), "record")
    return json.dumps(record, sort_keys=True, allow_nan=False, separators=(",", ":"))


class ResultsWriter:
    """Append-only, crash-safe writer of ``results.jsonl``.

    Opening an existing file first cuts a torn last line (a write interrupted by a
    kill), so the next record starts on a line of its own.

    Args:
        path: The JSON-lines file; created with its parent directory if missing.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _cut_torn_tail(self.path)
        self._fh = open(self.path, "a", encoding="utf-8")

    def write(self, record: Mapping[str, Any]) -> None:
        """Append ``record`` and make it durable (flush + fsync) before returning."""
        self._fh.write(encode_record(record) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Close the file (idempotent)."""
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _cut_torn_tail(path: Path) -> None:
    if not path.exists():
        return
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return
    keep = data.rfind(b"\n") + 1
    with open(path, "r+b") as fh:
        fh.truncate(keep)


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read every record of a results file, in file order.

    A torn last line (no newline: the run was killed while writing it) is skipped.

    Args:
        path: A ``results.jsonl`` file.

    Returns:
        The records as dicts (duplicates of an id included; see :func:`latest_by_id`).

    Raises:
        ConfigError: If the file is missing, or a complete line is not a JSON object
            with an ``episode_id`` (the message names the line).
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"results file {str(p)!r} does not exist")
    text = p.read_text(encoding="utf-8")
    lines = text.split("\n")
    torn = lines[-1]  # "" when the file ends with a newline
    records: list[dict[str, Any]] = []
    for lineno, line in enumerate(lines[:-1], start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p}:{lineno}: not a JSON line ({exc.msg})") from exc
        if not isinstance(rec, dict) or "episode_id" not in rec:
            raise ConfigError(f"{p}:{lineno}: a result needs an 'episode_id'")
        records.append(rec)
    del torn  # an interrupted write: the episode simply did not finish
    return records


def latest_by_id(records: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Map each ``episode_id`` to its last record (a retried episode replaces its error)."""
    out: dict[str, dict[str, Any]] = {}
    for rec in records:
        out[str(rec["episode_id"])] = dict(rec)
    return out


def comparable(record: Mapping[str, Any]) -> dict[str, Any]:
    """The record without :data:`VOLATILE_KEYS`: what must match across executors."""
    return {k: v for k, v in record.items() if k not in VOLATILE_KEYS}
