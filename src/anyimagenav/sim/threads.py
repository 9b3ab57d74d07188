"""BLAS thread control for processes that mix open3d ray casts with numpy maths.

Measured here (2 cores, numpy's bundled OpenBLAS): a 300x300 matrix product
takes 0.5 ms normally but ~45 ms right after an open3d ray cast, because
OpenBLAS's worker threads spin against open3d's. With one BLAS thread it
stays at ~1 ms. The built-in simulator keeps its own per-frame maths free of
BLAS; callers who run matrix-heavy code between frames (mapping, planning,
geometry backends) should limit BLAS threads with these helpers.

Nothing here runs at import: the thread count changes only when you call
:func:`set_blas_threads` or enter :func:`limited_blas_threads`. ``threadpoolctl``
is used when installed; otherwise the OpenBLAS library loaded by numpy is
called directly (Linux).
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
from collections.abc import Iterator
from typing import Any

from anyimagenav._optional import is_available, require
from anyimagenav.errors import ConfigError

__all__ = ["blas_threads", "limited_blas_threads", "set_blas_threads"]

logger = logging.getLogger(__name__)

_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)
_GETTERS = (
    "scipy_openblas_get_num_threads64_",
    "openblas_get_num_threads64_",
    "openblas_get_num_threads",
)


def _openblas_libs() -> list[Any]:
    """OpenBLAS shared libraries mapped into this process (Linux /proc/self/maps)."""
    import numpy  # noqa: F401  (makes sure numpy's BLAS is loaded)

    paths: set[str] = set()
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            for line in fh:
                parts = line.split()
                if len(parts) >= 6 and "openblas" in parts[-1].lower() and ".so" in parts[-1]:
                    paths.add(parts[-1])
    except OSError:
        return []
    libs = []
    for p in sorted(paths):
        try:
            libs.append(ctypes.CDLL(p))
        except OSError:
            continue
    return libs


def blas_threads() -> int | None:
    """The current OpenBLAS thread count, or None when it cannot be queried."""
    for lib in _openblas_libs():
        for name in _GETTERS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.restype = ctypes.c_int
                return int(fn())
    return None


def set_blas_threads(n: int) -> bool:
    """Set the BLAS thread count for the whole process.

    Args:
        n: Threads (>= 1).

    Returns:
        Whether a BLAS library was found and changed.

    Raises:
        ConfigError: ``n < 1``.
    """
    if not isinstance(n, int) or n < 1:
        raise ConfigError(f"n must be a positive integer, got {n!r}")
    if is_available("threadpoolctl"):
        tpc = require("threadpoolctl", extra="core", purpose="BLAS thread limits")
        tpc.threadpool_limits(limits=n, user_api="blas")
        return True
    done = False
    for lib in _openblas_libs():
        for name in _SETTERS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.argtypes = [ctypes.c_int]
                fn(n)
                done = True
                break
    if not done:
        logger.info("no OpenBLAS library found to limit; BLAS threads unchanged")
    return done


@contextlib.contextmanager
def limited_blas_threads(n: int = 1) -> Iterator[None]:
    """Run a block with ``n`` BLAS threads, restoring the previous count afterwards."""
    before = blas_threads()
    set_blas_threads(n)
    try:
        yield
    finally:
        if before is not None:
            set_blas_threads(before)
