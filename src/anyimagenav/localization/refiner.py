"""Confidence-monitored refinement of the goal estimate (paper Eq. 10).

During the approach ``S_conf`` is re-evaluated every step; whenever it beats
its running best, localization is re-run on the updated long window and the
new estimate replaces the old one: ``T_g* <- T*_t . T_g_hat^(t)`` if
``S_conf(t) > S_conf_best``. :class:`PoseRefiner` holds the running best and
its estimate; the caller runs the verifier and the localizer.

With ``enabled=False`` (the ablation) the first accepted estimate is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Generic, TypeVar

from anyimagenav.errors import ConfigError

__all__ = ["PoseRefiner", "PoseRefinerConfig"]

E = TypeVar("E")


@dataclass(frozen=True, slots=True)
class PoseRefinerConfig:
    """Switches of :class:`PoseRefiner`."""

    enabled: bool = True
    """Re-localize when S_conf beats its running best (Eq. 10); False keeps the first estimate."""
    min_improvement: float = 0.0
    """S_conf must exceed the running best by more than this (0 = the paper's strict ">")."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_improvement) and self.min_improvement >= 0):
            raise ConfigError("PoseRefinerConfig.min_improvement must be finite and >= 0")


class PoseRefiner(Generic[E]):
    """Running best ``S_conf`` and the estimate obtained at it (Eq. 10).

    The estimate type is the caller's (the agent stores a
    :class:`~anyimagenav.localization.LocalizationResult`).

    A failed re-localization at some ``S_conf`` is remembered with
    :meth:`record_failure`, so the same confidence does not trigger a new
    backend call every step; a strictly higher one does.
    """

    def __init__(self, config: PoseRefinerConfig | None = None) -> None:
        self.config = config or PoseRefinerConfig()
        self._best: float | None = None
        self._estimate: E | None = None
        self._failed_at: float | None = None

    def reset(self) -> None:
        """Forget the estimate (new episode)."""
        self._best = None
        self._estimate = None
        self._failed_at = None

    @property
    def best_s_conf(self) -> float | None:
        """S_conf at which the kept estimate was obtained (None before the first)."""
        return self._best

    @property
    def estimate(self) -> E | None:
        """The kept estimate (None before the first)."""
        return self._estimate

    def offer(self, s_conf: float) -> bool:
        """Whether ``s_conf`` warrants a (re-)localization.

        True before any estimate exists; afterwards only when refinement is
        enabled and ``s_conf > best + min_improvement`` (and above the last
        failed attempt). Non-finite ``s_conf`` never triggers.
        """
        if not math.isfinite(s_conf):
            return False
        if self._failed_at is not None and s_conf <= self._failed_at:
            return False
        if self._estimate is None or self._best is None:
            return True
        if not self.config.enabled:
            return False
        return s_conf > self._best + self.config.min_improvement

    def update(self, s_conf: float, estimate: E) -> bool:
        """Keep ``estimate`` if it was obtained at a higher confidence than the kept one.

        Args:
            s_conf: The confidence the new estimate was obtained at.
            estimate: An *accepted* estimate (the caller filters rejected ones).

        Returns:
            Whether it replaced the kept estimate. The first estimate is always
            kept; later ones only with refinement enabled and a strictly higher
            ``s_conf`` (beyond ``min_improvement``).
        """
        if not math.isfinite(s_conf):
            return False
        if self._estimate is not None and self._best is not None:
            if not self.config.enabled or not s_conf > self._best + self.config.min_improvement:
                return False
        self._best = float(s_conf)
        self._estimate = estimate
        self._failed_at = None
        return True

    def record_failure(self, s_conf: float) -> None:
        """Note that localizing at ``s_conf`` failed; only a higher confidence retries."""
        if math.isfinite(s_conf):
            self._failed_at = max(s_conf, self._failed_at or -math.inf)

    def clear_failures(self) -> None:
        """Allow retrying at any confidence (e.g. after the robot moved a lot)."""
        self._failed_at = None
