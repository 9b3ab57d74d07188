"""Every goal pose the agent registered, and the best-supported one when nothing is left.

An estimate can fail its arrival check and be dropped, and once a place failed
:attr:`~anyimagenav.navigation.approach.ApproachConfig.refuse_after_failures` checks,
later estimates near it are refused
(:attr:`~anyimagenav.navigation.approach.ApproachConfig.refuse_radius_m`):
a confident wrong registration must not be accepted again. But when an agent has
explored everything and would otherwise stop wherever it stands ("nothing to
explore"), the places its registrations kept pointing to are still its best guess:
a stop there is never worse than a stop anywhere (the episode is lost either way if
they are wrong), and it is a success when the goal was registered a few decimetres
off and the arrival check was strict. :class:`GoalEvidence` keeps every accepted
localization (pursued, refused or not kept) and :meth:`GoalEvidence.best` returns
the registration with the most others within ``cluster_radius_m`` of it (ties: the
higher S_conf, then the later).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError
from anyimagenav.localization.localizer import LocalizationResult
from anyimagenav.navigation._checks import check_positive

__all__ = ["EvidenceConfig", "GoalEvidence", "GoalSighting"]


@dataclass(frozen=True, slots=True)
class EvidenceConfig:
    """Settings of :class:`GoalEvidence` and of the agent's last-resort stop."""

    enabled: bool = True
    """Off: with nothing left to explore the agent stops where it stands."""
    cluster_radius_m: float = 0.5
    """Registrations within this distance of each other support each other."""
    min_support: int = 1
    """The best place needs at least this many registrations (itself included)."""

    def __post_init__(self) -> None:
        check_positive("EvidenceConfig", "cluster_radius_m", self.cluster_radius_m, zero_ok=True)
        if self.min_support < 1:
            raise ConfigError(f"EvidenceConfig.min_support must be >= 1, got {self.min_support}")


@dataclass(frozen=True, slots=True, eq=False)
class GoalSighting:
    """One accepted localization of the goal."""

    localization: LocalizationResult
    """The localizer's result (``goal_world_from_cam`` set)."""
    s_conf: float
    """S_conf of the verification that led to it."""
    step: int
    """Step at which it was obtained."""
    support: int = 1
    """Registrations within ``cluster_radius_m`` of it, itself included (set by
    :meth:`GoalEvidence.best`)."""

    @property
    def xy(self) -> NDArray[np.float64]:
        """(2,) the registered goal position."""
        pose = self.localization.goal_world_from_cam
        assert pose is not None  # only such results are noted
        return np.array(pose[:2, 3], dtype=np.float64)


class GoalEvidence:
    """The episode's goal registrations (see the module docstring).

    Args:
        config: Cluster radius and minimum support.

    Example:
        >>> import numpy as np
        >>> from anyimagenav.localization import LocalizationResult
        >>> def loc(x):
        ...     pose = np.eye(4); pose[0, 3] = x
        ...     return LocalizationResult(True, "", goal_world_from_cam=pose)
        >>> ev = GoalEvidence()
        >>> for x, s in ((3.0, 0.9), (0.1, 0.6), (0.0, 0.7)):
        ...     ev.note(loc(x), s, step=0)
        >>> best = ev.best()
        >>> float(best.xy[0]), best.support
        (0.0, 2)
    """

    def __init__(self, config: EvidenceConfig | None = None) -> None:
        self.config = config if config is not None else EvidenceConfig()
        self.reset()

    def reset(self) -> None:
        """New episode."""
        self.sightings: list[GoalSighting] = []
        """Every noted registration, in order."""

    def note(self, localization: LocalizationResult, s_conf: float, step: int) -> None:
        """Remember an accepted localization (ignored without a finite goal pose)."""
        pose = localization.goal_world_from_cam
        if pose is None or not np.all(np.isfinite(pose)) or not math.isfinite(s_conf):
            return
        self.sightings.append(GoalSighting(localization, float(s_conf), int(step)))

    def best(self) -> GoalSighting | None:
        """The best-supported registration (None: none, or off, or too little support)."""
        cfg = self.config
        if not cfg.enabled or not self.sightings:
            return None
        xy = np.array([s.xy for s in self.sightings])
        dist = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
        support = (dist <= cfg.cluster_radius_m).sum(axis=1)
        keys = [(int(support[i]), s.s_conf, s.step) for i, s in enumerate(self.sightings)]
        i = max(range(len(keys)), key=keys.__getitem__)
        if support[i] < cfg.min_support:
            return None
        s = self.sightings[i]
        return GoalSighting(s.localization, s.s_conf, s.step, support=int(support[i]))
