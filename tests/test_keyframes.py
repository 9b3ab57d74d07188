"""KeyframeMemory: short window ordering, long window spread and conditioning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry import make_pose, rot_z
from anyimagenav.localization import KeyframeMemory, KeyframeMemoryConfig, position_spread
from anyimagenav.types import CameraIntrinsics, Observation

K8 = CameraIntrinsics.from_hfov(8, 6, 90.0)


def obs(step: int, x: float, y: float = 0.0, yaw: float = 0.0) -> Observation:
    return Observation(
        rgb=np.zeros((6, 8, 3), np.uint8),
        depth_m=np.ones((6, 8), np.float32),
        world_from_cam=make_pose(rot_z(yaw), [x, y, 0.9]),
        intrinsics=K8,
        step=step,
    )


def test_short_window_puts_central_frame_first() -> None:
    mem = KeyframeMemory()
    for t in range(10):
        mem.add(obs(t, 0.1 * t))
    win = mem.short()
    # Frames 6, 7, 8, 9: the central one at offset m // 2 = 2 is step 8.
    assert win.steps == (8, 6, 7, 9)
    assert win.complete
    assert mem.short(3).steps == (8, 7, 9)
    assert mem.short(1).steps == (9,)


def test_short_window_with_too_few_frames_is_defined() -> None:
    mem = KeyframeMemory()
    assert mem.short().frames == () and not mem.short().complete
    mem.add(obs(0, 0.0))
    mem.add(obs(1, 0.1))
    win = mem.short()
    assert win.steps == (1, 0) and not win.complete
    with pytest.raises(ConfigError):
        mem.short(0)


def test_ring_drops_oldest() -> None:
    mem = KeyframeMemory(KeyframeMemoryConfig(capacity=5, short_m=2, long_k=3, long_recent=1))
    for t in range(12):
        mem.add(obs(t, float(t)))
    assert len(mem) == 5
    assert [f.step for f in mem.frames] == [7, 8, 9, 10, 11]
    mem.reset()
    assert len(mem) == 0


def test_position_spread_hand_worked() -> None:
    # Two points 2 m apart on x: std along x is 1 m, nothing else.
    sv = position_spread(np.array([[0.0, 0, 0], [2.0, 0, 0]]))
    np.testing.assert_allclose(sv, [1.0, 0.0, 0.0], atol=1e-12)
    # Square of side 2 in the plane: std 1 along both axes.
    sq = np.array([[1.0, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]])
    np.testing.assert_allclose(position_spread(sq), [1.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(position_spread(np.zeros((1, 3))), np.zeros(3))
    with pytest.raises(ShapeError):
        position_spread(np.zeros((3, 2)))


def test_long_window_collinear_straight_drive_is_flagged() -> None:
    mem = KeyframeMemory()
    for t in range(20):
        mem.add(obs(t, 0.25 * t))
    win = mem.long()
    assert len(win) == 8 and win.complete
    assert win.n_distinct == 8
    # Three distinct positions and more, yet collinear: not well conditioned.
    assert not win.well_conditioned and "collinear" in win.reason
    assert win.singular_values[1] < 1e-9


def test_long_window_spreads_positions_and_keeps_newest() -> None:
    cfg = KeyframeMemoryConfig(long_k=5, long_recent=2)
    mem = KeyframeMemory(cfg)
    # An L-shaped path: along x, then along y, then rotating in place at the end.
    t = 0
    for i in range(8):
        mem.add(obs(t, 0.25 * i))
        t += 1
    for j in range(1, 8):
        mem.add(obs(t, 1.75, 0.25 * j))
        t += 1
    for k in range(6):
        mem.add(obs(t, 1.75, 1.75, yaw=0.5 * k))
        t += 1
    win = mem.long()
    assert win.steps[:2] == (t - 1, t - 2)  # newest first, always kept
    # Farthest points from the corner (1.75, 1.75): the path's start (0, 0) first.
    assert win.steps[2] == 0
    assert win.well_conditioned, win.reason
    assert win.n_distinct >= 3
    assert win.singular_values[1] > 0.1 * win.singular_values[0]


def test_long_window_rotation_in_place_is_rejected() -> None:
    mem = KeyframeMemory()
    for k in range(12):
        mem.add(obs(k, 1.0, 2.0, yaw=0.5 * k))
    win = mem.long()
    assert win.n_distinct == 1
    assert not win.well_conditioned and "distinct" in win.reason


def test_long_window_is_judged_by_the_aligners_thresholds() -> None:
    from anyimagenav.geometry import Sim3AlignerConfig, position_conditioning

    pts = [(0, 0), (0.06, 0), (0, 0.06), (0.06, 0.06)]
    # RMS distance from the centroid: sqrt(0.03^2 + 0.03^2) = 0.0424 m; s2/s1 = 1.
    spread, ratio = position_conditioning(np.array([[x, y, 0.88] for x, y in pts]))
    assert spread == pytest.approx(0.03 * math.sqrt(2)) and ratio == pytest.approx(1.0)
    mem = KeyframeMemory()  # the aligner's default: min_spread_m = 0.02
    strict = KeyframeMemory(alignment=Sim3AlignerConfig(min_spread_m=0.05))
    for t, (x, y) in enumerate(pts):
        mem.add(obs(t, x, y))
        strict.add(obs(t, x, y))
    assert mem.long().n_distinct == 4 and mem.long().well_conditioned
    win = strict.long()
    assert not win.well_conditioned and "spread" in win.reason


def test_long_window_empty_and_budget() -> None:
    mem = KeyframeMemory()
    empty = mem.long()
    assert empty.frames == () and not empty.well_conditioned
    for t in range(3):
        mem.add(obs(t, t * 1.0, (t % 2) * 1.0))
    win = mem.long(10)
    assert len(win) == 3 and not win.complete
    assert win.world_from_cam.shape == (3, 4, 4)
    with pytest.raises(ConfigError):
        mem.long(0)


def test_add_rejects_non_observation() -> None:
    with pytest.raises(ShapeError):
        KeyframeMemory().add(np.zeros(3))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"capacity": 0},
        {"short_m": 0},
        {"capacity": 3, "short_m": 4},
        {"long_k": 0},
        {"long_recent": 9},
        {"distinct_position_m": 0.0},
        {"min_distinct_positions": 0},
    ],
)
def test_config_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        KeyframeMemoryConfig(**kwargs)  # type: ignore[arg-type]
