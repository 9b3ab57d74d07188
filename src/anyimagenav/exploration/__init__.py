"""Frontier exploration policy: Eq. 5 gated frontier scoring with hysteresis."""

from anyimagenav.exploration.scorer import (
    ABLATION_PRESETS,
    FrontierChoice,
    FrontierScorer,
    FrontierScorerConfig,
    FrontierScores,
    frontier_scores,
    tanh_norm,
)

__all__ = [
    "ABLATION_PRESETS",
    "FrontierChoice",
    "FrontierScorer",
    "FrontierScorerConfig",
    "FrontierScores",
    "frontier_scores",
    "tanh_norm",
]
