"""Per-episode seeds that are the same in every process, executor and machine.

Python's built-in ``hash`` of a string changes with ``PYTHONHASHSEED`` (a fresh
random salt in every process unless pinned), so it can never seed anything that
must reproduce across a process pool or a Ray cluster. We hash with SHA-256.
"""

from __future__ import annotations

import hashlib

__all__ = ["episode_seed"]


def episode_seed(base_seed: int, episode_id: str) -> int:
    """Return a 63-bit seed derived from ``(base_seed, episode_id)``.

    The value depends only on its two arguments: the same episode gets the same
    seed with any executor, worker count or episode order.

    Args:
        base_seed: The run's seed (``anyimagenav eval --seed``).
        episode_id: The episode's identifier.

    Returns:
        An integer in ``[0, 2**63)``, usable for ``numpy.random.default_rng``.

    Example:
        >>> episode_seed(0, "ep-1") == episode_seed(0, "ep-1")
        True
    """
    digest = hashlib.sha256(f"{int(base_seed)}\x1f{episode_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1
