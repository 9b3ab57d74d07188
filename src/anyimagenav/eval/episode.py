"""Run any agent through one episode of a simulator and score it.

:func:`run_episode` is the loop every evaluation uses: reset the simulator and
the agent, step until the agent says STOP or the step budget runs out, then
compute the paper's metrics (:mod:`anyimagenav.eval.metrics`) from the
simulator's ground truth. The agent is anything with ``reset`` / ``act``
(:class:`~anyimagenav.types.Agent`); an agent that also explains itself
(:class:`ExplainedAgent`, as the reference agent does) gets its failure labelled
from its trace (:func:`failure_label`) and its backend calls counted. The
ground-truth accessors are read here, by the evaluator, never by the agent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from anyimagenav.actions import DiscreteAction
from anyimagenav.agent.outcomes import StopReason
from anyimagenav.errors import ConfigError
from anyimagenav.eval import metrics
from anyimagenav.geometry.transforms import yaw_of
from anyimagenav.types import Agent

if TYPE_CHECKING:
    from anyimagenav.sim.base import Simulator

__all__ = [
    "UNEXPLAINED",
    "EpisodeResult",
    "EstimateView",
    "ExplainedAgent",
    "TraceStep",
    "failure_label",
    "run_episode",
]

UNEXPLAINED: str = "other"
"""The failure label of an agent that does not explain itself (see :class:`ExplainedAgent`)."""


class EstimateView(Protocol):
    """The parts of an agent's goal estimate that the evaluator reads."""

    @property
    def world_from_cam(self) -> NDArray[np.float64]:
        """(4, 4) estimated goal camera pose."""
        ...

    @property
    def yaw_rad(self) -> float:
        """Estimated goal heading."""
        ...


class TraceStep(Protocol):
    """The parts of one step of an agent's trace that :func:`failure_label` reads."""

    @property
    def agent_xy(self) -> tuple[float, float]:
        """Agent position at this step."""
        ...

    @property
    def verified(self) -> bool | None:
        """Verification decision this step (None: not run)."""
        ...

    @property
    def localized(self) -> bool | None:
        """Localization decision this step (None: not run)."""
        ...


@runtime_checkable
class ExplainedAgent(Agent, Protocol):
    """An :class:`~anyimagenav.types.Agent` that tells the evaluator what it did.

    :class:`~anyimagenav.agent.AnyImageNavAgent` is one. :func:`run_episode` labels the
    failure of such an agent from its trace and counts its backend calls; any other
    agent is scored on the paper's metrics alone (failure label ``"other"``).
    """

    @property
    def estimate(self) -> EstimateView | None:
        """The goal estimate being pursued (None before localization)."""
        ...

    @property
    def trace(self) -> Sequence[TraceStep]:
        """One record per ``act`` call of the current episode."""
        ...

    @property
    def stop_reason(self) -> str | None:
        """Why the agent stopped (a ``str`` enum such as
        :class:`~anyimagenav.agent.StopReason`; ``StopReason.STUCK`` when it gave up after
        its recoveries), None while it has not."""
        ...

    @property
    def was_stuck(self) -> bool:
        """Whether stuck recovery was ever triggered in this episode."""
        ...

    @property
    def geometry_calls(self) -> int:
        """Geometry-backend calls in the current episode."""
        ...

    @property
    def faults(self) -> int:
        """Backend faults survived in the current episode."""
        ...


