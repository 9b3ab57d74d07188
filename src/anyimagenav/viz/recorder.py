"""Watch an episode as it runs: a simulator wrapper that reports every step.

:class:`RecordingSimulator` wraps any :class:`~anyimagenav.sim.base.Simulator`
and calls ``on_step(observation, action)`` with the observation the agent acted
on and the action it chose, just before the action is applied, so videos and
rerun logs can be made around :func:`anyimagenav.eval.episode.run_episode` without
changing it. The ground-truth accessors pass straight through.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav.actions import AgentAction
from anyimagenav.sim.base import GoalImage, Simulator
from anyimagenav.types import Observation

__all__ = ["RecordingSimulator"]

StepCallback = Callable[[Observation, AgentAction], None]


class RecordingSimulator:
    """A :class:`Simulator` that reports each step to ``on_step`` before applying it.

    Args:
        sim: The simulator to wrap.
        on_step: ``on_step(observation, action)``; exceptions propagate.
    """

    def __init__(self, sim: Simulator, on_step: StepCallback) -> None:
        self.sim = sim
        self.on_step = on_step
        self.last_observation: Observation | None = None
        """The newest observation (the one the agent will act on next)."""
        self.trajectory_xy: list[tuple[float, float]] = []
        """Ground-truth agent camera positions after reset and after each step."""

    def _track(self) -> None:
        p = self.sim.agent_world_from_cam()
        self.trajectory_xy.append((float(p[0, 3]), float(p[1, 3])))

    def reset(self, episode: Any) -> Observation:
        """Reset the wrapped simulator to ``episode``."""
        obs = self.sim.reset(episode)
        self.last_observation = obs
        self.trajectory_xy = []
        self._track()
        return obs

    def step(self, action: AgentAction) -> Observation:
        """Report ``(last observation, action)``, then apply ``action``."""
        if self.last_observation is not None:
            self.on_step(self.last_observation, action)
        obs = self.sim.step(action)
        self.last_observation = obs
        self._track()
        return obs

    def goal_image(self) -> GoalImage:
        """The wrapped simulator's goal image."""
        return self.sim.goal_image()

    def agent_world_from_cam(self) -> NDArray[np.float64]:
        """Ground-truth agent camera pose."""
        return self.sim.agent_world_from_cam()

    def geodesic_distance_m(self, a_xy: ArrayLike, b_xy: ArrayLike) -> float:
        """Ground-truth geodesic distance."""
        return self.sim.geodesic_distance_m(a_xy, b_xy)

    def is_navigable(self, xy: ArrayLike) -> bool:
        """Ground-truth navigability."""
        return self.sim.is_navigable(xy)
