"""PoseRefiner (Eq. 10): replaces the estimate only on strictly higher confidence."""

from __future__ import annotations

import math

import pytest

from anyimagenav.errors import ConfigError
from anyimagenav.localization import PoseRefiner, PoseRefinerConfig


def test_first_estimate_is_always_kept() -> None:
    ref: PoseRefiner[str] = PoseRefiner()
    assert ref.estimate is None and ref.best_s_conf is None
    assert ref.offer(0.0)
    assert ref.update(0.2, "a")
    assert ref.estimate == "a" and ref.best_s_conf == 0.2


def test_replaces_only_on_higher_confidence() -> None:
    ref: PoseRefiner[str] = PoseRefiner()
    ref.update(0.4, "a")
    assert not ref.offer(0.3)
    assert not ref.offer(0.4)  # strict: equal confidence does not re-localize
    assert ref.offer(0.41)
    assert not ref.update(0.4, "b")
    assert not ref.update(0.1, "c")
    assert ref.estimate == "a"
    assert ref.update(0.5, "d")
    assert ref.estimate == "d" and ref.best_s_conf == 0.5


def test_disabled_keeps_first_estimate() -> None:
    ref: PoseRefiner[str] = PoseRefiner(PoseRefinerConfig(enabled=False))
    assert ref.offer(0.2)
    ref.update(0.2, "a")
    assert not ref.offer(0.9)
    assert not ref.update(0.9, "b")
    assert ref.estimate == "a"


def test_min_improvement_margin() -> None:
    ref: PoseRefiner[str] = PoseRefiner(PoseRefinerConfig(min_improvement=0.1))
    ref.update(0.3, "a")
    assert not ref.offer(0.35)
    assert not ref.update(0.35, "b")
    assert ref.offer(0.41) and ref.update(0.41, "c")


def test_failed_attempt_suppresses_retry_at_same_confidence() -> None:
    ref: PoseRefiner[str] = PoseRefiner()
    assert ref.offer(0.3)
    ref.record_failure(0.3)
    assert not ref.offer(0.3) and not ref.offer(0.2)
    assert ref.offer(0.31)
    ref.clear_failures()
    assert ref.offer(0.3)
    ref.record_failure(0.5)
    ref.update(0.6, "a")  # a success clears the failure memory
    assert ref.offer(0.61)


def test_non_finite_confidence_never_triggers_and_reset() -> None:
    ref: PoseRefiner[str] = PoseRefiner()
    assert not ref.offer(math.nan)
    assert not ref.update(math.inf, "x")
    ref.update(0.5, "a")
    ref.reset()
    assert ref.estimate is None and ref.best_s_conf is None and ref.offer(0.0)


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        PoseRefinerConfig(min_improvement=-0.1)
