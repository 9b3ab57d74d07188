"""An episode set: the light episode records a run is made of, and their task settings.

The data type every episode reader returns (:mod:`anyimagenav.eval.episode_io` for
any file, :mod:`anyimagenav.eval.sim_episodes` for the built-in simulator's), and
the one JSON(.gz) reader they share.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from anyimagenav.errors import ConfigError
from anyimagenav.sim.episode_file import read_json_document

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
    return read_json_document(p, what=what)
