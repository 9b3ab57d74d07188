"""An episode set: the light episode records a run is made of, and their task settings.

The data type every episode reader returns (:mod:`anyimagenav.eval.episode_io` for
any file, :mod:`anyimagenav.eval.sim_episodes` for the built-in simulator's), and
the one JSON(.gz) reader they share.
"""

from __future__ import annotations

import gzip
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from anyimagenav.errors import ConfigError

__all__ = ["EpisodeSet", "read_json_file"]


@dataclass(frozen=True, slots=True)
class EpisodeSet:
    """Episode records and the task settings they were made for."""

    records: list[dict[str, Any]]
    """One JSON-able dict per episode, in file order."""
    settings: dict[str, Any] = field(default_factory=dict)
    """Task settings (sensor, action space, step sizes, success distance, step budget)."""
    source_format: str = "records"
    """``"anyimagenav"``, ``"habitat"`` or ``"records"``."""


def read_json_file(path: str | os.PathLike[str], *, what: str = "episode file") -> Any:
    """Read a ``.json`` or gzip-compressed ``.json.gz`` file.

    Raises:
        ConfigError: Missing file, unreadable gzip, or malformed JSON (the message
            names the file and the line).
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{what} {str(p)!r} does not exist")
    raw = p.read_bytes()
    try:
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        text = raw.decode("utf-8")
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{what} {str(p)!r} is not readable gzip/UTF-8 JSON ({exc})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"malformed {what} {str(p)!r}: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from exc
