"""GoalEvidence: every registration, and the best-supported one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.errors import ConfigError
from anyimagenav.localization import LocalizationResult
from anyimagenav.navigation import EvidenceConfig, GoalEvidence


def loc(x: float, y: float = 0.0) -> LocalizationResult:
    pose = np.eye(4)
    pose[:2, 3] = [x, y]
    return LocalizationResult(True, "", goal_world_from_cam=pose)


def test_the_most_supported_place_wins_then_confidence_then_recency() -> None:
    ev = GoalEvidence(EvidenceConfig(cluster_radius_m=0.5))
    assert ev.best() is None
    ev.note(loc(5.0), 0.99, step=1)  # alone, most confident
    ev.note(loc(0.0), 0.60, step=2)
    ev.note(loc(0.3), 0.70, step=3)  # 0.3 from (0, 0), 0.4 from (0.7, 0)
    ev.note(loc(0.7), 0.65, step=4)
    best = ev.best()
    assert best is not None and best.support == 3 and best.step == 3
    np.testing.assert_allclose(best.xy, [0.3, 0.0])
    # Ties in support and confidence: the later registration.
    tie = GoalEvidence()
    tie.note(loc(0.0), 0.8, step=1)
    tie.note(loc(9.0), 0.8, step=2)
    got = tie.best()
    assert got is not None and got.step == 2 and got.support == 1


def test_minimum_support_and_switch() -> None:
    ev = GoalEvidence(EvidenceConfig(min_support=2))
    ev.note(loc(0.0), 0.9, step=0)
    assert ev.best() is None
    ev.note(loc(0.2), 0.5, step=1)
    best = ev.best()
    assert best is not None and best.support == 2 and best.step == 0
    off = GoalEvidence(EvidenceConfig(enabled=False))
    off.note(loc(0.0), 0.9, step=0)
    assert off.best() is None and len(off.sightings) == 1
    ev.reset()
    assert ev.sightings == [] and ev.best() is None


def test_unusable_registrations_are_not_noted() -> None:
    ev = GoalEvidence()
    ev.note(LocalizationResult(False, "no pose"), 0.9, step=0)
    bad = np.eye(4)
    bad[0, 3] = np.nan
    ev.note(LocalizationResult(True, "", goal_world_from_cam=bad), 0.9, step=1)
    ev.note(loc(0.0), float("nan"), step=2)
    assert ev.sightings == [] and ev.best() is None


@pytest.mark.parametrize("bad", [{"cluster_radius_m": -1.0}, {"min_support": 0}])
def test_config_is_checked(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        EvidenceConfig(**bad)  # type: ignore[arg-type]


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(0.0, 1.0)),
        min_size=1,
        max_size=12,
    ),
    st.floats(0.0, 3.0),
)
def test_best_has_the_largest_neighbourhood(
    pts: list[tuple[float, float, float]], r: float
) -> None:
    ev = GoalEvidence(EvidenceConfig(cluster_radius_m=r))
    for i, (x, y, s) in enumerate(pts):
        ev.note(loc(x, y), s, step=i)
    best = ev.best()
    assert best is not None
    xy = np.array([(x, y) for x, y, _ in pts])
    counts = [(np.hypot(*(xy - p).T) <= r).sum() for p in xy]
    assert best.support == max(counts)
