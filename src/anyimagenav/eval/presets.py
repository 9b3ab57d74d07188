"""Named run configurations: the default, and the paper's ablation rows.

A run configuration is plain JSON::

    {"agent": {<AgentConfig overrides, nested or dotted>},
     "sim": {<SimConfig overrides>}}

The presets themselves live in :mod:`anyimagenav.agent.presets` (so that
``AgentConfig.from_preset`` needs no evaluation code).
``anyimagenav eval --config NAME|FILE.json`` takes a preset name or a JSON
file; ``anyimagenav ablate`` runs the ablation presets on the same episodes and
prints one table (paper Table "Ablation study"). Each preset changes one thing.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from anyimagenav.agent.presets import ABLATIONS, PRESETS, Preset
from anyimagenav.errors import ConfigError, format_choices

__all__ = ["ABLATIONS", "PRESETS", "Preset", "resolve_config"]


def _copy(data: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(json.dumps(data))
    return out


def resolve_config(spec: str | Mapping[str, Any] | None) -> dict[str, Any]:
    """Turn ``--config``'s value into a run configuration dict.

    Args:
        spec: ``None`` (the defaults), a preset name, a path to a JSON file, inline
            JSON (starting with ``{``), or a dict.

    Raises:
        ConfigError: Unknown preset, unreadable or malformed JSON, or not an object.
    """
    if spec is None:
        return {}
    if isinstance(spec, Mapping):
        return _copy(dict(spec))
    if spec in PRESETS:
        return _copy(PRESETS[spec].config)
    text: str
    where: str
    if spec.lstrip().startswith("{"):
        text, where = spec, "--config"
    elif Path(spec).is_file():
        text, where = Path(spec).read_text(encoding="utf-8"), spec
    else:
        raise ConfigError(
            f"unknown config preset {spec!r} (and no such file); choose one of "
            f"{format_choices(list(PRESETS))} or pass a JSON file"
        )
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: a config must be a JSON object")
    unknown = set(data) - {"agent", "sim", "synthetic", "rerun"}
    if unknown:
        raise ConfigError(
            f"{where}: unknown top-level config keys {sorted(unknown)}; "
            "expected 'agent' and/or 'sim'"
        )
    return data