@dataclass(slots=True)
class EpisodeResult:
    """Metrics and diagnostics of one episode."""

    episode_id: str
    """The episode's id."""
    difficulty: str | None
    """"easy" / "medium" / "hard" when the episode says."""
    success: bool
    """STOP called within ``success_distance_m`` of the goal (paper: 1.0 m)."""
    spl: float
    """Success weighted by path length."""
    eps_pos_m: float
    """Final 2-D position error."""
    eps_head_deg: float
    """Final heading error, degrees in [0, 180]."""
    stopped: bool
    """Whether the agent called STOP (vs. the simulator step limit)."""
    steps: int
    """Actions taken (STOP included)."""
    path_length_m: float
    """Summed 2-D step lengths of the agent (ground truth)."""
    geodesic_distance_m: float
    """Shortest start-to-goal path (ground truth), NaN when unknown."""
    geometry_calls: int
    """Geometry-backend calls made by the agent."""
    faults: int
    """Backend faults the agent survived."""
    failure: str | None
    """None on success, else one of the paper's failure modes (see :func:`failure_label`),
    or ``"other"`` for an agent that does not explain itself."""
    stop_reason: str
    """The agent's own account of why it stopped."""
    success_distance_m: float
    """The threshold used."""
    estimate_error_m: float | None = None
    """Final goal estimate's position error vs ground truth (None without an estimate)."""
    estimate_heading_error_deg: float | None = None
    """Final goal estimate's heading error (None without an estimate)."""
    wall_time_s: float = 0.0
    """Wall-clock time of the episode."""
    extras: dict[str, Any] = field(default_factory=dict)
    """Anything else a caller wants to keep."""

    def to_record(self) -> dict[str, Any]:
        """The JSON-able fields the evaluation harness stores per episode."""
        d = asdict(self)
        return {
            "metrics": {
                "success": float(self.success),
                "spl": self.spl,
                "eps_pos_m": self.eps_pos_m,
                "eps_head_deg": self.eps_head_deg,
                "path_length_m": self.path_length_m,
                "estimate_error_m": self.estimate_error_m,
                "estimate_heading_error_deg": self.estimate_heading_error_deg,
            },
            "failure": self.failure,
            "geometry_calls": self.geometry_calls,
            "steps": self.steps,
            "difficulty": self.difficulty,
            "stop_reason": self.stop_reason,
            "faults": self.faults,
            "stopped": self.stopped,
            "geodesic_distance_m": d["geodesic_distance_m"],
        }


def failure_label(
    agent: ExplainedAgent,
    goal_world_from_cam: np.ndarray,
    *,
    success: bool,
    success_distance_m: float,
    near_goal_m: float = 1.5,
    premature_distance_m: float = 3.0,
) -> str | None:
    """Ground-truth failure mode of an episode, from the agent's trace.

    * ``None``: success.
    * ``premature_acceptance``: an estimate was accepted while the agent stood
      farther than ``premature_distance_m`` from the goal, and it was wrong (off
      by more than ``success_distance_m``).
    * ``wrong_pose``: an estimate accepted nearer the goal was wrong, or the
      estimate was right but the agent stopped off it.
    * ``stuck``: the agent gave up after exhausting its recoveries, or got
      stuck on the way to a correct estimate.
    * ``correct_region_rejected``: no estimate, although the agent verified
      within ``near_goal_m`` of the goal and was rejected there.
    * ``goal_not_found``: no estimate and never verified near the goal.
    """
    if success:
        return None
    goal_xy = goal_world_from_cam[:2, 3]
    est = agent.estimate
    accepted = [r for r in agent.trace if r.localized]
    if est is not None or accepted:
        first = accepted[0] if accepted else None
        est_err = (
            float(np.hypot(*(est.world_from_cam[:2, 3] - goal_xy))) if est is not None else math.inf
        )
        if est_err > success_distance_m:
            if (
                first is not None
                and float(np.hypot(*(np.asarray(first.agent_xy) - goal_xy))) > premature_distance_m
            ):
                return "premature_acceptance"
            return "wrong_pose"
        if agent.stop_reason == StopReason.STUCK or agent.was_stuck:
            return "stuck"
        return "wrong_pose"
    if agent.stop_reason == StopReason.STUCK:
        return "stuck"
    for r in agent.trace:
        if (
            r.verified is False
            and float(np.hypot(*(np.asarray(r.agent_xy) - goal_xy))) <= near_goal_m
        ):
            return "correct_region_rejected"
    return "goal_not_found"


