"""The library's exception hierarchy.

Every exception raised on purpose by anyimagenav derives from
:class:`AnyImageNavError` and also from the builtin that matches its meaning,
so ``except ValueError`` in a user's stack keeps working.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = [
    "AnyImageNavError",
    "BackendError",
    "ConfigError",
    "ConventionError",
    "DegenerateInputError",
    "MapBoundsError",
    "MissingDependencyError",
    "ShapeError",
]


class AnyImageNavError(Exception):
    """Base class of every error raised on purpose by anyimagenav."""


class ShapeError(AnyImageNavError, ValueError):
    """An array argument has the wrong shape or dtype.

    Args:
        name: Name of the offending argument.
        expected: Human-readable expected shape, e.g. ``"(N, 4, 4)"``.
        actual: The shape (or dtype) that was received.
    """

    def __init__(self, name: str, expected: str, actual: object) -> None:
        self.name = name
        self.expected = expected
        self.actual = actual
        super().__init__(f"{name}: expected {expected}, got {actual}")


class ConventionError(AnyImageNavError, ValueError):
    """A value breaks a frame or unit convention (e.g. a non-rigid rotation).

    See ``docs/conventions.md``.
    """


class DegenerateInputError(AnyImageNavError, ValueError):
    """Geometry that admits no unique answer: too few, coincident or collinear points,
    zero variance, non-finite values."""


class MapBoundsError(DegenerateInputError):
    """A point or pose lies so far outside the mapped area that holding it would grow a
    map past its configured extent (a wrong pose, odometry jump or goal estimate)."""


class ConfigError(AnyImageNavError, ValueError):
    """A configuration value is out of its valid range or inconsistent."""


class MissingDependencyError(AnyImageNavError, ImportError):
    """An optional package needed for the requested feature is not installed.

    The message names the pip extra that installs it.
    """


class BackendError(AnyImageNavError, RuntimeError):
    """A backend (feature extractor, geometry model, simulator) failed or returned
    unusable output (NaN, wrong shapes, unsupported sizes)."""


def format_choices(choices: Sequence[str]) -> str:
    """Return ``'a', 'b', 'c'`` for error messages."""
    return ", ".join(repr(c) for c in sorted(choices))
