"""Named run configurations: the default, the weight-free settings and the paper's ablation rows.

A preset is plain data, a run configuration::

    {"agent": {<AgentConfig overrides, nested or dotted>},
     "sim": {<SimConfig overrides>}}

From Python, ``AgentConfig.from_preset("weightfree")`` applies a preset's agent part;
``anyimagenav eval --config NAME`` takes the same names (:mod:`anyimagenav.eval.presets`
reads them from here), and ``anyimagenav ablate`` runs the ablation rows on the same
episodes (paper Table "Ablation study"). Each ablation preset changes one thing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from anyimagenav.errors import ConfigError, format_choices

__all__ = ["ABLATIONS", "PRESETS", "Preset", "agent_overrides"]


@dataclass(frozen=True, slots=True)
class Preset:
    """A named configuration change."""

    name: str
    """Short key, used on the command line and as the run directory name."""
    title: str
    """The paper's row title."""
    config: dict[str, Any] = field(default_factory=dict)
    """Overrides of the run configuration."""
    group: str = ""
    """Table section: "Frontier Exploration" or "Geometric Verification and Localization"."""


_EXPLORE = "Frontier Exploration ablations"
_GEOM = "Geometric Verification and Localization ablations"


_GATED = {"gate_always_open": False, "verify_cooldown_steps": 2}
"""The paper's relevance gate and cool-down, whatever the backend's cost."""


def _scorer(w_s: float, w_d: float, w_h: float, w_e: float) -> dict[str, Any]:
    # Eq. 5 weights; a single-factor row keeps one term and zeroes the others.
    return {"agent": {"scorer": {"w_s": w_s, "w_d": w_d, "w_h": w_h, "w_e": w_e}}}


ABLATIONS: tuple[Preset, ...] = (
    Preset("full", "Full AnyImageNav", {}, ""),
    Preset("s_only", "score with only relevance score S", _scorer(1.0, 0.0, 0.0, 0.0), _EXPLORE),
    Preset("d_only", "score with only geodesic distance D", _scorer(0.0, 1.0, 0.0, 0.0), _EXPLORE),
    Preset("e_only", "score with only information gain E", _scorer(0.0, 0.0, 0.0, 1.0), _EXPLORE),
    Preset(
        "plain_fmm",
        "w/o safe FMMPlanner (plain FMMPlanner)",
        {"agent": {"local_planner": "plain"}},
        _EXPLORE,
    ),
    Preset(
        "theta_0010",
        "relevance threshold theta = 0.0010",
        # A threshold only matters with the gate on (the default opens it for a cheap
        # backend), so the row turns it on.
        {"agent": {"gate": {"mode": "absolute", "absolute_theta": 0.0010}, "cascade": _GATED}},
        _EXPLORE,
    ),
    Preset(
        "theta_0018",
        "relevance threshold theta = 0.0018",
        # A threshold only matters with the gate on (the default opens it for a cheap
        # backend), so the row turns it on.
        {"agent": {"gate": {"mode": "absolute", "absolute_theta": 0.0018}, "cascade": _GATED}},
        _EXPLORE,
    ),
    Preset(
        "clip",
        "replace DINOv2 with CLIP visual encoder",
        {"agent": {"backends": {"feature": "clip"}}},
        _EXPLORE,
    ),
    Preset(
        "tau_005", "confidence threshold tau = 0.05", {"agent": {"verifier": {"tau": 0.05}}}, _GEOM
    ),
    Preset(
        "tau_015", "confidence threshold tau = 0.15", {"agent": {"verifier": {"tau": 0.15}}}, _GEOM
    ),
    Preset(
        "short_mem_2",
        "short memory length |H_short| = 2",
        {"agent": {"keyframes": {"short_m": 2}}},
        _GEOM,
    ),
    Preset(
        "short_mem_6",
        "short memory length |H_short| = 6",
        {"agent": {"keyframes": {"short_m": 6}}},
        _GEOM,
    ),
    Preset(
        "no_refinement",
        "w/o Confidence-Monitored Refinement",
        {"agent": {"refiner": {"enabled": False}}},
        _GEOM,
    ),
    Preset(
        "gated",
        "relevance gate on (the paper's cascade) instead of verifying every second step",
        {"agent": {"cascade": _GATED}},
        _GEOM,
    ),
)
"""The paper's ablation rows, in its table order (``full`` first), then ``gated`` (beyond the
paper: the relevance gate on, where the default verifies every second step)."""

PRESETS: dict[str, Preset] = {
    "default": Preset(
        "default", "the defaults (the paper's, with the gate decided by the backend's cost)", {}
    ),
    "continuous": Preset(
        "continuous",
        "continuous actions (MoveBy) for the finest last meter",
        {"agent": {"actions": {"mode": "continuous"}}},
    ),
    # The weight-free geometry backend costs ~20 ms a call, so verifying every second
    # step is cheap, and the hand-crafted relevance score is a weak near/far signal for
    # the gate. Since CascadeConfig decides these by the backend's cost (cheap_calls),
    # the default picks the same for the weight-free backend; this preset forces them
    # for any backend.
    "weightfree": Preset(
        "weightfree",
        "verify every second step instead of waiting for the relevance gate (what the "
        "default picks for a backend with cheap calls, forced for any backend)",
        {"agent": {"cascade": {"gate_always_open": True, "verify_cooldown_steps": 1}}},
    ),
    **{p.name: p for p in ABLATIONS},
}
"""Every name ``--config`` accepts."""


def agent_overrides(name: str) -> dict[str, Any]:
    """The agent part of preset ``name`` (a copy; nested overrides of ``AgentConfig``).

    Raises:
        ConfigError: Unknown preset name (the message lists the names).
    """
    if name not in PRESETS:
        raise ConfigError(
            f"unknown config preset {name!r}; choose one of {format_choices(list(PRESETS))}"
        )
    data: dict[str, Any] = json.loads(json.dumps(PRESETS[name].config.get("agent", {})))
    return data