def run_episode(
    sim: Simulator,
    episode: Any,
    agent: Agent,
    *,
    success_distance_m: float = 1.0,
    max_steps: int | None = None,
    give_goal_intrinsics: bool = True,
) -> EpisodeResult:
    """Run ``agent`` on ``episode`` in ``sim`` and score it.

    Args:
        sim: Any :class:`~anyimagenav.sim.base.Simulator`.
        episode: The simulator's episode object (``episode_id``, and optionally
            ``difficulty``, ``geodesic_distance_m``, ``start_xyz`` and
            ``settings.max_steps`` attributes are read).
        agent: Any :class:`~anyimagenav.types.Agent` (reset here); an
            :class:`ExplainedAgent` also gets its failure labelled and its calls counted.
        success_distance_m: Success threshold, explicit (the paper: 1.0 m).
        max_steps: Step limit of the loop; the episode's task budget
            (``episode.settings.max_steps``) when None.
        give_goal_intrinsics: Pass the goal camera's intrinsics to the agent
            (ImageNav goals share the agent's camera; False tests unknown intrinsics).

    Returns:
        The episode's metrics, failure label and counts.

    Raises:
        ConfigError: ``success_distance_m`` is not positive, or ``max_steps`` is None and
            the episode has no ``settings.max_steps``.
    """
    if not (math.isfinite(success_distance_m) and success_distance_m > 0):
        raise ConfigError(f"success_distance_m must be finite and > 0, got {success_distance_m}")
    t0 = time.perf_counter()
    limit = _step_limit(episode, max_steps)
    obs = sim.reset(episode)
    goal = sim.goal_image()
    agent.reset(goal.rgb, goal.intrinsics if give_goal_intrinsics else None)
    pose = sim.agent_world_from_cam()
    start_pose = pose
    path = 0.0
    steps = 0
    stopped = False
    while steps < limit:
        action = agent.act(obs)
        steps += 1
        if action is DiscreteAction.STOP:
            stopped = True
            break
        obs = sim.step(action)
        new_pose = sim.agent_world_from_cam()
        path += float(np.hypot(*(new_pose[:2, 3] - pose[:2, 3])))
        pose = new_pose
    gt = goal.world_from_cam_gt
    eps_pos = metrics.position_error_m(pose[:2, 3], gt[:2, 3])
    eps_head = metrics.heading_error_deg(yaw_of(pose), yaw_of(gt))
    ok = metrics.success(stopped, eps_pos, success_distance_m=success_distance_m)
    geo = getattr(episode, "geodesic_distance_m", None)
    geodesic = float(geo) if isinstance(geo, (int, float)) else math.nan
    if not math.isfinite(geodesic):
        try:
            geodesic = float(sim.geodesic_distance_m(_start_xy(episode, start_pose), gt[:2, 3]))
        except Exception:  # ground truth unavailable: SPL is then undefined (0)
            geodesic = math.nan
    spl = metrics.spl(ok, geodesic, path) if math.isfinite(geodesic) else 0.0
    est: EstimateView | None = None
    failure = None if ok else UNEXPLAINED
    calls = faults = 0
    reason = "STOP"
    if isinstance(agent, ExplainedAgent):
        est = agent.estimate
        failure = failure_label(agent, gt, success=ok, success_distance_m=success_distance_m)
        calls, faults = int(agent.geometry_calls), int(agent.faults)
        reason = str(agent.stop_reason) if agent.stop_reason is not None else "STOP"
    est_err = est_head = None
    if est is not None:
        est_err = metrics.position_error_m(est.world_from_cam[:2, 3], gt[:2, 3])
        est_head = metrics.heading_error_deg(est.yaw_rad, yaw_of(gt))
    diff = getattr(episode, "difficulty", None)
    return EpisodeResult(
        episode_id=str(getattr(episode, "episode_id", "")),
        difficulty=str(diff) if diff is not None else None,
        success=ok,
        spl=spl,
        eps_pos_m=eps_pos,
        eps_head_deg=eps_head,
        stopped=stopped,
        steps=steps,
        path_length_m=path,
        geodesic_distance_m=geodesic,
        geometry_calls=calls,
        faults=faults,
        failure=failure,
        stop_reason=reason if stopped else "simulator step limit",
        success_distance_m=success_distance_m,
        estimate_error_m=est_err,
        estimate_heading_error_deg=est_head,
        wall_time_s=time.perf_counter() - t0,
    )


def _step_limit(episode: Any, max_steps: int | None) -> int:
    if max_steps is not None:
        limit = int(max_steps)
    else:
        budget = getattr(getattr(episode, "settings", None), "max_steps", None)
        if not isinstance(budget, int):
            raise ConfigError(
                "max_steps: the episode carries no settings.max_steps; pass max_steps="
            )
        limit = budget
    if limit < 1:
        raise ConfigError(f"max_steps must be >= 1, got {limit}")
    return limit


def _start_xy(episode: Any, fallback_pose: np.ndarray) -> np.ndarray:
    # Our episodes carry ``start_xyz`` in our Z-up frame; anything else falls back to
    # where the simulator put the agent at reset.
    start = getattr(episode, "start_xyz", None)
    if start is None:
        return np.asarray(fallback_pose[:2, 3])
    return np.asarray(start, dtype=np.float64)[:2]
