"""Keyframe memory: the short verification window and the long localization window.

The paper (Sec. "Geometric Verification") feeds the geometry model a short window
of the ``m`` most recent frames with the temporally central frame first as the
reference; localization (Sec. "Last-Meter Localization") uses a long window whose
recorded positions span enough space for a well-conditioned Sim(3) alignment.
"Three different positions" alone is not enough (a robot driving straight gives
three distinct but collinear positions), so the long window is chosen to
spread its camera positions and is judged by the same conditioning thresholds
as the :class:`~anyimagenav.geometry.Sim3Aligner` that will align it
(``Sim3AlignerConfig.min_spread_m`` and ``collinear_ratio``: one definition).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry.sim3 import Sim3AlignerConfig, position_conditioning
from anyimagenav.types import Observation

__all__ = [
    "KeyframeMemory",
    "KeyframeMemoryConfig",
    "KeyframeWindow",
    "LongWindow",
    "position_spread",
]


@dataclass(frozen=True, slots=True)
class KeyframeMemoryConfig:
    """Sizes of :class:`KeyframeMemory` and the paper's distinct-position rule.

    The spread and collinearity thresholds of the long window are the aligner's
    (:class:`~anyimagenav.geometry.Sim3AlignerConfig`), given to :class:`KeyframeMemory`.
    """

    capacity: int = 64
    """Ring size: the most recent frames kept (older ones are dropped)."""
    short_m: int = 4
    """m, frames in the short verification window (paper default 4; the ablation shows 2 and 6 worse)."""
    long_k: int = 8
    """K, the frame budget of the long localization window (the paper leaves K open)."""
    long_recent: int = 4
    """How many of the newest frames the long window always keeps: they are the ones
    that overlap the goal view; the rest of the budget is spent on spreading positions."""
    distinct_position_m: float = 0.05
    """Two recorded camera centres closer than this count as the same position."""
    min_distinct_positions: int = 3
    """The paper's rule: at least this many distinct positions."""

    def __post_init__(self) -> None:
        if self.capacity < 1:
            raise ConfigError(f"KeyframeMemoryConfig.capacity must be >= 1, got {self.capacity}")
        if not 1 <= self.short_m <= self.capacity:
            raise ConfigError(
                f"KeyframeMemoryConfig.short_m must be in [1, capacity={self.capacity}], "
                f"got {self.short_m}"
            )
        if not 1 <= self.long_k <= self.capacity:
            raise ConfigError(
                f"KeyframeMemoryConfig.long_k must be in [1, capacity={self.capacity}], "
                f"got {self.long_k}"
            )
        if not 0 <= self.long_recent <= self.long_k:
            raise ConfigError(
                f"KeyframeMemoryConfig.long_recent must be in [0, long_k={self.long_k}], "
                f"got {self.long_recent}"
            )
        if not self.distinct_position_m > 0:
            raise ConfigError("KeyframeMemoryConfig.distinct_position_m must be > 0")
        if self.min_distinct_positions < 1:
            raise ConfigError("KeyframeMemoryConfig.min_distinct_positions must be >= 1")


@dataclass(frozen=True, slots=True, eq=False)
class KeyframeWindow:
    """A window of frames handed to a geometry backend; ``frames[0]`` is the reference."""

    frames: tuple[Observation, ...]
    """The frames in backend input order (reference first)."""
    steps: tuple[int, ...]
    """``Observation.step`` of each frame, same order."""
    complete: bool
    """False when the memory held fewer frames than asked for (``frames`` may be empty)."""

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def world_from_cam(self) -> NDArray[np.float64]:
        """(N, 4, 4) recorded poses of the frames (``(0, 4, 4)`` when empty)."""
        if not self.frames:
            return np.zeros((0, 4, 4))
        return np.stack([f.world_from_cam for f in self.frames])


@dataclass(frozen=True, slots=True, eq=False)
class LongWindow(KeyframeWindow):
    """The long localization window with its conditioning report."""

    singular_values: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    """(3,) RMS extents of the centred positions along their principal axes, metres."""
    n_distinct: int = 0
    """Distinct positions (clusters of radius ``distinct_position_m``)."""
    well_conditioned: bool = False
    """Whether the positions pass the distinct-position rule and the aligner's thresholds."""
    reason: str = ""
    """Why not, when ``well_conditioned`` is False ("" otherwise)."""


