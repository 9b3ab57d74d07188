"""Apply JSON overrides to frozen config dataclasses, with errors that name the key.

Overrides are nested dicts (``{"verifier": {"tau": 0.05}}``) or dotted keys
(``{"verifier.tau": 0.05}``), or a mix. Every key must name a field: a typo is a
:class:`~anyimagenav.errors.ConfigError` listing the valid names, never silently
ignored. Each replaced dataclass re-runs its ``__post_init__`` validation. A field
whose current value is ``None`` but whose override is a dict is built from the
``default_types`` entry for its dotted path (configs whose default is ``None``
meaning "the component's defaults").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from anyimagenav.errors import ConfigError

__all__ = ["apply_overrides", "merge_overrides", "nest_dotted"]

T = TypeVar("T")


def nest_dotted(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Turn ``{"a.b": 1, "a": {"c": 2}}`` into ``{"a": {"b": 1, "c": 2}}``.

    Raises:
        ConfigError: A key is both a value and a section (``{"a": 1, "a.b": 2}``).
    """
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if not isinstance(key, str) or not key:
            raise ConfigError(f"config keys must be non-empty strings, got {key!r}")
        parts = key.split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(
                    f"config key {'.'.join(parts[: i + 1])!r} is both a value and a section"
                )
            node = nxt
        leaf = parts[-1]
        if isinstance(value, Mapping):
            sub = nest_dotted(value)
            existing = node.get(leaf)
            if existing is not None and not isinstance(existing, dict):
                raise ConfigError(f"config key {key!r} is both a value and a section")
            node[leaf] = merge_overrides(existing or {}, sub)
        else:
            if isinstance(node.get(leaf), dict):
                raise ConfigError(f"config key {key!r} is both a value and a section")
            node[leaf] = value
    return out


def merge_overrides(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge two override trees; ``extra`` wins on conflicts."""
    a, b = nest_dotted(base), nest_dotted(extra)
    out = dict(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge_overrides(out[k], v)
        else:
            out[k] = v
    return out


def _coerce(current: Any, value: Any) -> Any:
    # JSON has lists where configs have tuples.
    if isinstance(current, tuple) and isinstance(value, list):
        return tuple(value)
    return value


def apply_overrides(
    obj: T,
    overrides: Mapping[str, Any],
    *,
    prefix: str = "",
    default_types: Mapping[str, Callable[[], Any]] | None = None,
) -> T:
    """Return a copy of the dataclass ``obj`` with ``overrides`` applied.

    Args:
        obj: A (frozen) dataclass instance, e.g. ``AgentConfig()``.
        overrides: Nested or dotted overrides (JSON values).
        prefix: Dotted path of ``obj`` itself, for error messages.
        default_types: Dotted path -> factory for fields whose value is ``None``.

    Returns:
        A new instance; ``obj`` is unchanged.

    Raises:
        ConfigError: Unknown key (the message lists the valid ones), a section
            given a plain value, or a value the dataclass's validation rejects.
    """
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise ConfigError(f"{prefix or 'config'}: cannot apply overrides to {type(obj).__name__}")
    tree = nest_dotted(overrides)
    fields = {f.name: f for f in dataclasses.fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in tree.items():
        path = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            valid = ", ".join(sorted(fields))
            raise ConfigError(f"unknown config key {path!r}; valid keys here: {valid}")
        current = getattr(obj, key)
        if current is None and isinstance(value, dict) and default_types and path in default_types:
            current = default_types[path]()
        if dataclasses.is_dataclass(current) and not isinstance(current, type):
            if not isinstance(value, dict):
                raise ConfigError(f"config key {path!r} is a section; give it a JSON object")
            changes[key] = apply_overrides(current, value, prefix=path, default_types=default_types)
        elif isinstance(current, dict) and isinstance(value, dict):
            changes[key] = {**current, **value}
        else:
            changes[key] = _coerce(current, value)
    try:
        return dataclasses.replace(obj, **changes)  # type: ignore[type-var]
    except ConfigError as exc:
        raise ConfigError(f"{prefix + ': ' if prefix else ''}{exc}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{prefix or 'config'}: {exc}") from exc
