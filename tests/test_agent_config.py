"""One source of truth per setting: presets from Python, the body radius, the short window."""

from __future__ import annotations

import dataclasses

import pytest

from anyimagenav.agent import AgentConfig, AnyImageNavAgent
from anyimagenav.errors import ConfigError
from anyimagenav.localization import GeometryVerifierConfig
from anyimagenav.mapping import OccupancyMapConfig
from anyimagenav.planning import SafeFMMPlannerConfig


def test_presets_from_python() -> None:
    cfg = AgentConfig.from_preset("weightfree")
    assert cfg.cascade.gate_always_open and cfg.cascade.verify_cooldown_steps == 1
    assert cfg.verifier == AgentConfig().verifier  # nothing else changes
    assert AgentConfig.from_preset("default") == AgentConfig()
    assert AgentConfig.from_preset("continuous").actions.mode == "continuous"
    assert AgentConfig.from_preset("short_mem_6").keyframes.short_m == 6
    assert AgentConfig.from_preset("tau_015").verifier.tau == 0.15
    with pytest.raises(ConfigError, match="weightfree"):  # the message lists the names
        AgentConfig.from_preset("weighfree")


def test_eval_reads_the_same_preset_table() -> None:
    from anyimagenav.agent import presets as agent_presets
    from anyimagenav.apps.agent_runner import build_configs
    from anyimagenav.eval import presets as eval_presets

    assert eval_presets.PRESETS is agent_presets.PRESETS
    assert eval_presets.ABLATIONS is agent_presets.ABLATIONS
    agent_cfg, _, _ = build_configs(eval_presets.resolve_config("weightfree"))
    assert agent_cfg.cascade == AgentConfig.from_preset("weightfree").cascade


def test_body_radius_is_one_setting_passed_down() -> None:
    cfg = AgentConfig(body_radius_m=0.25)
    assert cfg.occupancy_config().agent_radius_m == 0.25
    assert cfg.planner_config().agent_radius_m == 0.25
    agent = AnyImageNavAgent(cfg)
    assert agent.occupancy.config.agent_radius_m == 0.25
    assert agent.planner.config.agent_radius_m == 0.25
    assert agent.costmap.blocked.body_radius_m == 0.25
    # A copy may repeat it; a different copy is an error naming the one setting.
    AgentConfig(body_radius_m=0.25, occupancy=OccupancyMapConfig(agent_radius_m=0.25))
    with pytest.raises(ConfigError, match="body_radius_m"):
        AgentConfig(occupancy=OccupancyMapConfig(agent_radius_m=0.3))
    with pytest.raises(ConfigError, match="body_radius_m"):
        AgentConfig(planner=SafeFMMPlannerConfig(agent_radius_m=0.2))
    with pytest.raises(ConfigError):  # the safe planner needs body < safe radius (0.5 m)
        AgentConfig(body_radius_m=0.6)
    with pytest.raises(ConfigError, match="body_radius_m"):
        AgentConfig(body_radius_m=0.0)
    # Changing the body twice is fine (the copies are never written back).
    twice = dataclasses.replace(dataclasses.replace(cfg, body_radius_m=0.2), body_radius_m=0.3)
    assert twice.planner_config().agent_radius_m == 0.3


def test_short_window_size_is_one_setting() -> None:
    # The verifier uses the window it is given; its size lives in KeyframeMemoryConfig only.
    assert "m" not in {f.name for f in dataclasses.fields(GeometryVerifierConfig)}
    from anyimagenav.localization import KeyframeMemoryConfig

    agent = AnyImageNavAgent(AgentConfig(keyframes=KeyframeMemoryConfig(short_m=2)))
    assert agent.memory.config.short_m == 2


def test_long_window_judged_by_the_localizers_aligner() -> None:
    agent = AnyImageNavAgent(AgentConfig())
    assert agent.memory.alignment is agent.localizer.aligner.config


def test_safe_planner_turns_like_the_action_space() -> None:
    """With 10 degree turns the safe planner must plan 10 degree turns, not its 30 degree default."""
    import math

    import numpy as np

    from anyimagenav.actions import DiscreteAction
    from anyimagenav.agent import ActionConfig
    from anyimagenav.mapping import GridSpec

    agent = AnyImageNavAgent(AgentConfig(actions=ActionConfig(turn_deg=10.0)))
    assert agent.planner.config.turn_angle_deg == 10.0
    assert AgentConfig(actions=ActionConfig(turn_deg=10.0)).planner_config().turn_angle_deg == 10.0
    # A target 12 degrees to the left, 2 m away on an empty grid: within half a 30 degree
    # turn (drive on) but beyond half a 10 degree turn (turn first).
    spec = GridSpec(origin_xy_m=(-3.0, -3.0), cell_m=0.05, shape=(120, 120))
    target = 2.0 * np.array([math.cos(math.radians(12.0)), math.sin(math.radians(12.0))])
    res = agent.planner.plan(np.zeros(spec.shape, bool), spec, np.zeros(2), 0.0, target)
    assert res.ok and res.action is DiscreteAction.TURN_LEFT
    default = AnyImageNavAgent(AgentConfig())
    res30 = default.planner.plan(np.zeros(spec.shape, bool), spec, np.zeros(2), 0.0, target)
    assert res30.ok and res30.action is DiscreteAction.MOVE_FORWARD
    # A different copy of the turn angle is an error naming the one setting.
    with pytest.raises(ConfigError, match="turn_deg"):
        AgentConfig(
            actions=ActionConfig(turn_deg=10.0), planner=SafeFMMPlannerConfig(turn_angle_deg=20.0)
        )


def test_the_evaluated_agent_plans_for_the_simulated_body() -> None:
    from anyimagenav.apps.agent_runner import build_configs

    agent_cfg, sim_cfg, _ = build_configs({"sim": {"body.radius_m": 0.25}})
    assert sim_cfg.body.radius_m == 0.25
    assert agent_cfg.body_radius_m == 0.25
    assert agent_cfg.planner_config().agent_radius_m == 0.25
    default_agent, default_sim, _ = build_configs({})
    assert default_agent.body_radius_m == default_sim.body.radius_m == 0.18
    # An explicit agent setting still wins (a robot that plans with extra margin).
    margin, _, _ = build_configs({"agent": {"body_radius_m": 0.22}})
    assert margin.body_radius_m == 0.22


def test_the_agents_call_budget_follows_its_step_budget() -> None:
    from anyimagenav.agent import AnyImageNavAgent
    from anyimagenav.navigation import CascadeConfig

    for steps, budget in ((300, 150), (500, 200), (1000, 400)):
        agent = AnyImageNavAgent(AgentConfig(max_steps=steps))
        assert agent.guard.config.max_geometry_calls == budget
        assert agent.cascade.config.max_geometry_calls == budget  # the same guard's
    fixed = AgentConfig(max_steps=1000, cascade=CascadeConfig(max_geometry_calls=150))
    assert AnyImageNavAgent(fixed).guard.config.max_geometry_calls == 150