def position_spread(positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """RMS extents of (N, 3) positions along their principal axes.

    Returns ``singular_values(P - mean(P)) / sqrt(N)`` as a (3,) array in
    descending order (zeros for N < 2): the standard deviations of the
    positions along the principal axes, in metres.

    Raises:
        ShapeError: ``positions`` is not (N, 3).
    """
    pts = np.asarray(positions, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeError("positions", "(N, 3)", pts.shape)
    n = pts.shape[0]
    if n < 2:
        return np.zeros(3)
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False) / math.sqrt(n)
    out = np.zeros(3)
    out[: sv.shape[0]] = sv
    return out


def _count_distinct(positions: NDArray[np.float64], radius: float) -> int:
    """Greedy clustering: how many positions are farther than ``radius`` from every kept one."""
    kept: list[NDArray[np.float64]] = []
    for p in positions:
        if all(float(np.linalg.norm(p - q)) >= radius for q in kept):
            kept.append(p)
    return len(kept)


class KeyframeMemory:
    """Ring buffer of the most recent observations with the two windows of the paper.

    Args:
        config: Sizes and thresholds; defaults follow the paper where it gives them.
    """

    def __init__(
        self,
        config: KeyframeMemoryConfig | None = None,
        *,
        alignment: Sim3AlignerConfig | None = None,
    ) -> None:
        self.config = config or KeyframeMemoryConfig()
        self.alignment = alignment if alignment is not None else Sim3AlignerConfig()
        """The aligner settings the long window is judged by (pass the localizer's)."""
        self._frames: deque[Observation] = deque(maxlen=self.config.capacity)

    def reset(self) -> None:
        """Forget every frame (start of an episode)."""
        self._frames.clear()

    def add(self, observation: Observation) -> None:
        """Append the newest frame, dropping the oldest when the ring is full.

        Raises:
            ShapeError: ``observation`` is not an :class:`~anyimagenav.types.Observation`.
        """
        if not isinstance(observation, Observation):
            raise ShapeError("observation", "an Observation", type(observation).__name__)
        self._frames.append(observation)

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def frames(self) -> tuple[Observation, ...]:
        """All stored frames, oldest first."""
        return tuple(self._frames)

    def short(self, m: int | None = None) -> KeyframeWindow:
        """The ``m`` most recent frames, the temporally central one first.

        For frames ``t-m+1 .. t`` in time order the reference is the one at
        offset ``m // 2`` (for m = 4: ``t-1``; for even m the later of the two
        central frames, which overlaps the newest views, i.e. the ones facing the
        goal); the other frames follow in time order.

        Args:
            m: Window size; the config's ``short_m`` when None.

        Returns:
            The window; ``complete`` is False (and fewer frames are returned,
            possibly none) when fewer than ``m`` frames are stored.

        Raises:
            ConfigError: ``m < 1``.
        """
        m = self.config.short_m if m is None else int(m)
        if m < 1:
            raise ConfigError(f"short window size m must be >= 1, got {m}")
        recent = list(self._frames)[-m:]
        if not recent:
            return KeyframeWindow(frames=(), steps=(), complete=False)
        centre = len(recent) // 2
        ordered = [recent[centre], *recent[:centre], *recent[centre + 1 :]]
        return KeyframeWindow(
            frames=tuple(ordered),
            steps=tuple(f.step for f in ordered),
            complete=len(recent) == m,
        )

    def long(self, k: int | None = None) -> LongWindow:
        """Up to ``k`` frames whose recorded positions are well spread, newest first.

        The ``long_recent`` newest frames are always taken (they see what the
        short window saw); the rest of the budget goes, by farthest-point
        sampling on the recorded camera centres, to the stored frames that add
        the most spread (ties go to the newer frame). The result reports the
        singular values of the centred positions and whether they pass the
        conditioning thresholds; an ill-conditioned window is still returned,
        and the caller decides (the localizer rejects or defers).

        Args:
            k: Frame budget; the config's ``long_k`` when None.

        Returns:
            The window with its conditioning report; with no frames stored the
            window is empty and ``well_conditioned`` is False.

        Raises:
            ConfigError: ``k < 1``.
        """
        cfg = self.config
        k = cfg.long_k if k is None else int(k)
        if k < 1:
            raise ConfigError(f"long window size k must be >= 1, got {k}")
        newest_first = list(self._frames)[::-1]
        if not newest_first:
            return LongWindow(frames=(), steps=(), complete=False, reason="no frames in memory")
        positions = np.stack([f.world_from_cam[:3, 3] for f in newest_first])
        n_recent = min(cfg.long_recent, k, len(newest_first))
        chosen = list(range(max(n_recent, 1)))
        if len(chosen) < k and len(newest_first) > len(chosen):
            # Farthest-point sampling: each pick maximises its distance to the chosen set.
            dist = np.min(
                np.linalg.norm(positions[:, None, :] - positions[None, chosen, :], axis=2), axis=1
            )
            dist[chosen] = -1.0
            while len(chosen) < k:
                best = int(np.argmax(dist))  # argmax takes the first (newest) on ties
                if dist[best] < 0:
                    break
                chosen.append(best)
                dist = np.minimum(dist, np.linalg.norm(positions - positions[best], axis=1))
                dist[chosen] = -1.0
        frames = tuple(newest_first[i] for i in chosen)
        pts = positions[chosen]
        sv = position_spread(pts)
        n_distinct = _count_distinct(pts, cfg.distinct_position_m)
        reason = ""
        if n_distinct < cfg.min_distinct_positions:
            reason = f"{n_distinct} distinct positions < {cfg.min_distinct_positions}"
        else:
            spread_m, ratio = position_conditioning(pts)
            al = self.alignment
            if spread_m < al.min_spread_m:
                reason = (
                    f"spread {spread_m:.3f} m < Sim3AlignerConfig.min_spread_m {al.min_spread_m}"
                )
            elif ratio < al.collinear_ratio:
                reason = (
                    f"positions nearly collinear (s2/s1 = {ratio:.3f} < "
                    f"Sim3AlignerConfig.collinear_ratio {al.collinear_ratio})"
                )
        return LongWindow(
            frames=frames,
            steps=tuple(f.step for f in frames),
            complete=len(frames) == k,
            singular_values=sv,
            n_distinct=n_distinct,
            well_conditioned=reason == "",
            reason=reason,
        )
