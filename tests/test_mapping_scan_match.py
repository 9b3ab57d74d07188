"""ScanMatcher: odometry drift corrected by matching frames to the occupancy map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.mapping import OccupancyMap, OccupancyMapConfig
from anyimagenav.mapping.scan_match import (
    ScanMatchConfig,
    ScanMatcher,
    ScanMatchStatus,
    planar_pose,
)
from anyimagenav.testing import pose_error, yaw_error_deg
from anyimagenav.types import CameraIntrinsics
from test_mapping_occupancy import level_pose, make_obs, render_depth

K = CameraIntrinsics.from_hfov(128, 96, 90.0)
# A 6 m x 5 m room (10 cm walls, 1.5 m high) with two boxes that break its symmetry.
ROOM = [
    (-3.1, 3.1, -2.6, -2.5, 0.0, 1.5),
    (-3.1, 3.1, 2.5, 2.6, 0.0, 1.5),
    (-3.1, -3.0, -2.6, 2.6, 0.0, 1.5),
    (3.0, 3.1, -2.6, 2.6, 0.0, 1.5),
    (1.0, 1.6, 0.8, 1.3, 0.0, 0.7),
    (-1.9, -1.2, -1.7, -1.2, 0.0, 0.5),
]


def frame(x: float, y: float, yaw: float, reported: NDArray[np.float64] | None = None):
    """The frame seen from the true pose (x, y, yaw), reported at ``reported`` (default: true)."""
    true = level_pose(x, y, yaw)
    depth = render_depth(true, K, ROOM)
    return make_obs(true if reported is None else reported, depth, K), true


def mapped(matcher: ScanMatcher) -> OccupancyMap:
    """A map of the room from a look-around at (0, 0) and a second place, exact poses."""
    occ = OccupancyMap(OccupancyMapConfig())
    for x, y in ((0.0, 0.0), (-0.5, 0.6)):
        for i in range(12):
            obs, _ = frame(x, y, math.radians(30 * i))
            result = matcher.correct(obs, occ)
            occ.update(result.observation)
    return occ


def test_exact_odometry_is_left_exactly_as_it_is():
    matcher = ScanMatcher()
    occ = mapped(matcher)
    assert matcher.applied == 0  # nothing to correct while mapping with exact poses
    for x, y, yaw in ((0.3, -0.2, 0.4), (-0.8, 0.1, 2.0), (0.5, 0.9, -1.2)):
        obs, true = frame(x, y, yaw)
        result = matcher.correct(obs, occ)
        assert result.status in (ScanMatchStatus.NO_GAIN, ScanMatchStatus.LOW_OVERLAP)
        assert np.array_equal(result.observation.world_from_cam, true)
    assert matcher.correction == (0.0, 0.0, 0.0)


def test_a_drifted_pose_is_pulled_back_onto_the_map():
    matcher = ScanMatcher()
    occ = mapped(matcher)
    x, y, yaw = 0.4, -0.3, math.radians(20.0)
    drift = planar_pose(0.06, -0.04, math.radians(2.0))
    obs, true = frame(x, y, yaw, reported=drift @ level_pose(x, y, yaw))
    start_m, start_deg = pose_error(obs.world_from_cam, true)
    assert start_m > 0.07 and start_deg > 1.9
    statuses = []
    for _ in range(6):  # the same view, as when the robot turns in place
        result = matcher.correct(obs, occ)
        statuses.append(result.status)
    assert statuses[0] is ScanMatchStatus.APPLIED
    assert result.delta_yaw_rad == pytest.approx(result.delta_yaw_rad)  # finite
    err_m, _ = pose_error(result.observation.world_from_cam, true)
    err_deg = yaw_error_deg(result.observation.world_from_cam, true)
    assert err_m < 0.02 and err_deg < 0.4, (err_m, err_deg)
    # The correction is remembered: the next frame from elsewhere starts corrected.
    obs2, true2 = frame(-0.2, 0.3, 1.0, reported=drift @ level_pose(-0.2, 0.3, 1.0))
    first = matcher.correct(obs2, occ)
    assert pose_error(first.observation.world_from_cam, true2)[0] < 0.03


def test_disabled_and_empty_map_pass_frames_through():
    obs, _ = frame(0.0, 0.0, 0.0, reported=planar_pose(0.05, 0.0, 0.0) @ level_pose(0, 0, 0))
    off = ScanMatcher(ScanMatchConfig(enabled=False))
    assert off.correct(obs, OccupancyMap()).status is ScanMatchStatus.DISABLED
    fresh = ScanMatcher()
    result = fresh.correct(obs, OccupancyMap())
    assert result.status is ScanMatchStatus.NO_MAP
    assert result.observation is obs
    # A frame with nothing in the body band (looking at the floor only) has no points.
    occ = mapped(fresh)
    blind = make_obs(obs.world_from_cam, np.zeros((96, 128), np.float32), K)
    assert fresh.correct(blind, occ).status is ScanMatchStatus.TOO_FEW_POINTS


def test_bad_input_and_config():
    with pytest.raises(ShapeError, match="observation"):
        ScanMatcher().correct("frame", OccupancyMap())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="config"):
        ScanMatcher("fast")  # type: ignore[arg-type]
    for bad in (
        {"search_xy_m": 0.0},
        {"sigma_m": float("nan")},
        {"yaw_step_deg": 5.0},
        {"min_points": 0},
        {"max_points": 10},
        {"min_overlap": 0.0},
        {"gain": 1.5},
        {"min_gain": -0.1},
        {"min_hits": True},
    ):
        with pytest.raises(ConfigError):
            ScanMatchConfig(**bad)  # type: ignore[arg-type]


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi),
    st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi),
)  # fmt: skip
def test_planar_poses_are_rigid_and_compose_like_se2(x1, y1, a1, x2, y2, a2):
    t = planar_pose(x2, y2, a2) @ planar_pose(x1, y1, a1)
    r = t[:3, :3]
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(t[2], [0, 0, 1, 0]) and np.allclose(t[3], [0, 0, 0, 1])
    angle = math.atan2(t[1, 0], t[0, 0])
    assert math.isclose(math.remainder(angle - (a1 + a2), 2 * math.pi), 0.0, abs_tol=1e-9)
    c, s = math.cos(a2), math.sin(a2)
    assert t[0, 3] == pytest.approx(c * x1 - s * y1 + x2, abs=1e-9)
    assert t[1, 3] == pytest.approx(s * x1 + c * y1 + y2, abs=1e-9)


def test_a_thin_walls_far_face_is_not_matched_to_its_near_face():
    # An 8 cm partition across the room, mapped from one side only; seen from the
    # other side with exact poses, its far face lies 8 cm from the mapped one, and
    # matching the two would shift the frame by a wall's thickness.
    partition = [(-0.04, 0.04, -2.5, 1.0, 0.0, 1.5)]
    room = ROOM[:4] + partition
    occ = OccupancyMap(OccupancyMapConfig())
    matcher = ScanMatcher()
    for yaw_deg in (-30.0, 0.0, 30.0):
        pose = level_pose(-1.2, -0.8, math.radians(yaw_deg))
        obs = make_obs(pose, render_depth(pose, K, room), K)
        occ.update(matcher.correct(obs, occ).observation)
    for y in (-0.6, -1.0):  # the far side, facing the partition (-x)
        pose = level_pose(1.0, y, math.pi)
        obs = make_obs(pose, render_depth(pose, K, room), K)
        result = matcher.correct(obs, occ)
        assert result.status is not ScanMatchStatus.APPLIED, result
        assert np.array_equal(result.observation.world_from_cam, pose)


def test_new_structure_beside_a_mapped_wall_does_not_pull_the_frame():
    # A 2 m panel appears 7.5 cm in front of the far wall (x = 3.0) after the room was
    # mapped (a door opened against it). Its points lie within the first pass's reach
    # of the mapped wall; matching them too would shift the frame by 4 cm toward it.
    matcher = ScanMatcher()
    occ = mapped(matcher)
    panel = [(2.915, 2.925, -1.0, 1.0, 0.0, 1.2)]
    pose = level_pose(0.3, -0.4, 0.0)
    obs = make_obs(pose, render_depth(pose, K, ROOM + panel), K)
    result = matcher.correct(obs, occ)
    assert result.status is not ScanMatchStatus.APPLIED, result
    assert np.array_equal(result.observation.world_from_cam, pose)
