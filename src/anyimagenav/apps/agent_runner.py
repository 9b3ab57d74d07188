"""The default episode runner: the reference agent in the built-in simulator.

A composition (the ``apps`` layer): it builds agents and simulators from a JSON
run configuration, runs them through :func:`anyimagenav.eval.episode.run_episode`
and, with ``--rerun``, hands a rerun logging callback to the simulator wrapper.

:class:`AgentEpisodeRunner` is what ``anyimagenav eval`` runs per episode. One
instance lives in each worker; it keeps the last few scenes it built (procedural
scenes take seconds to generate) and builds a fresh simulator and a fresh agent
for every episode, so no state leaks from one episode to the next and results do
not depend on which worker ran what, or in which order.

The run configuration (JSON) is turned into typed configs here:

- ``config["task"]``: the episode set's task settings (sensor, action space and
  step sizes, success distance, step budget; see
  :mod:`anyimagenav.eval.sim_episodes`),
- ``config["agent"]``: :class:`~anyimagenav.agent.AgentConfig` overrides,
- ``config["sim"]``: :class:`~anyimagenav.sim.SimConfig` overrides (``"noise"`` takes a
  level name or an object, see :func:`~anyimagenav.sim.noise_config_from`, and wins over
  the task settings' ``"noise"``),
- ``config["rerun"]["dir"]``: write one rerun recording per episode there,
- ``config["funnel"]``: compute the ground-truth failure funnel of every episode
  (:mod:`anyimagenav.apps.funnel`) and store it in the record's
  ``extra["funnel"]``; the value is a dict of :class:`~anyimagenav.apps.funnel.FunnelConfig`
  overrides (``{}`` for the defaults); absent or null: not computed.

An episode record may carry its own task settings under ``"settings"`` (the
generalization suite's per-scene camera height, Instance ImageNav's step
budget): they are applied on top of ``config["task"]`` for that episode.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from anyimagenav.actions import AgentAction
from anyimagenav.agent import AgentConfig, AnyImageNavAgent, action_to_str
from anyimagenav.apps.funnel import FunnelConfig, PoseLog, episode_funnel
from anyimagenav.errors import ConfigError
from anyimagenav.eval.episode import ExplainedAgent, run_episode
from anyimagenav.eval.sim_episodes import DEFAULT_SETTINGS, episode_from_record
from anyimagenav.exploration import FrontierScorerConfig
from anyimagenav.mapping.relevance import RelevanceGateConfig, RelevanceMapConfig
from anyimagenav.overrides import apply_overrides, nest_dotted
from anyimagenav.sim import (
    MeshSimulator,
    Scene,
    SimConfig,
    Simulator,
    noise_config_from,
    scene_from_ref,
)
from anyimagenav.sim.raycast import RaycastRenderer
from anyimagenav.types import Observation
from anyimagenav.viz.bev import render_bev
from anyimagenav.viz.frames import agent_bev_layers, state_lines
from anyimagenav.viz.recorder import RecordingSimulator
from anyimagenav.viz.rerun_log import RerunLogger

__all__ = ["AgentEpisodeRunner", "build_configs", "episode_config"]

_SCENE_CACHE_SIZE = 2

# AgentConfig fields whose default is None ("the component's defaults").
_DEFAULT_TYPES: dict[str, Any] = {
    "relevance": RelevanceMapConfig,
    "gate": RelevanceGateConfig,
    "scorer": FrontierScorerConfig,
}


def build_configs(config: Mapping[str, Any]) -> tuple[AgentConfig, SimConfig, dict[str, Any]]:
    """``(AgentConfig, SimConfig, task settings)`` from a run configuration.

    Task settings come first (the simulator's sensor and step sizes, and the
    agent's matching action space, budget and body radius, taken from the simulated
    body), then the explicit ``agent`` and ``sim`` overrides. The simulator's noise comes from ``sim.noise`` if given, else
    from the task settings' ``noise`` (a level name such as ``"standard"``, or an object;
    absent: clean).

    Raises:
        ConfigError: Unknown keys or invalid values (the message names the key).
    """
    task = {**DEFAULT_SETTINGS, **dict(config.get("task") or {})}
    sim_base = {
        "sensor": dict(task.get("sensor") or {}),
        "forward_step_m": float(task["forward_step_m"]),
        "turn_deg": float(task["turn_deg"]),
        "look_deg": float(task.get("look_deg", 30.0)),
    }
    sim_over = nest_dotted(dict(config.get("sim") or {}))
    if "noise" in sim_over:
        noise = noise_config_from(sim_over.pop("noise"), "sim.noise")
    else:
        noise = noise_config_from(task.get("noise"), "task.noise")
    sim_cfg = apply_overrides(SimConfig(), sim_base, prefix="task")
    sim_cfg = apply_overrides(sim_cfg, sim_over, prefix="sim")
    sim_cfg = dataclasses.replace(sim_cfg, noise=noise)
    agent_base = {
        "actions": {
            "mode": str(task["action_space"]),
            "forward_step_m": sim_cfg.forward_step_m,
            "turn_deg": sim_cfg.turn_deg,
            "max_forward_m": sim_cfg.max_forward_m,
            "max_turn_deg": sim_cfg.max_turn_deg,
        },
        "max_steps": int(task["max_steps"]),
        # One body: the agent plans for the body the simulator moves.
        "body_radius_m": sim_cfg.body.radius_m,
    }
    types = _DEFAULT_TYPES
    agent_cfg = apply_overrides(AgentConfig(), agent_base, prefix="task", default_types=types)
    agent_cfg = apply_overrides(
        agent_cfg, dict(config.get("agent") or {}), prefix="agent", default_types=types
    )
    return agent_cfg, sim_cfg, task


def episode_config(config: Mapping[str, Any], episode: Mapping[str, Any]) -> dict[str, Any]:
    """The run configuration for one episode: its own ``"settings"`` over ``config["task"]``.

    The ``sensor`` dict is merged key by key; other keys replace the run's.

    Raises:
        ConfigError: The record's ``"settings"`` (or its ``sensor``) is not a dict.
    """
    own = episode.get("settings")
    if own is None:
        return dict(config)
    if not isinstance(own, Mapping):
        raise ConfigError(
            f"episode {episode.get('episode_id')!r}: 'settings' must be a dict, got {own!r}"
        )
    task = dict(config.get("task") or {})
    for key, value in own.items():
        if key == "sensor":
            if not isinstance(value, Mapping):
                raise ConfigError(
                    f"episode {episode.get('episode_id')!r}: settings.sensor must be a dict"
                )
            task["sensor"] = {**dict(task.get("sensor") or {}), **dict(value)}
        else:
            task[key] = value
    return {**dict(config), "task": task}


def _finite_or_none(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class AgentEpisodeRunner:
    """``runner(episode_record, config, seed) -> result`` with the reference agent."""

    def __init__(self) -> None:
        self._scenes: OrderedDict[str, Scene] = OrderedDict()
        # Ray-cast threads: all cores in a serial run, one per process/Ray worker.
        self._sim_threads = int(os.environ.get("ANYIMAGENAV_SIM_THREADS", "0") or 0)

    def preflight(self, config: Mapping[str, Any]) -> None:
        """Build the configs and an agent once, so bad settings fail before the run.

        Raises:
            ConfigError: Unknown or invalid config keys.
            MissingDependencyError: A backend's package is missing.
            BackendError: A backend cannot be built (e.g. no local weights).
        """
        agent_cfg, _, _ = build_configs(config)
        AnyImageNavAgent(agent_cfg)
        _funnel_config(config)
        if (config.get("rerun") or {}).get("dir"):
            from anyimagenav._optional import require

            require("rerun", extra="viz", purpose="rerun logging (--rerun)")

    def _scene(self, ref: Mapping[str, Any]) -> Scene:
        key = json.dumps(dict(ref), sort_keys=True)
        if key in self._scenes:
            self._scenes.move_to_end(key)
            return self._scenes[key]
        scene = scene_from_ref(dict(ref))
        self._scenes[key] = scene
        while len(self._scenes) > _SCENE_CACHE_SIZE:
            self._scenes.popitem(last=False)
        return scene

    def __call__(
        self, episode: Mapping[str, Any], config: Mapping[str, Any], seed: int
    ) -> dict[str, Any]:
        """Run one episode and return its result fields."""
        from anyimagenav.agent import AnyImageNavAgent

        config = episode_config(config, episode)
        agent_cfg, sim_cfg, task = build_configs(config)
        ep = episode_from_record(episode)
        scene = self._scene(episode["episode"]["scene"])
        # The simulator derives its per-episode noise from (seed, episode id) itself;
        # ours already depends on both.
        sim_cfg = apply_overrides(sim_cfg, {"seed": int(seed) % (2**31)}, prefix="sim")
        sim: Simulator = MeshSimulator(scene, sim_cfg, nthreads=self._sim_threads)
        agent = AnyImageNavAgent(agent_cfg)
        logger: RerunLogger | None = None
        rerun_dir = (config.get("rerun") or {}).get("dir")
        if rerun_dir:
            sim, logger = _with_rerun(sim, agent, Path(rerun_dir) / f"{ep.episode_id}.rrd")
        funnel_cfg = _funnel_config(config)
        pose_log: PoseLog | None = None
        if funnel_cfg is not None:
            sim = pose_log = PoseLog(sim)
        try:
            result = run_episode(
                sim,
                ep,
                agent,
                success_distance_m=float(
                    task.get("success_distance_m", ep.settings.success_distance_m)
                ),
                max_steps=int(task.get("max_steps", ep.settings.max_steps)),
            )
        finally:
            if logger is not None:
                logger.close()
        rec = result.to_record()
        metrics = {k: _finite_or_none(v) for k, v in rec.pop("metrics").items()}
        metrics["geodesic_distance_m"] = _finite_or_none(rec.pop("geodesic_distance_m", None))
        rec.pop("difficulty", None)
        if pose_log is not None and funnel_cfg is not None:
            rec["funnel"] = episode_funnel(
                agent,
                pose_log.poses,
                RaycastRenderer(scene, nthreads=self._sim_threads),
                pose_log.goal_image(),
                sim_cfg.sensor.intrinsics,
                success=result.success,
                success_distance_m=result.success_distance_m,
                final_estimate_error_m=result.estimate_error_m,
                config=funnel_cfg,
            )
        return {
            "metrics": metrics,
            "failure": rec.pop("failure"),
            "geometry_calls": rec.pop("geometry_calls"),
            "steps": rec.pop("steps"),
            "extra": {k: _finite_or_none(v) for k, v in rec.items()},
        }


def _funnel_config(config: Mapping[str, Any]) -> FunnelConfig | None:
    spec = config.get("funnel")
    if spec is None or spec is False:
        return None
    if spec is True:
        return FunnelConfig()
    if not isinstance(spec, Mapping):
        raise ConfigError(f"config['funnel'] must be a dict of FunnelConfig fields, got {spec!r}")
    return apply_overrides(FunnelConfig(), dict(spec), prefix="funnel")


def _with_rerun(
    sim: Simulator, agent: AnyImageNavAgent, path: Path
) -> tuple[Simulator, RerunLogger]:
    # Rerun logging is a step callback around the simulator: the episode loop (eval)
    # never knows it is there.
    logger = RerunLogger(path)
    state: dict[str, Any] = {"goal_logged": False}
    explained: ExplainedAgent = agent  # what run_episode reads of it, checked statically

    def on_step(obs: Observation, action: AgentAction) -> None:
        goal = sim.goal_image()
        if not state["goal_logged"]:
            logger.log_goal(goal.rgb, goal.world_from_cam_gt)
            state["goal_logged"] = True
        layers = agent_bev_layers(
            agent,
            agent_world_from_cam=obs.world_from_cam,
            goal_world_from_cam=goal.world_from_cam_gt,
            path_xy=wrapped.trajectory_xy,
        )
        est = explained.estimate
        logger.log_step(
            obs.step,
            obs,
            state_text="  ".join(state_lines(agent, action_to_str(action), goal.world_from_cam_gt)),
            bev_rgb=None if layers is None else render_bev(layers, size_px=320),
            estimate_world_from_cam=None if est is None else est.world_from_cam,
        )

    wrapped = RecordingSimulator(sim, on_step)
    return wrapped, logger
