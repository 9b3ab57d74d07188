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


def check_count(
    owner: str, name: str, value: object, *, none_ok: bool = False, minimum: int = 1
) -> None:
    """Raise :class:`ConfigError` naming ``owner.name`` unless ``value`` is an int >=
    ``minimum`` (not a bool; or None when ``none_ok``)."""
    if none_ok and value is None:
        return
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
        also = " or None" if none_ok else ""
        raise ConfigError(f"{owner}.{name} must be an int >= {minimum}{also}, got {value!r}")
