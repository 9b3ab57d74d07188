"""Multi-frame denoising of posed RGB-D frames (FrameDenoiser)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.localization.denoise import FrameDenoiser, FrameDenoiserConfig
from anyimagenav.types import CameraIntrinsics, Observation

H = W = 96
F = 96.0
Z = 2.0
K = CameraIntrinsics(fx=F, fy=F, cx=W / 2, cy=H / 2, width=W, height=H)
SIGMA = 20.0


def texture(seed: int = 0) -> np.ndarray:
    """A smooth random texture wider than the frames (float, 0-255)."""
    import cv2

    rng = np.random.default_rng(seed)
    base = rng.uniform(0, 255, (H, W + 40, 3)).astype(np.float32)
    return np.asarray(cv2.GaussianBlur(base, (0, 0), 2.0), np.float64) * 1.6 - 70.0


def pose_x(tx: float) -> np.ndarray:
    """Camera translated by ``tx`` along its own x axis (identity rotation)."""
    p = np.eye(4)
    p[0, 3] = tx
    return p


def frame(
    tex: np.ndarray, shift_px: float, recorded_shift_px: float, rng: np.random.Generator | None
) -> tuple[Observation, np.ndarray]:
    """The plane at depth Z seen by a camera ``shift_px`` pixels to the right (its pose
    says ``recorded_shift_px``); returns the observation and the clean image."""
    import cv2

    m = np.array([[1.0, 0.0, -(20.0 + shift_px)], [0.0, 1.0, 0.0]], np.float32)
    clean = cv2.warpAffine(tex.astype(np.float32), m, (W, H), flags=cv2.INTER_LINEAR)
    img = clean.astype(np.float64)
    if rng is not None:
        img = img + rng.normal(0.0, SIGMA, img.shape)
    rgb = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    obs = Observation(
        rgb=rgb,
        depth_m=np.full((H, W), Z, np.float32),
        world_from_cam=pose_x(recorded_shift_px * Z / F),
        intrinsics=K,
    )
    return obs, np.clip(clean, 0, 255)


def rms_interior(a: np.ndarray, b: np.ndarray, margin: int = 12) -> float:
    d = a.astype(np.float64) - b.astype(np.float64)
    return float(np.sqrt(np.mean(d[margin:-margin, margin:-margin] ** 2)))


def run_sequence(
    cfg: FrameDenoiserConfig, shifts: list[float], recorded: list[float], seed: int = 1
) -> tuple[FrameDenoiser, list, np.ndarray, Observation]:
    tex = texture()
    rng = np.random.default_rng(seed)
    den = FrameDenoiser(cfg)
    outs = []
    clean = np.zeros(0)
    obs = None
    for s, r in zip(shifts, recorded, strict=True):
        obs, clean = frame(tex, s, r, rng)
        outs.append(den.process(obs))
    assert obs is not None
    return den, outs, clean, obs


def test_clean_frames_pass_unchanged() -> None:
    tex = texture()
    den = FrameDenoiser()
    for s in (0.0, 4.0, 8.0):
        obs, _ = frame(tex, s, s, None)
        out = den.process(obs)
        assert out.observation is obs
        assert out.frames_used == 0 and out.mean_samples == 1.0
        assert out.noise_grey < den.config.noise_threshold_grey


def test_four_aligned_frames_halve_the_noise() -> None:
    shifts = [0.0, 4.0, 8.0, 12.0]
    _, outs, clean, obs = run_sequence(FrameDenoiserConfig(), shifts, shifts)
    last = outs[-1]
    assert last.frames_used == 3
    assert last.noise_grey > 10.0
    raw = rms_interior(obs.rgb, clean)
    den = rms_interior(last.observation.rgb, clean)
    assert raw == pytest.approx(SIGMA, rel=0.1)
    # sqrt(4) = 2 with four frames; bilinear resampling of integer shifts is exact.
    assert den < 0.6 * raw
    assert den > 0.4 * raw
    # Depth, pose and intrinsics are the input's.
    assert last.observation.depth_m is obs.depth_m
    np.testing.assert_array_equal(last.observation.world_from_cam, obs.world_from_cam)


def test_odometry_error_is_corrected_by_the_shift_alignment() -> None:
    # The frames really are 4 px apart; odometry says 2.5: 1.5 px of misalignment per
    # frame pair (up to 4.5 px for the oldest), which blurs the average unless aligned.
    shifts = [0.0, 4.0, 8.0, 12.0]
    recorded = [12.0 - 2.5 * (3 - i) for i in range(4)]
    _, aligned, clean, _ = run_sequence(FrameDenoiserConfig(max_shift_px=5.0), shifts, recorded)
    _, plain, _, _ = run_sequence(FrameDenoiserConfig(align_shift=False), shifts, recorded)
    err_aligned = rms_interior(aligned[-1].observation.rgb, clean)
    err_plain = rms_interior(plain[-1].observation.rgb, clean)
    assert aligned[-1].frames_used == 3
    assert err_aligned < 0.65 * SIGMA
    assert err_plain > 1.2 * err_aligned


def test_too_large_a_shift_skips_the_frame() -> None:
    shifts = [0.0, 12.0]
    _, outs, _, obs = run_sequence(FrameDenoiserConfig(max_shift_px=3.0), shifts, [12.0, 12.0])
    assert outs[-1].frames_used == 0
    assert outs[-1].observation is obs
    assert "too large" in outs[-1].skipped[0]


def test_occluded_previous_frame_is_skipped() -> None:
    tex = texture()
    rng = np.random.default_rng(3)
    den = FrameDenoiser()
    prev, _ = frame(tex, 0.0, 0.0, rng)
    # The previous frame saw something at 1 m where the newest frame sees the plane at 2 m.
    prev = Observation(
        rgb=prev.rgb, depth_m=np.full((H, W), 1.0, np.float32),
        world_from_cam=prev.world_from_cam, intrinsics=K,
    )  # fmt: skip
    den.process(prev)
    cur, _ = frame(tex, 4.0, 4.0, rng)
    out = den.process(cur)
    assert out.frames_used == 0 and out.observation is cur
    assert "consistent" in out.skipped[0]


def test_reset_forgets_the_previous_frames() -> None:
    den, outs, _, _ = run_sequence(FrameDenoiserConfig(), [0.0, 4.0], [0.0, 4.0])
    assert outs[-1].frames_used == 1
    den.reset()
    obs, _ = frame(texture(), 8.0, 8.0, np.random.default_rng(9))
    assert den.process(obs).frames_used == 0


def test_disabled_and_zero_frames_pass_everything() -> None:
    for cfg in (FrameDenoiserConfig(enabled=False), FrameDenoiserConfig(previous_frames=0)):
        _, outs, _, obs = run_sequence(cfg, [0.0, 4.0], [0.0, 4.0])
        assert outs[-1].observation is obs and outs[-1].frames_used == 0


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3))
def test_identical_frames_average_to_themselves(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    obs = Observation(
        rgb=rgb, depth_m=np.full((H, W), Z, np.float32), world_from_cam=np.eye(4), intrinsics=K
    )
    den = FrameDenoiser()
    for _ in range(n):
        den.process(obs)
    out = den.process(obs)
    assert out.frames_used == n
    diff = np.abs(out.observation.rgb.astype(int) - rgb.astype(int))
    assert diff.max() <= 1


def test_bad_input_and_config() -> None:
    with pytest.raises(ShapeError, match="observation"):
        FrameDenoiser().process("frame")  # type: ignore[arg-type]
    for bad in (
        {"previous_frames": -1},
        {"noise_threshold_grey": -1.0},
        {"depth_tolerance": 0.0},
        {"min_overlap": 1.5},
        {"max_shift_px": 0.0},
    ):
        with pytest.raises(ConfigError):
            FrameDenoiserConfig(**bad)  # type: ignore[arg-type]


def test_a_frame_from_farther_away_is_not_magnified_in() -> None:
    # Both frames face a wall; the previous one stood 0.5 m farther back (at 2.5 m it
    # sees the wall 1.25x more coarsely than the newest frame does at 2 m).
    rng = np.random.default_rng(5)
    tex = texture()

    def wall_frame(depth: float, back_m: float) -> Observation:
        obs, _ = frame(tex, 0.0, 0.0, rng)
        pose = np.eye(4)
        pose[2, 3] = -back_m  # camera z is the optical axis: backwards
        return Observation(
            rgb=obs.rgb, depth_m=np.full((H, W), depth, np.float32), world_from_cam=pose,
            intrinsics=K,
        )  # fmt: skip

    for mag, used in ((1.15, 0), (None, 1)):
        den = FrameDenoiser(FrameDenoiserConfig(max_magnification=mag, align_shift=False))
        den.process(wall_frame(2.5, 0.5))
        out = den.process(wall_frame(2.0, 0.0))
        assert out.frames_used == used
    with pytest.raises(ConfigError, match="max_magnification"):
        FrameDenoiserConfig(max_magnification=0.9)


def test_frames_taken_elsewhere_are_left_out_when_motion_is_limited() -> None:
    rng = np.random.default_rng(3)
    tex = texture()
    limited = FrameDenoiserConfig(align_shift=False, max_motion_m=0.05, max_motion_deg=2.0)
    for cfg, moved_used, still_used in (
        (limited, 0, 1),
        (FrameDenoiserConfig(align_shift=False), 1, 1),
    ):
        den = FrameDenoiser(cfg)
        den.process(frame(tex, 0.0, 0.0, rng)[0])
        moved = den.process(frame(tex, 8.0, 8.0, rng)[0])  # 0.17 m to the side
        assert moved.frames_used == moved_used
        if not moved_used:
            assert "m away" in moved.skipped[0]
        den.reset()
        den.process(frame(tex, 0.0, 0.0, rng)[0])
        assert den.process(frame(tex, 0.0, 0.0, rng)[0]).frames_used == still_used
    # A turn: the same position, 5 deg about the optical axis.
    den = FrameDenoiser(limited)
    a, _ = frame(tex, 0.0, 0.0, rng)
    b, _ = frame(tex, 0.0, 0.0, rng)
    c5, s5 = np.cos(np.radians(5.0)), np.sin(np.radians(5.0))
    turned = b.world_from_cam.copy()
    turned[:2, :2] = [[c5, -s5], [s5, c5]]
    den.process(a)
    out = den.process(Observation(b.rgb, b.depth_m, turned, K))
    assert out.frames_used == 0 and "deg away" in out.skipped[0]
    for bad in ({"max_motion_m": -1.0}, {"max_motion_deg": float("nan")}):
        with pytest.raises(ConfigError, match="max_motion"):
            FrameDenoiserConfig(**bad)


def test_the_agent_averages_only_frames_taken_standing_still_when_limited() -> None:
    """Noisy simulator frames: off by default; limited to standing still, frames taken
    while turning are kept raw and frames taken standing still are averaged; without the
    limit every frame is."""
    from anyimagenav.actions import MoveBy
    from anyimagenav.agent import AgentConfig, AnyImageNavAgent
    from anyimagenav.navigation import ActionConfig
    from anyimagenav.navigation.hold import HoldConfig
    from anyimagenav.sim import NoiseConfig, ProceduralScene, SimConfig, generate_episodes
    from anyimagenav.sim.mesh_sim import MeshSimulator

    scene = ProceduralScene(1)
    episode = generate_episodes(scene, "imagenav", 1, seed=1)[0]
    sim = MeshSimulator(scene, SimConfig(noise=NoiseConfig.preset("standard")))
    assert AgentConfig().denoise.enabled is False
    still = FrameDenoiserConfig(max_motion_m=0.05, max_motion_deg=2.0)
    for denoise, turn, expect in (
        (still, 0.1, [0, 0, 0, 0]),
        (still, 0.0, [0, 1, 2, 3]),
        (FrameDenoiserConfig(), 0.1, None),
        (FrameDenoiserConfig(enabled=False), 0.0, [0, 0, 0, 0]),
    ):
        cfg = AgentConfig(
            actions=ActionConfig(mode="continuous"), denoise=denoise,
            hold=HoldConfig(enabled=False),
        )  # fmt: skip
        agent = AnyImageNavAgent(cfg)
        obs = sim.reset(episode)
        agent.reset(sim.goal_image().rgb)
        raw = []
        for _ in range(4):
            agent.act(obs)
            raw.append(obs.rgb)
            obs = sim.step(MoveBy(0.0, turn))
        used = [r.denoise_frames for r in agent.trace]
        if expect is None:
            assert used[0] == 0 and max(used) >= 1
        else:
            assert used == expect
        averaged = not np.array_equal(agent.memory.frames[-1].rgb, raw[-1])
        assert averaged == (max(used) > 0)
