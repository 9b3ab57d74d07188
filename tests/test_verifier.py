"""GeometryVerifier: Eq. 7-8 on hand-worked score lists, degenerate cases, decisions."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from anyimagenav.backends.base import GeometryView, MultiViewPrediction
from anyimagenav.errors import BackendError, ConfigError, DegenerateInputError, ShapeError
from anyimagenav.geometry import make_pose, rot_z
from anyimagenav.localization import (
    GeometryVerifier,
    GeometryVerifierConfig,
    minmax_normalise,
    s_conf_from_scores,
)
from anyimagenav.types import CameraIntrinsics, Observation

K8 = CameraIntrinsics.from_hfov(8, 6, 90.0)


def obs(step: int, x: float) -> Observation:
    return Observation(
        rgb=np.zeros((6, 8, 3), np.uint8),
        depth_m=np.ones((6, 8), np.float32),
        world_from_cam=make_pose(rot_z(0.0), [x, 0.0, 0.9]),
        intrinsics=K8,
        step=step,
    )


GOAL = GeometryView(rgb=np.zeros((6, 8, 3), np.uint8))


class ScriptedBackend:
    """Returns the given raw scores; records the views it saw."""

    name = "scripted"

    def __init__(
        self,
        att: Sequence[float] | None,
        feat: Sequence[float] | None,
        goal_valid: bool = True,
        fail: Exception | None = None,
    ) -> None:
        self.att, self.feat, self.goal_valid, self.fail = att, feat, goal_valid, fail
        self.calls: list[int] = []

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        self.calls.append(len(views))
        if self.fail is not None:
            raise self.fail
        n = len(views)
        valid = np.ones(n, bool)
        valid[-1] = self.goal_valid
        return MultiViewPrediction(
            world_from_cam=np.repeat(np.eye(4)[None], n, axis=0),
            intrinsics=tuple(K8 for _ in range(n)),
            pose_valid=valid,
            attention_scores=None if self.att is None else np.asarray(self.att, float),
            feature_scores=None if self.feat is None else np.asarray(self.feat, float),
        )


def test_minmax_hand_worked() -> None:
    np.testing.assert_allclose(minmax_normalise([2.0, 4.0, 3.0, 6.0]), [0.0, 0.5, 0.25, 1.0])
    # max == min: no view stands out, all normalised scores are 0.
    np.testing.assert_array_equal(minmax_normalise([0.3, 0.3, 0.3]), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(minmax_normalise([5.0]), [0.0])
    with pytest.raises(DegenerateInputError):
        minmax_normalise([0.1, np.nan])
    with pytest.raises(ShapeError):
        minmax_normalise([])


def test_s_conf_eq8_hand_worked() -> None:
    # m = 4 window + goal (last). Reference self-scores are the highest.
    att = [1.0, 0.6, 0.5, 0.4, 0.7]  # goal: (0.7 - 0.4) / (1.0 - 0.4) = 0.5
    feat = [1.0, 0.8, 0.9, 0.8, 0.85]  # goal: (0.85 - 0.8) / 0.2 = 0.25
    assert s_conf_from_scores(att, feat) == pytest.approx(0.5 * 0.5 + 0.5 * 0.25)
    assert s_conf_from_scores(att, feat, w_a=1.0, w_f=0.0) == pytest.approx(0.5)
    assert s_conf_from_scores(att, feat, goal_index=1) == pytest.approx(
        0.5 * (0.2 / 0.6) + 0.5 * 0.0
    )
    # A goal that is the weakest view in both lists scores 0.
    assert s_conf_from_scores([1, 0.5, 0.2], [1, 0.5, 0.1]) == 0.0


def test_s_conf_single_score_kind_takes_whole_weight() -> None:
    att = [1.0, 0.6, 0.5, 0.4, 0.7]
    assert s_conf_from_scores(att, None) == pytest.approx(0.5)
    assert s_conf_from_scores(None, att) == pytest.approx(0.5)
    assert s_conf_from_scores(None, att, w_a=0.2, w_f=0.3) == pytest.approx(0.25)
    with pytest.raises(DegenerateInputError):
        s_conf_from_scores(None, None)
    with pytest.raises(ShapeError):
        s_conf_from_scores([1, 2, 3], [1, 2])
    with pytest.raises(ShapeError):
        s_conf_from_scores([1, 2, 3], None, goal_index=3)
    with pytest.raises(DegenerateInputError):
        s_conf_from_scores([1, 2, 3], None, w_a=0.0, w_f=0.0)


def test_verify_accepts_above_tau_and_keeps_scores() -> None:
    backend = ScriptedBackend([1.0, 0.6, 0.5, 0.4, 0.7], [1.0, 0.8, 0.9, 0.8, 0.85])
    window = [obs(2, 0.2), obs(0, 0.0), obs(1, 0.1), obs(3, 0.3)]
    res = GeometryVerifier(backend).verify(window, GOAL)
    assert backend.calls == [5]
    assert res.accepted and res.reason == ""
    assert res.s_conf == pytest.approx(0.375)
    assert res.attention_raw is not None and res.attention_raw.tolist()[-1] == 0.7
    assert res.attention_norm is not None and res.attention_norm[-1] == pytest.approx(0.5)
    assert res.feature_norm is not None and res.feature_norm[-1] == pytest.approx(0.25)
    assert res.prediction is not None and res.prediction.n_views == 5


def test_verify_rejects_at_or_below_tau() -> None:
    # S_conf = 0.5 * 0.1 + 0.5 * 0.1 = 0.1, and the test is strict (S_conf > tau).
    backend = ScriptedBackend([1.0, 0.0, 0.1], [1.0, 0.0, 0.1])
    res = GeometryVerifier(backend).verify([obs(0, 0.0), obs(1, 0.1)], GOAL)
    assert res.s_conf == pytest.approx(0.1)
    assert not res.accepted and "tau" in res.reason
    res2 = GeometryVerifier(backend, GeometryVerifierConfig(tau=0.05)).verify(
        [obs(0, 0.0), obs(1, 0.1)], GOAL
    )
    assert res2.accepted


def test_verify_equal_scores_reject() -> None:
    backend = ScriptedBackend([0.5] * 5, [0.2] * 5)
    res = GeometryVerifier(backend).verify([obs(i, 0.1 * i) for i in range(4)], GOAL)
    assert res.s_conf == 0.0 and not res.accepted


def test_verify_defined_results_for_missing_input() -> None:
    res = GeometryVerifier(ScriptedBackend([1.0], [1.0])).verify([], GOAL)
    assert not res.accepted and res.reason == "empty short window"
    none = GeometryVerifier(ScriptedBackend(None, None)).verify([obs(0, 0.0)], GOAL)
    assert not none.accepted and "neither" in none.reason
    unposed = GeometryVerifier(ScriptedBackend([1, 0, 0.9], [1, 0, 0.9], goal_valid=False)).verify(
        [obs(0, 0.0), obs(1, 0.1)], GOAL
    )
    assert not unposed.accepted and "pose" in unposed.reason
    assert unposed.s_conf == pytest.approx(0.9)


def test_verify_wraps_backend_failure() -> None:
    backend = ScriptedBackend(None, None, fail=RuntimeError("CUDA out of memory"))
    with pytest.raises(BackendError, match="out of memory"):
        GeometryVerifier(backend).verify([obs(0, 0.0)], GOAL)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"w_attention": -0.1},
        {"w_attention": 0.0, "w_feature": 0.0},
        {"tau": float("nan")},
    ],
)
def test_config_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        GeometryVerifierConfig(**kwargs)  # type: ignore[arg-type]
