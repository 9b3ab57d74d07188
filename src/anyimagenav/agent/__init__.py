"""The reference agent: every component composed into the paper's cascade.

:class:`AnyImageNavAgent` has habitat-lab's ``reset()`` / ``act(observation)``
shape (:class:`anyimagenav.types.Agent`); :class:`HabitatAgentAdapter` drops it into
``habitat.Benchmark``; :func:`anyimagenav.eval.episode.run_episode` runs and scores it
in any simulator. Importing this package loads no evaluation or simulator code.
"""

from anyimagenav.agent.agent import AnyImageNavAgent
from anyimagenav.agent.config import (
    ActionConfig,
    AgentConfig,
    ApproachConfig,
    BackendsConfig,
    CascadeConfig,
    ExploreConfig,
    StuckConfig,
    TargetPlacementConfig,
)
from anyimagenav.agent.habitat import (
    HabitatAdapterConfig,
    HabitatAgentAdapter,
    habitat_action,
    pose_from_gps_compass,
)
from anyimagenav.agent.outcomes import GoalEstimate, StopReason
from anyimagenav.agent.trace import NavState, StepRecord, action_to_str

__all__ = [
    "ActionConfig",
    "AgentConfig",
    "AnyImageNavAgent",
    "ApproachConfig",
    "BackendsConfig",
    "CascadeConfig",
    "ExploreConfig",
    "GoalEstimate",
    "HabitatAdapterConfig",
    "HabitatAgentAdapter",
    "NavState",
    "StepRecord",
    "StopReason",
    "StuckConfig",
    "TargetPlacementConfig",
    "action_to_str",
    "habitat_action",
    "pose_from_gps_compass",
]
