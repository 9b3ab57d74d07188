"""Config checks shared by the navigation configs (internal)."""

from __future__ import annotations

import math

from anyimagenav.errors import ConfigError


def check_positive(owner: str, name: str, value: float, *, zero_ok: bool = False) -> None:
    """Raise :class:`ConfigError` naming ``owner.name`` unless ``value`` is finite and > 0 (>= 0)."""
    ok = math.isfinite(value) and (value >= 0 if zero_ok else value > 0)
    if not ok:
        raise ConfigError(
            f"{owner}.{name} must be finite and {'>=' if zero_ok else '>'} 0, got {value}"
        )
