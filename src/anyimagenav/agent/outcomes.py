"""What the reference agent reports (why it stopped, the goal it pursues) and its input.

:class:`StopReason` is a ``str`` enum so records and JSON keep the plain value
(``"aligned"``, ``"stuck"``...) while code compares members.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from typing import Any

import numpy as np

from anyimagenav.errors import ShapeError
from anyimagenav.navigation.target import GoalEstimate, heading_of
from anyimagenav.types import Observation

__all__ = ["GoalEstimate", "StopReason", "as_observation", "heading_of"]


class StopReason(str, enum.Enum):
    """Why the agent called STOP (the value is what records and JSON hold)."""

    ALIGNED = "aligned"
    """At the estimate, heading aligned (and the arrival check passed or did not run)."""
    ALIGNED_UNCONFIRMED = "aligned (unconfirmed: backend fault)"
    """At the estimate, but the arrival check's backend call faulted."""
    STEP_BUDGET = "step budget"
    """``AgentConfig.max_steps`` reached."""
    STUCK = "stuck"
    """Recoveries exhausted, or nothing left to explore after being stuck."""
    NOTHING_TO_EXPLORE = "nothing to explore"
    """No frontier and no place left to revisit (and no registration to fall back on)."""
    BEST_ESTIMATE = "best estimate (nothing left to explore)"
    """Nothing left to explore: stopped at the best-supported registration of the
    episode, unconfirmed (:class:`~anyimagenav.navigation.evidence.GoalEvidence`)."""

    def __str__(self) -> str:
        return str(self.value)


def as_observation(obs: Observation | Mapping[str, Any], step: int) -> Observation:
    """An :class:`~anyimagenav.types.Observation` from itself or a robot's mapping.

    Raises:
        ShapeError: Neither, or a mapping without rgb, depth, world_from_cam, intrinsics.
    """
    if isinstance(obs, Observation):
        return obs
    if isinstance(obs, Mapping):
        try:
            depth = obs["depth_m"] if "depth_m" in obs else obs["depth"]
            depth = np.asarray(depth, dtype=np.float32)
            if depth.ndim == 3 and depth.shape[2] == 1:
                depth = depth[..., 0]
            return Observation(
                rgb=np.asarray(obs["rgb"]),
                depth_m=depth,
                world_from_cam=np.asarray(obs["world_from_cam"], dtype=np.float64),
                intrinsics=obs["intrinsics"],
                step=int(obs.get("step", step)),
                collided=bool(obs.get("collided", False)),
            )
        except KeyError as exc:
            raise ShapeError(
                "observation",
                "a mapping with rgb, depth, world_from_cam, intrinsics",
                f"missing {exc}",
            ) from exc
    raise ShapeError("observation", "an Observation or a mapping", type(obs).__name__)
