"""Gymnasium wrapper around any :class:`~anyimagenav.sim.base.Simulator` (extra ``gym``).

``make_gym_env(sim, episodes)`` returns a ``gymnasium.Env``:
``reset(seed=..., options=...) -> (obs, info)`` and
``step(action) -> (obs, reward, terminated, truncated, info)``.

Observations are a dict: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32
metres (0 = invalid), ``world_from_cam`` (4, 4) float64 and ``goal`` (the goal
image, resized to the first episode's goal size so the space stays fixed).
Actions are ``Discrete(6)`` indices of :class:`~anyimagenav.actions.DiscreteAction`,
or with ``continuous=True`` a ``Box`` ``(forward_m, turn_rad)`` for
:class:`~anyimagenav.actions.MoveBy` plus a stop flag (``> 0.5`` stops).

Reward (habitat-lab's ImageNav / PointNav form): the decrease in geodesic
distance to the goal, minus ``slack_reward`` per step, plus
``success_reward`` when STOP is called within the success distance.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.actions import DiscreteAction, MoveBy
from anyimagenav.errors import ConfigError
from anyimagenav.sim.base import Simulator
from anyimagenav.sim.episode import ImageNavEpisode

__all__ = ["make_gym_env"]


def make_gym_env(
    sim: Simulator,
    episodes: Sequence[ImageNavEpisode],
    *,
    continuous: bool = False,
    success_reward: float = 2.5,
    slack_reward: float = -0.01,
) -> Any:
    """Wrap ``sim`` and a list of episodes as a ``gymnasium.Env``.

    Args:
        sim: Any simulator (built-in, Habitat, a robot bridge).
        episodes: Episodes to draw from; ``reset(options={"episode_index": k})``
            picks one, otherwise they are drawn with the reset seed's generator.
        continuous: Use the continuous ``MoveBy`` action space.
        success_reward: Bonus for a successful STOP.
        slack_reward: Per-step reward (negative: a time penalty).

    Raises:
        MissingDependencyError: gymnasium is not installed (``pip install 'anyimagenav[gym]'``).
        ConfigError: No episodes.
    """
    if not episodes:
        raise ConfigError("make_gym_env: episodes must not be empty")
    env_cls = _env_class()
    return env_cls(sim, list(episodes), continuous, float(success_reward), float(slack_reward))


@functools.cache
def _env_class() -> type:
    gym = require("gymnasium", extra="gym", purpose="the Gymnasium wrapper")
    spaces = gym.spaces

    class ImageNavEnv(gym.Env):  # type: ignore[misc, name-defined]
        """ImageNav as a Gymnasium environment (see :func:`make_gym_env`)."""

        metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"]}

        def __init__(
            self,
            sim: Simulator,
            episodes: list[ImageNavEpisode],
            continuous: bool,
            success_reward: float,
            slack_reward: float,
        ) -> None:
            self.sim = sim
            self.episodes = episodes
            self.continuous = continuous
            self.success_reward = success_reward
            self.slack_reward = slack_reward
            self.render_mode = "rgb_array"
            obs = sim.reset(episodes[0])
            goal = sim.goal_image()
            self._goal_hw = goal.rgb.shape[:2]
            h, w = obs.rgb.shape[:2]
            self.observation_space = spaces.Dict(
                {
                    "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
                    # Finite bounds (gymnasium warns on infinite ones): 1 km depth, 1000 km poses.
                    "depth": spaces.Box(0.0, 1000.0, (h, w), np.float32),
                    "world_from_cam": spaces.Box(-1e6, 1e6, (4, 4), np.float64),
                    "goal": spaces.Box(0, 255, (*self._goal_hw, 3), np.uint8),
                }
            )
            if continuous:
                self.action_space = spaces.Box(
                    np.array([-1.0, -math.pi, 0.0], np.float32),
                    np.array([1.0, math.pi, 1.0], np.float32),
                )
            else:
                self.action_space = spaces.Discrete(len(DiscreteAction))
            self._episode = episodes[0]
            self._last_obs = obs
            self._dist = math.inf
            self._steps = 0

        def _goal_rgb(self) -> NDArray[np.uint8]:
            img = self.sim.goal_image().rgb
            if img.shape[:2] != self._goal_hw:
                cv2 = require("cv2", extra="core", purpose="goal image resizing")
                img = cv2.resize(
                    img, (self._goal_hw[1], self._goal_hw[0]), interpolation=cv2.INTER_AREA
                )
            return np.array(img, dtype=np.uint8)  # a fresh copy per call (gymnasium's rule)

        def _obs(self, o: Any) -> dict[str, Any]:
            self._last_obs = o
            return {
                "rgb": o.rgb,
                "depth": o.depth_m,
                "world_from_cam": o.world_from_cam,
                "goal": self._goal_rgb(),
            }

        def _distance(self) -> float:
            xy = self.sim.agent_world_from_cam()[:2, 3]
            return float(self.sim.geodesic_distance_m(xy, self._episode.goal_xyz[:2]))

        def reset(
            self, *, seed: int | None = None, options: dict[str, Any] | None = None
        ) -> tuple[dict[str, Any], dict[str, Any]]:
            super().reset(seed=seed)
            opts = options or {}
            if "episode" in opts:
                ep = opts["episode"]
            elif "episode_index" in opts:
                ep = self.episodes[int(opts["episode_index"])]
            else:
                ep = self.episodes[int(self.np_random.integers(len(self.episodes)))]
            self._episode = ep
            o = self.sim.reset(ep)
            self._dist = self._distance()
            self._steps = 0
            return self._obs(o), {"episode_id": ep.episode_id, "distance_to_goal": self._dist}

        def _to_action(self, action: Any) -> DiscreteAction | MoveBy:
            if self.continuous:
                a = np.asarray(action, dtype=np.float64).reshape(-1)
                if a.shape != (3,) or not np.all(np.isfinite(a)):
                    raise ConfigError(f"continuous action must be 3 finite numbers, got {action!r}")
                if a[2] > 0.5:
                    return DiscreteAction.STOP
                return MoveBy(forward_m=float(a[0]), turn_rad=float(a[1]))
            try:
                return DiscreteAction(int(action))
            except (ValueError, TypeError) as exc:
                raise ConfigError(f"discrete action must be an index 0..5, got {action!r}") from exc

        def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
            act = self._to_action(action)
            o = self.sim.step(act)
            self._steps += 1
            dist = self._distance()
            reward = (
                self._dist - dist if math.isfinite(dist) and math.isfinite(self._dist) else 0.0
            ) + self.slack_reward
            self._dist = dist
            terminated = act is DiscreteAction.STOP
            xy = self.sim.agent_world_from_cam()[:2, 3]
            eps_pos = float(np.hypot(*(xy - self._episode.goal_xyz[:2])))
            success = terminated and eps_pos <= self._episode.settings.success_distance_m
            if success:
                reward += self.success_reward
            truncated = not terminated and self._steps >= self._episode.settings.max_steps
            info = {
                "episode_id": self._episode.episode_id,
                "distance_to_goal": dist,
                "eps_pos_m": eps_pos,
                "success": success,
                "collided": o.collided,
            }
            return self._obs(o), float(reward), terminated, truncated, info

        def render(self) -> NDArray[np.uint8]:
            out: NDArray[np.uint8] = self._last_obs.rgb
            return out

    return ImageNavEnv
