"""FrontierScorer: Eq. 5 by hand, Norm's degenerate cases, presets and hysteresis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ConfigError, DegenerateInputError, ShapeError
from anyimagenav.exploration import (
    ABLATION_PRESETS,
    FrontierScorer,
    FrontierScorerConfig,
    frontier_scores,
    tanh_norm,
)
from anyimagenav.mapping import Frontier


def t(z: float) -> float:
    return 0.5 + 0.5 * math.tanh(z)


def test_eq5_three_frontiers_by_hand() -> None:
    cfg = FrontierScorerConfig(theta_relev=0.5)
    # S = [0.5, 0.25, 0] -> S_norm = [1, 0.5, 0]
    # 1/D = [1, 0.5, 0.25]: mean 0.583333, std 0.311805 -> z = [1.336306, -0.267261, -1.069045]
    # 1 - A/180 = [1, 0.5, 0]: mean 0.5, std 0.408248 -> z = [1.224745, 0, -1.224745]
    # E = [0.2, 0.2, 0.8]: mean 0.4, std 0.282843 -> z = [-0.707107, -0.707107, 1.414214]
    sc = frontier_scores(
        [0.5, 0.25, 0.0], [1.0, 2.0, 4.0], [0.0, 90.0, 180.0], [0.2, 0.2, 0.8], cfg
    )
    d = [t(1.336306), t(-0.267261), t(-1.069045)]
    h = [t(1.224745), 0.5, t(-1.224745)]
    e = [t(-0.707107), t(-0.707107), t(1.414214)]
    np.testing.assert_allclose(sc.s_norm, [1.0, 0.5, 0.0])
    np.testing.assert_allclose(sc.d_norm, d, atol=1e-6)
    np.testing.assert_allclose(sc.h_norm, h, atol=1e-6)
    np.testing.assert_allclose(sc.e_norm, e, atol=1e-6)
    # S_norm = 1: the efficiency terms vanish (0.6 + 0.1 E).
    assert sc.score[0] == pytest.approx(0.6 + 0.1 * e[0], abs=1e-6)
    assert sc.score[0] == pytest.approx(0.6195570, abs=1e-6)
    # S_norm = 0.5: half the efficiency terms.
    assert sc.score[1] == pytest.approx(
        0.3 + 0.5 * (0.55 * d[1] + 0.35 * h[1]) + 0.1 * e[1], abs=1e-6
    )
    assert sc.score[1] == pytest.approx(0.5086593, abs=1e-6)
    # S_norm = 0: a pure efficiency objective.
    assert sc.score[2] == pytest.approx(0.55 * d[2] + 0.35 * h[2] + 0.1 * e[2], abs=1e-6)
    assert sc.score[2] == pytest.approx(0.1802330, abs=1e-6)
    assert sc.best() == 0


def test_coupling_commits_to_semantic_frontier_regardless_of_distance() -> None:
    # Frontier 0: S_norm = 1 but far and behind; frontier 1: S = 0, near and ahead.
    sc = frontier_scores([1.0, 0.0], [20.0, 1.0], [180.0, 0.0], [0.5, 0.5])
    assert sc.s_norm.tolist() == [1.0, 0.0]
    # 0.6 + 0.1 * 0.5 = 0.65 vs (0.55 t(1) + 0.35 t(1)) + 0.05
    assert sc.score[0] == pytest.approx(0.65)
    assert sc.score[1] == pytest.approx(0.9 * t(1.0) + 0.05)
    assert sc.best() == 1  # at S_norm = 0 the near, ahead frontier wins on efficiency
    # With both at S_norm = 1, distance and heading no longer matter at all.
    sc2 = frontier_scores([1.0, 0.9], [20.0, 1.0], [180.0, 0.0], [0.5, 0.5])
    assert sc2.score[0] == sc2.score[1] == pytest.approx(0.65)
    # Eq. 5 as printed does not commit "unconditionally": w_s = 0.6 < w_d + w_h = 0.9, so a
    # near, ahead frontier with S_norm = 0.4 (0.24 + 0.6 * 0.9 t(1) + 0.05 = 0.766) still beats
    # a far one with S_norm = 1 (0.65). Recorded here so a change of weights is noticed.
    sc3 = frontier_scores([0.75, 0.3], [20.0, 1.0], [180.0, 0.0], [0.5, 0.5])
    assert sc3.score[1] == pytest.approx(0.24 + 0.6 * 0.9 * t(1.0) + 0.05)
    assert sc3.best() == 1


def test_norm_degenerate_cases() -> None:
    assert tanh_norm(np.array([3.0])).tolist() == [0.5]  # one frontier
    assert tanh_norm(np.array([2.0, 2.0, 2.0])).tolist() == [0.5, 0.5, 0.5]  # equal values
    assert tanh_norm(np.zeros(0)).shape == (0,)
    one = frontier_scores([0.0], [3.0], [10.0], [0.4])
    assert one.score[0] == pytest.approx(0.9 * 0.5 + 0.1 * 0.5)
    # D = 0 is clamped to one cell (0.05 m): finite, and the nearest.
    z = frontier_scores([0.0, 0.0], [0.0, 0.05], [0.0, 0.0], [0.0, 0.0])
    assert np.isfinite(z.score).all() and z.d_norm[0] == z.d_norm[1] == 0.5
    z2 = frontier_scores([0.0, 0.0, 0.0], [0.0, 1.0, 2.0], [0.0] * 3, [0.0] * 3)
    assert z2.best() == 0


def test_unreachable_frontiers_are_not_scored_and_ties_break_by_distance() -> None:
    sc = frontier_scores([0.0, 0.0, 0.0], [math.inf, 3.0, 2.0], [0.0] * 3, [0.1] * 3)
    assert sc.score[0] == -math.inf and not sc.valid[0] and math.isnan(sc.d_norm[0])
    assert sc.best(np.array([math.inf, 3.0, 2.0])) == 2
    # S only with equal S: tie -> nearest (VLFM's fallback picked the farthest).
    s_only = frontier_scores(
        [0.2, 0.2], [5.0, 1.0], [0.0, 90.0], [0.9, 0.1], ABLATION_PRESETS["s_only"]
    )
    assert s_only.score[0] == s_only.score[1]
    assert s_only.best(np.array([5.0, 1.0])) == 1
    none = frontier_scores([0.0], [math.inf], [0.0], [0.0])
    assert none.best() is None
    empty = frontier_scores([], [], [], [])
    assert empty.best() is None


def test_presets() -> None:
    d_only = FrontierScorerConfig.preset("d_only")
    sc = frontier_scores([0.9, 0.0], [5.0, 1.0], [0.0, 170.0], [0.9, 0.0], d_only)
    assert sc.best() == 1
    e_only = FrontierScorerConfig.preset("e_only")
    assert frontier_scores([0.0, 0.0], [1.0, 5.0], [0.0, 0.0], [0.1, 0.9], e_only).best() == 1
    assert FrontierScorerConfig.preset("full") == FrontierScorerConfig()
    with pytest.raises(ConfigError, match="preset"):
        FrontierScorerConfig.preset("h_only")


def _frontier(x: float, y: float, s: float = 0.0, e: float = 0.5, d: float = 1.0) -> Frontier:
    return Frontier(
        waypoint_xy=np.array([x, y]),
        waypoint_rc=(0, 0),
        cells_rc=np.zeros((3, 2), np.int64),
        centroid_xy=np.array([x, y]),
        info_gain=e,
        relevance=s,
        distance_m=d,
    )


def test_hysteresis_keeps_target_until_beaten_by_margin_or_gone() -> None:
    scorer = FrontierScorer(FrontierScorerConfig(hysteresis_margin=0.1))
    a, b = _frontier(5.0, 0.0, d=5.0), _frontier(-5.0, 0.0, d=5.2)
    first = scorer.select([a, b], [0.0, 0.0])
    assert first.index == 0 and first.switched
    # b becomes slightly closer (5.0 vs 5.2): without stickiness Norm would turn this into a
    # 0.42 score gap and flip; the current target's D is discounted by 0.8, so keep a.
    a2, b2 = _frontier(5.05, 0.0, d=5.2), _frontier(-5.0, 0.0, d=5.0)
    flip = FrontierScorer().score([a2, b2])
    assert flip.score[1] - flip.score[0] == pytest.approx(0.55 * (t(1.0) - t(-1.0)))
    keep = scorer.select([a2, b2], [0.0, 0.0])
    assert keep.index == 0 and not keep.switched
    np.testing.assert_allclose(scorer.target_xy, [5.05, 0.0])  # follows the moving frontier
    # b is truly closer and semantic: it beats a by more than the margin, switch.
    b3 = _frontier(-5.0, 0.0, s=0.75, d=1.0)
    sw = scorer.select([a2, b3], [0.0, 0.0])
    assert sw.index == 1 and sw.switched
    # Target gone: the best remaining one.
    gone = scorer.select([a2], [0.0, 0.0])
    assert gone.index == 0 and gone.switched
    # Target reached: re-select even if it is still listed.
    near = _frontier(0.3, 0.0, d=0.3)
    other = _frontier(-5.0, 0.0, s=0.0, d=5.0)
    scorer.target_xy = near.waypoint_xy.copy()
    res = scorer.select([near, other], [0.0, 0.0])
    assert res.switched
    # No frontier: None and the target is cleared.
    assert scorer.select([], [0.0, 0.0]).index is None and scorer.target_xy is None


def test_bad_inputs() -> None:
    with pytest.raises(ShapeError, match="distance_m"):
        frontier_scores([0.0, 0.0], [1.0], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(DegenerateInputError, match="relevance"):
        frontier_scores([np.nan], [1.0], [0.0], [0.0])
    with pytest.raises(ShapeError, match="distance_m"):
        frontier_scores([0.0], [np.nan], [0.0], [0.0])
    with pytest.raises(ConfigError):
        FrontierScorerConfig(theta_relev=0.0)
    with pytest.raises(ConfigError):
        FrontierScorerConfig(w_d=-1.0)


def test_select_without_distance_field_uses_straight_line_distance() -> None:
    near, far = _frontier(1.0, 0.0, d=math.nan), _frontier(6.0, 0.0, d=math.nan)
    choice = FrontierScorer(ABLATION_PRESETS["d_only"]).select([far, near], [0.0, 0.0])
    assert choice.index == 1
    with pytest.raises(ShapeError, match="distance_m"):
        FrontierScorer().score([near])  # score() has no agent position to fall back on
