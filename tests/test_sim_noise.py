"""Noise models: exact statistics on plain arrays, presets and settings, and the simulator.

The depth, RGB, actuation and odometry models are checked against their formulas with
fixed seeds and many samples; the simulator checks cover off-by-default (observations
bit-identical to the noiseless path), reproducibility from (seed, episode id), and that
the metrics keep using the true pose when the agent's odometry drifts.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from anyimagenav.actions import DiscreteAction as A
from anyimagenav.actions import MoveBy
from anyimagenav.errors import ConfigError
from anyimagenav.eval.episode import run_episode
from anyimagenav.eval.metrics import position_error_m
from anyimagenav.sim import (
    LOCOBOT_NOISE_MODELS,
    ActuationNoiseConfig,
    DepthNoiseConfig,
    GoalCameraConfig,
    MeshSimulator,
    NoiseConfig,
    Odometry,
    OdometryNoiseConfig,
    ProceduralScene,
    ProceduralSceneConfig,
    RgbNoise,
    RgbNoiseConfig,
    SensorConfig,
    SimConfig,
    TaskSettings,
    apply_depth_noise,
    apply_exposure_white_balance,
    apply_tone_gamma,
    camera_world_from_cam,
    episode_from_dict,
    episode_to_dict,
    generate_episodes,
    jpeg_round_trip,
    make_episode,
    motion_blur,
    noise_config_from,
    noise_rng,
    sample_discrete_motion,
    sample_move_by,
)
from anyimagenav.sim.fixtures import box_room
from anyimagenav.sim.sensor_noise import depth_edges
from anyimagenav.types import CameraIntrinsics, Observation

S = 35.130  # Redwood's disparity scale
SIGMA_D = 0.027778  # Redwood's disparity noise std

# Only the disparity noise (no jitter, distortion, quantisation or dropout).
NOISE_ONLY = DepthNoiseConfig(
    quantization_subpixel=0, pixel_jitter_px=0.0, distortion_at_corner=0.0, edge_dropout_prob=0.0
)


def _phi(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


# ------------------------------------------------------------------ depth


@pytest.mark.parametrize("z", [1.0, 4.0])
def test_depth_sigma_grows_with_depth_squared(z):
    depth = np.full((300, 300), z, dtype=np.float32)
    out = apply_depth_noise(depth, NOISE_ONLY, np.random.default_rng(0)).astype(np.float64)
    expected = z * z * SIGMA_D / S  # 0.79 mm at 1 m, 12.65 mm at 4 m
    assert out.std() == pytest.approx(expected, rel=0.02)
    assert out.mean() == pytest.approx(z, abs=3 * expected / 300)


def test_depth_quantisation_puts_values_on_the_disparity_grid():
    cfg = dataclasses.replace(NOISE_ONLY, disparity_noise_std=0.0, quantization_subpixel=8)
    depth = np.linspace(1.9, 2.1, 2000, dtype=np.float32)[None, :]
    out = apply_depth_noise(depth, cfg, np.random.default_rng(0)).astype(np.float64)[0]
    k = S * 8 / out
    np.testing.assert_allclose(k, np.rint(k), atol=1e-4)  # on the 1/8 disparity grid
    values = np.unique(np.round(out, 6))
    # Step between neighbouring depths: z**2 / (S * 8) = 14.2 mm at 2 m.
    step = np.diff(values)
    assert np.median(step) == pytest.approx(4.0 / (S * 8), rel=0.03)
    # Rounding to the nearest grid value: error at most half a step.
    assert np.max(np.abs(out - depth[0])) <= 0.5 * 2.1**2 / (S * 8) * 1.01


def test_depth_noise_and_quantisation_match_the_exact_distribution():
    z = 2.0
    cfg = dataclasses.replace(NOISE_ONLY, quantization_subpixel=8)
    out = apply_depth_noise(
        np.full((250, 250), z, np.float32), cfg, np.random.default_rng(3)
    ).astype(np.float64)
    # disparity*8 ~ N(8 S / z, 8 sigma_d), rounded to integer k; depth = 8 S / k.
    mu, sd = 8 * S / z, 8 * SIGMA_D
    ks = np.arange(int(mu) - 5, int(mu) + 6)
    p = np.array([_phi((k + 0.5 - mu) / sd) - _phi((k - 0.5 - mu) / sd) for k in ks])
    vals = 8 * S / ks
    mean = float((p * vals).sum() / p.sum())
    std = math.sqrt(float((p * (vals - mean) ** 2).sum() / p.sum()))
    assert out.mean() == pytest.approx(mean, abs=1e-4)
    assert out.std() == pytest.approx(std, rel=0.03)
    for k, pk in zip(ks, p):
        if pk > 0.01:
            assert np.mean(np.isclose(out, 8 * S / k)) == pytest.approx(pk, abs=0.01)


def test_depth_beyond_max_range_and_invalid_pixels_return_nothing():
    cfg = dataclasses.replace(NOISE_ONLY, disparity_noise_std=0.0, quantization_subpixel=8)
    depth = np.array([[9.0, 10.5, 0.0, np.inf, np.nan, 3.0]], dtype=np.float32)
    out = apply_depth_noise(depth, cfg, np.random.default_rng(0))
    assert out[0, 0] == pytest.approx(8 * S / 31)  # 9 m -> grid value 9.066 m
    assert out[0, 1:5].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert out[0, 5] > 0
    near = dataclasses.replace(cfg, max_range_m=5.0)
    assert apply_depth_noise(np.full((1, 1), 6.0, np.float32), near, np.random.default_rng(0))[
        0, 0
    ] == pytest.approx(0.0)


def test_depth_edges_and_missing_return_fraction():
    depth = np.ones((400, 60), dtype=np.float32)
    depth[:, 30:] = 3.0  # a step edge between columns 29 and 30
    depth[:, 45] = 3.1  # a 3 % change: no edge at the default 10 % threshold
    edges = depth_edges(depth, 0.1)
    expected = np.zeros(depth.shape, dtype=bool)
    expected[:, 29:31] = True
    np.testing.assert_array_equal(edges, expected)
    cfg = dataclasses.replace(NOISE_ONLY, disparity_noise_std=0.0, edge_dropout_prob=0.25)
    out = apply_depth_noise(depth, cfg, np.random.default_rng(1))
    missing = out == 0
    assert missing[~expected].sum() == 0  # nothing lost away from edges
    assert missing[expected].mean() == pytest.approx(0.25, abs=0.04)  # 800 edge pixels


def test_depth_distortion_is_radial_and_grows_with_depth():
    cfg = dataclasses.replace(
        NOISE_ONLY, disparity_noise_std=0.0, distortion_at_corner=0.02, distortion_ref_depth_m=5.0
    )
    for z in (2.5, 5.0):
        out = apply_depth_noise(np.full((64, 64), z, np.float32), cfg, np.random.default_rng(0))
        # The corner pixel centre sits at r**2 = (63/64)**2; the centre almost on axis.
        r2 = (63 / 64) ** 2
        assert out[0, 0] == pytest.approx(z * (1 + 0.02 * r2 * z / 5.0), rel=1e-5)
        assert out[32, 32] == pytest.approx(z, rel=1e-4)


def test_depth_jitter_mixes_only_across_edges():
    cfg = dataclasses.replace(NOISE_ONLY, disparity_noise_std=0.0, pixel_jitter_px=0.25)
    flat = np.full((50, 50), 2.0, np.float32)
    np.testing.assert_array_equal(apply_depth_noise(flat, cfg, np.random.default_rng(0)), flat)
    step = flat.copy()
    step[:, 25:] = 4.0
    out = apply_depth_noise(step, cfg, np.random.default_rng(0))
    changed = out != step
    assert changed[:, [24, 25]].mean() == pytest.approx(
        _phi(-0.5 / 0.25), abs=0.06
    )  # P(shift rounds to the neighbour) = P(N(0, 0.25) > 0.5)
    assert not changed[:, :24].any() and not changed[:, 26:].any()


# ------------------------------------------------------------------ rgb


def test_rgb_gaussian_noise_std_is_a_fraction_of_the_full_range():
    cfg = RgbNoiseConfig(
        exposure_std_ev=0.0, exposure_jitter_ev=0.0, white_balance_std=0.0, blur_exposure_fraction=0
    )
    model = RgbNoise(cfg)
    model.reset(np.random.default_rng(0))
    img = np.full((200, 200, 3), 128, np.uint8)
    out = model.apply(img, CameraIntrinsics.from_hfov(200, 200, 90.0)).astype(np.float64)
    assert out.std() == pytest.approx(0.1 * 255, rel=0.02)
    assert out.mean() == pytest.approx(128, abs=0.3)


def test_exposure_and_white_balance_are_gains():
    img = np.full((2, 2, 3), 60, np.uint8)
    assert apply_exposure_white_balance(img, 0.0, (1.0, 1.0, 1.0)) is img
    np.testing.assert_array_equal(apply_exposure_white_balance(img, 1.0, (1, 1, 1)), 120)
    out = apply_exposure_white_balance(img, -1.0, (1.5, 1.0, 0.5))
    assert out[0, 0].tolist() == [45, 30, 15]
    assert apply_exposure_white_balance(img, 3.0, (1, 1, 1)).max() == 255  # clipped


def test_rgb_episode_exposure_and_white_balance_are_drawn_once():
    cfg = RgbNoiseConfig(gaussian_std=0.0, exposure_jitter_ev=0.0, blur_exposure_fraction=0.0)
    evs, gains = [], []
    for k in range(3000):
        m = RgbNoise(cfg)
        m.reset(np.random.default_rng(k))
        evs.append(m.exposure_ev)
        gains.append(math.log(m.gains_rgb[0]))
        assert m.gains_rgb[1] == 1.0
    assert np.std(evs) == pytest.approx(0.2, rel=0.05)
    assert np.std(gains) == pytest.approx(0.05, rel=0.05)
    m = RgbNoise(cfg)
    m.reset(np.random.default_rng(0))
    intr = CameraIntrinsics.from_hfov(4, 4, 90.0)
    img = np.full((4, 4, 3), 100, np.uint8)
    a, b = m.apply(img, intr), m.apply(img, intr)
    np.testing.assert_array_equal(a, b)  # no per-frame jitter: the same every frame
    g = np.array(m.gains_rgb) * 2**m.exposure_ev
    np.testing.assert_array_equal(a[0, 0], np.clip(np.rint(100 * g), 0, 255))


def test_motion_blur_is_a_box_along_the_motion():
    img = np.zeros((5, 21, 3))
    img[:, 10] = 1.0
    out = motion_blur(img, 5.0, 0.0, 0.0)
    np.testing.assert_allclose(out[2, 8:13, 0], 0.2)
    assert out[2, :8].sum() == 0 and out[2, 13:].sum() == 0
    np.testing.assert_allclose(out.sum(axis=1), img.sum(axis=1))  # energy kept
    np.testing.assert_array_equal(motion_blur(img, 1.0, 1.0, 0.0), img)  # under a pixel
    vert = motion_blur(np.transpose(img, (1, 0, 2)).copy(), 0.0, 3.0, 0.0)
    np.testing.assert_allclose(vert[9:12, 2, 0], 1 / 3)
    # Zoom blur leaves the image centre and a uniform image alone.
    flat = np.full((31, 31, 3), 0.5)
    np.testing.assert_allclose(motion_blur(flat, 0, 0, 0.2), flat)


def test_rgb_blur_follows_the_steps_motion():
    cfg = RgbNoiseConfig(
        gaussian_std=0.0, exposure_std_ev=0.0, exposure_jitter_ev=0.0, white_balance_std=0.0
    )
    m = RgbNoise(cfg)
    m.reset(np.random.default_rng(0))
    intr = CameraIntrinsics.from_hfov(64, 8, 90.0)  # fx = 32
    img = np.zeros((8, 64, 3), np.uint8)
    img[:, 32] = 250
    still = m.apply(img, intr)
    np.testing.assert_array_equal(still, img)
    # A 30 degree turn: 0.03 * 32 * pi / 6 = 0.5 px, below a pixel: no blur.
    np.testing.assert_array_equal(m.apply(img, intr, dyaw_rad=math.pi / 6), img)
    # A turn of 3.125 rad: 0.03 * 32 * 3.125 = 3 px.
    turned = m.apply(img, intr, dyaw_rad=3.125)
    assert (turned[4, :, 0] > 0).sum() == 3
    assert turned[4, 31:34, 0].tolist() == [83, 83, 83]


# ------------------------------------------------------------------ actuation


def _trunc_std_factor() -> float:
    # Std of a standard normal truncated at +-3, relative to 1.
    z = 3.0
    pdf = math.exp(-z * z / 2) / math.sqrt(2 * math.pi)
    return math.sqrt(1 - 2 * z * pdf / (2 * _phi(z) - 1))


def test_locobot_table_is_habitats():
    prop = LOCOBOT_NOISE_MODELS["LoCoBot"]["Proportional"]
    assert prop["linear"].translation_mean_m == (0.017, 0.042)
    assert prop["linear"].translation_var_m2 == (0.007, 0.023)
    assert (prop["rotational"].rotation_mean_rad, prop["rotational"].rotation_var_rad2) == (
        0.043,
        0.017,
    )
    ilqr = LOCOBOT_NOISE_MODELS["LoCoBot"]["ILQR"]
    cfg = ActuationNoiseConfig()
    # The MoveBy fractions are the ILQR std at multiplier 0.5 per habitat step.
    assert cfg.forward_std_frac == pytest.approx(
        0.5 * math.sqrt(ilqr["linear"].translation_var_m2[0]) / 0.25, abs=6e-4
    )
    assert cfg.lateral_std_frac == pytest.approx(
        0.5 * math.sqrt(ilqr["linear"].translation_var_m2[1]) / 0.25, abs=6e-4
    )
    assert cfg.yaw_std_per_m == pytest.approx(
        0.5 * math.sqrt(ilqr["linear"].rotation_var_rad2) / 0.25, abs=6e-4
    )
    assert cfg.turn_std_frac == pytest.approx(
        0.5 * math.sqrt(ilqr["rotational"].rotation_var_rad2) / (math.pi / 6), abs=6e-4
    )


def test_discrete_forward_noise_statistics():
    cfg = ActuationNoiseConfig()  # LoCoBot Proportional, multiplier 0.5
    rng = np.random.default_rng(0)
    ms = [sample_discrete_motion(rng, cfg, forward_m=0.25) for _ in range(20000)]
    along = np.array([m.along_m for m in ms])
    left = np.array([m.left_m for m in ms])
    turn = np.array([m.turn_rad for m in ms])
    f = _trunc_std_factor()
    assert along.mean() == pytest.approx(0.25 + 0.5 * 0.017, abs=0.001)
    assert along.std() == pytest.approx(0.5 * math.sqrt(0.007) * f, rel=0.03)
    assert left.mean() == pytest.approx(-0.5 * 0.042, abs=0.0015)  # habitat's +X = right
    assert left.std() == pytest.approx(0.5 * math.sqrt(0.023) * f, rel=0.03)
    assert turn.mean() == pytest.approx(0.5 * 0.031, abs=0.002)
    assert turn.std() == pytest.approx(0.5 * math.sqrt(0.026) * f, rel=0.03)
    # 3-sigma truncation of the raw draw.
    assert along.max() <= 0.25 + 0.5 * (0.017 + 3 * math.sqrt(0.007)) + 1e-12


def test_discrete_turn_noise_overshoots_both_ways():
    cfg = ActuationNoiseConfig()
    rng = np.random.default_rng(1)
    th = math.radians(30)
    left = np.array([sample_discrete_motion(rng, cfg, turn_rad=th).turn_rad for _ in range(8000)])
    right = np.array([sample_discrete_motion(rng, cfg, turn_rad=-th).turn_rad for _ in range(8000)])
    assert left.mean() == pytest.approx(th + 0.5 * 0.043, abs=0.0015)
    assert right.mean() == pytest.approx(-th - 0.5 * 0.043, abs=0.0015)
    assert left.std() == pytest.approx(0.5 * math.sqrt(0.017) * _trunc_std_factor(), rel=0.04)
    off = dataclasses.replace(cfg, noise_multiplier=0.0)
    m = sample_discrete_motion(rng, off, turn_rad=th)
    assert (m.along_m, m.left_m, m.turn_rad) == (0.0, 0.0, th)


def test_move_by_noise_is_proportional():
    cfg = ActuationNoiseConfig()
    rng = np.random.default_rng(2)
    ms = [sample_move_by(rng, cfg, 0.4, 0.2) for _ in range(20000)]
    f = _trunc_std_factor()
    along = np.array([m.along_m for m in ms])
    assert along.mean() == pytest.approx(0.4, abs=0.002)
    assert along.std() == pytest.approx(0.4 * 0.155 * f, rel=0.03)
    assert np.std([m.left_m for m in ms]) == pytest.approx(0.4 * 0.141 * f, rel=0.03)
    assert np.std([m.turn_first_rad for m in ms]) == pytest.approx(0.2 * 0.105 * f, rel=0.03)
    assert np.std([m.turn_rad for m in ms]) == pytest.approx(0.4 * 0.126 * f, rel=0.03)
    zero = sample_move_by(rng, cfg, 0.0, 0.0)
    assert (zero.along_m, zero.left_m, zero.turn_rad, zero.turn_first_rad) == (0, 0, 0, 0)


# ------------------------------------------------------------------ odometry


def test_odometry_drift_variance_grows_linearly():
    cfg = OdometryNoiseConfig(xy_std_per_step_m=0.01, yaw_std_per_step_rad=0.002)
    trials, steps = 2000, 40
    err = np.zeros((trials, steps, 3))
    for t in range(trials):
        odo = Odometry(cfg)
        odo.reset((1.0, 2.0), 0.3, np.random.default_rng(t))
        for k in range(steps):
            odo.update(0.0, 0.0, 0.0)
            err[t, k] = (odo.xy[0] - 1.0, odo.xy[1] - 2.0, odo.yaw_rad - 0.3)
    var = err.var(axis=0)
    n = np.arange(1, steps + 1)
    # Standing still: var(x) = var(y) = n * 0.01**2, var(yaw) = n * 0.002**2.
    np.testing.assert_allclose(var[[9, 19, 39], 0], n[[9, 19, 39]] * 1e-4, rtol=0.1)
    np.testing.assert_allclose(var[[9, 19, 39], 1], n[[9, 19, 39]] * 1e-4, rtol=0.1)
    np.testing.assert_allclose(var[[9, 19, 39], 2], n[[9, 19, 39]] * 4e-6, rtol=0.1)
    slope = np.polyfit(n, var[:, 0], 1)[0]
    assert slope == pytest.approx(1e-4, rel=0.08)


def test_odometry_integrates_true_motion_exactly_without_noise():
    odo = Odometry(OdometryNoiseConfig().scaled(0.0))
    odo.reset((0.0, 0.0), math.pi / 2, np.random.default_rng(0))
    odo.update(1.0, 0.5, -math.pi / 2)  # 1 m along +y, 0.5 m to its left (-x)
    np.testing.assert_allclose(odo.xy, [-0.5, 1.0], atol=1e-12)
    assert odo.yaw_rad == pytest.approx(0.0, abs=1e-12)


def test_odometry_error_grows_with_distance():
    cfg = OdometryNoiseConfig(xy_std_per_step_m=0.0, yaw_std_per_step_rad=0.0, yaw_std_per_m=0.0)
    ex = []
    for t in range(3000):
        odo = Odometry(cfg)
        odo.reset((0.0, 0.0), 0.0, np.random.default_rng(t))
        odo.update(0.25, 0.0, 0.0)
        ex.append(odo.xy[0] - 0.25)
    assert np.std(ex) == pytest.approx(0.02 * 0.25, rel=0.05)


# ------------------------------------------------------------------ presets, settings, seeds


def test_presets_share_one_source_of_numbers():
    clean, std, x2 = (NoiseConfig.preset(n) for n in ("clean", "standard", "2x"))
    assert clean == NoiseConfig() and clean.is_clean and not std.is_clean
    assert std == NoiseConfig(
        DepthNoiseConfig(), RgbNoiseConfig(), ActuationNoiseConfig(), OdometryNoiseConfig()
    )
    assert x2.depth is not None and x2.rgb is not None and x2.actuation is not None
    assert x2.odometry is not None
    assert x2.depth.disparity_noise_std == 2 * DepthNoiseConfig().disparity_noise_std
    assert x2.depth.quantization_subpixel == 8 and x2.depth.max_range_m == 10.0
    assert x2.rgb.gaussian_std == pytest.approx(0.2)
    assert x2.actuation.noise_multiplier == pytest.approx(1.0)
    assert x2.odometry.xy_std_per_m == pytest.approx(0.04)
    with pytest.raises(ConfigError, match="noise level"):
        NoiseConfig.preset("loud")


def test_noise_settings_from_json():
    std = NoiseConfig.preset("standard")
    assert noise_config_from(None) == NoiseConfig()
    assert noise_config_from("2x") == NoiseConfig.preset("2x")
    assert noise_config_from(std.to_dict()) == std
    c = noise_config_from({"level": "standard", "rgb": None, "depth": {"edge_dropout_prob": 0.5}})
    assert c.rgb is None and c.depth is not None and c.depth.edge_dropout_prob == 0.5
    assert c.odometry == OdometryNoiseConfig()
    assert noise_config_from({"odometry": True}) == NoiseConfig(odometry=OdometryNoiseConfig())
    for bad, match in [
        ({"depth": {"nope": 1}}, "unknown keys"),
        ({"lidar": {}}, "unknown noise model"),
        ({"rgb": {"gaussian_std": -1}}, "gaussian_std"),
        ({"actuation": {"controller": "PID"}}, "controller"),
        (3, "level name"),
    ]:
        with pytest.raises(ConfigError, match=match):
            noise_config_from(bad, "task.noise")
    with pytest.raises(ConfigError, match="NoiseConfig"):
        SimConfig(noise="standard")  # type: ignore[arg-type]


def test_noise_streams_are_seeded_by_seed_and_episode():
    a = noise_rng(0, "ep-1", 1).standard_normal(4)
    np.testing.assert_array_equal(a, noise_rng(0, "ep-1", 1).standard_normal(4))
    assert not np.array_equal(a, noise_rng(0, "ep-2", 1).standard_normal(4))
    assert not np.array_equal(a, noise_rng(1, "ep-1", 1).standard_normal(4))
    assert not np.array_equal(a, noise_rng(0, "ep-1", 2).standard_normal(4))


def test_build_configs_reads_noise_from_task_settings_and_sim_overrides():
    from anyimagenav.apps.agent_runner import build_configs

    _, sim, _ = build_configs({"task": {"noise": "standard"}})
    assert sim.noise == NoiseConfig.preset("standard")
    _, sim, _ = build_configs({"task": {"noise": "standard"}, "sim": {"noise": "clean"}})
    assert sim.noise.is_clean
    _, sim, _ = build_configs({"sim": {"noise.level": "2x", "noise.rgb": None, "seed": 3}})
    assert sim.noise == dataclasses.replace(NoiseConfig.preset("2x"), rgb=None) and sim.seed == 3
    _, sim, _ = build_configs({})
    assert sim.noise.is_clean
    with pytest.raises(ConfigError, match=r"task\.noise"):
        build_configs({"task": {"noise": "loud"}})


def test_habitat_adapter_refuses_noise_it_does_not_apply():
    from anyimagenav.sim.habitat import HabitatSimulator

    with pytest.raises(ConfigError, match=r"does not apply SimConfig\.noise"):
        HabitatSimulator("scene.glb", SimConfig(noise=NoiseConfig.preset("standard")))


# ------------------------------------------------------------------ the simulator

SMALL = SensorConfig(width=32, height=24)


@pytest.fixture(scope="module")
def room():
    pytest.importorskip("open3d")
    return box_room()


def _episode(eid: str = "ep-0", settings: TaskSettings | None = None):
    goal = camera_world_from_cam([1.5, 0.5, 0.88], 0.0)
    return make_episode(
        [-1.5, 0.0, 0.0],
        0.0,
        goal,
        SMALL.intrinsics,
        episode_id=eid,
        geodesic_distance_m=3.0,
        settings=settings,
    )


ACTIONS = [
    A.MOVE_FORWARD,
    A.TURN_LEFT,
    MoveBy(0.3, -0.4),
    A.LOOK_DOWN,
    A.TURN_RIGHT,
    A.MOVE_FORWARD,
]


def _rollout(sim: MeshSimulator, ep) -> list[Observation]:
    out = [sim.reset(ep)]
    out += [sim.step(a) for a in ACTIONS]
    return out


def test_noise_is_off_by_default_and_observations_are_the_noiseless_renders(room):
    assert SimConfig().noise.is_clean
    default = MeshSimulator(room, SimConfig(sensor=SMALL), nthreads=1)
    explicit = MeshSimulator(
        room, SimConfig(sensor=SMALL, noise=NoiseConfig.preset("clean")), nthreads=1
    )
    ep = _episode()
    for a, b in zip(_rollout(default, ep), _rollout(explicit, ep)):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        np.testing.assert_array_equal(a.world_from_cam, b.world_from_cam)
    # The noiseless observation is the exact render at the exact pose, after exact motion.
    sim = MeshSimulator(room, SimConfig(sensor=SMALL), nthreads=1)
    sim.reset(ep)
    obs = sim.step(A.MOVE_FORWARD)
    assert sim.state.position_xyz[0] == pytest.approx(-1.25, abs=1e-12)
    np.testing.assert_array_equal(obs.world_from_cam, sim.agent_world_from_cam())
    rgb, depth, _ = sim.renderer.render(sim.agent_world_from_cam(), SMALL.intrinsics)
    np.testing.assert_array_equal(obs.rgb, rgb)
    np.testing.assert_array_equal(obs.depth_m, np.where(np.isfinite(depth), depth, 0))


def test_noisy_simulator_is_reproducible_per_episode_and_models_are_independent(room):
    cfg = SimConfig(sensor=SMALL, noise=NoiseConfig.preset("standard"), seed=7)
    ep = _episode("ep-a")
    a = _rollout(MeshSimulator(room, cfg, nthreads=1), ep)
    sim_b = MeshSimulator(room, cfg, nthreads=1)
    _rollout(sim_b, _episode("ep-other"))  # another episode first: no carry-over
    b = _rollout(sim_b, ep)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.rgb, y.rgb)
        np.testing.assert_array_equal(x.depth_m, y.depth_m)
        np.testing.assert_array_equal(x.world_from_cam, y.world_from_cam)
    c = _rollout(MeshSimulator(room, cfg, nthreads=1), _episode("ep-b"))
    assert not np.array_equal(a[-1].depth_m, c[-1].depth_m)
    # Turning the RGB model off changes neither the depth nor the motion draws.
    no_rgb = dataclasses.replace(cfg, noise=dataclasses.replace(cfg.noise, rgb=None))
    d = _rollout(MeshSimulator(room, no_rgb, nthreads=1), ep)
    for x, y in zip(a, d):
        np.testing.assert_array_equal(x.depth_m, y.depth_m)
        np.testing.assert_array_equal(x.world_from_cam, y.world_from_cam)


def test_noisy_step_moves_inexactly_and_odometry_drifts_from_the_truth(room):
    cfg = SimConfig(sensor=SMALL, noise=NoiseConfig.preset("2x"), seed=1)
    sim = MeshSimulator(room, cfg, nthreads=1)
    obs0 = sim.reset(_episode())
    np.testing.assert_array_equal(obs0.world_from_cam, sim.agent_world_from_cam())  # starts exact
    obs = sim.step(A.MOVE_FORWARD)
    x, y, _ = sim.state.position_xyz
    assert (x, y) != (pytest.approx(-1.25, abs=1e-6), pytest.approx(0.0, abs=1e-6))
    for _ in range(5):
        obs = sim.step(A.MOVE_FORWARD)
    true = sim.agent_world_from_cam()
    assert not np.allclose(obs.world_from_cam, true)
    assert obs.world_from_cam[2, 3] == pytest.approx(true[2, 3])  # height is exact
    rgb, depth, _ = sim.renderer.render(true, SMALL.intrinsics)
    assert not np.array_equal(obs.depth_m, np.where(np.isfinite(depth), depth, 0))
    assert not np.array_equal(obs.rgb, rgb)


class _Forward:
    """A plain agent: ``n`` forward moves, then STOP; it remembers the poses it was given."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.poses: list[np.ndarray] = []

    def reset(self, goal_image: np.ndarray, goal_intrinsics: CameraIntrinsics | None = None):
        self.t = 0
        self.poses = []

    def act(self, observation: Observation):
        self.poses.append(observation.world_from_cam)
        self.t += 1
        return A.STOP if self.t > self.n else A.MOVE_FORWARD


def test_metrics_use_the_true_pose_not_the_drifting_odometry(room):
    noise = NoiseConfig(odometry=OdometryNoiseConfig().scaled(20.0))
    sim = MeshSimulator(room, SimConfig(sensor=SMALL, noise=noise), nthreads=1)
    agent = _Forward(8)
    ep = _episode()
    res = run_episode(sim, ep, agent, success_distance_m=1.0, max_steps=50)
    goal_xy = ep.goal_world_from_cam[:2, 3]
    true_xy = np.array(sim.state.position_xyz[:2])
    assert true_xy[0] == pytest.approx(-1.5 + 8 * 0.25, abs=1e-9)  # motion itself exact
    assert res.eps_pos_m == pytest.approx(position_error_m(true_xy, goal_xy), abs=1e-12)
    odo_err = position_error_m(agent.poses[-1][:2, 3], goal_xy)
    assert abs(odo_err - res.eps_pos_m) > 1e-3  # the agent's own pose is off
    assert res.path_length_m == pytest.approx(2.0, abs=1e-9)


# ------------------------------------------------------------------ goal camera


def test_goal_camera_exposure_and_white_balance_reach_the_goal_photo(room):
    plain = MeshSimulator(room, SimConfig(sensor=SMALL), nthreads=1)
    plain.reset(_episode())
    base = plain.goal_image().rgb
    gc = GoalCameraConfig(exposure_ev=1.0, white_balance_rgb=(1.0, 0.5, 1.0))
    sim = MeshSimulator(room, SimConfig(sensor=SMALL), nthreads=1)
    sim.reset(_episode(settings=TaskSettings(goal_camera=gc)))
    expected = np.clip(np.rint(base * np.array([2.0, 1.0, 2.0])), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(sim.goal_image().rgb, expected)


def test_tone_gamma_is_exact_and_jpeg_loses_more_at_low_quality():
    img = np.array([[[0, 64, 255], [128, 16, 200]]], dtype=np.uint8)
    assert apply_tone_gamma(img, 1.0) is img
    # 255 * (64 / 255) ** 0.5 = 127.75; 255 * (16 / 255) ** 0.5 = 63.87; 200 -> 225.83
    np.testing.assert_array_equal(
        apply_tone_gamma(img, 2.0), np.array([[[0, 128, 255], [181, 64, 226]]], dtype=np.uint8)
    )
    np.testing.assert_array_equal(
        apply_tone_gamma(apply_tone_gamma(img, 0.5), 1.0), [[[0, 16, 255], [64, 1, 157]]]
    )
    y, x = np.mgrid[0:64, 0:64]
    photo = np.stack([x * 4, y * 4, (x + y) * 2], axis=-1).astype(np.uint8)  # smooth ramps
    out = jpeg_round_trip(photo, 95)
    assert out.shape == photo.shape and out.dtype == np.uint8
    err = {
        q: float(np.abs(jpeg_round_trip(photo, q).astype(float) - photo).mean()) for q in (10, 95)
    }
    assert 0.0 < err[95] < 1.0 < 4.0 < err[10]  # measured 0.60 and 6.19 grey levels


def test_goal_camera_tone_and_jpeg_reach_the_goal_photo(room):
    plain = MeshSimulator(room, SimConfig(sensor=SMALL), nthreads=1)
    plain.reset(_episode())
    base = plain.goal_image().rgb
    gc = GoalCameraConfig(exposure_ev=1.0, gamma=2.0, jpeg_quality=40)
    sim = MeshSimulator(room, SimConfig(sensor=SMALL), nthreads=1)
    sim.reset(_episode(settings=TaskSettings(goal_camera=gc)))
    expected = jpeg_round_trip(
        apply_tone_gamma(apply_exposure_white_balance(base, 1.0, (1.0, 1.0, 1.0)), 2.0), 40
    )
    np.testing.assert_array_equal(sim.goal_image().rgb, expected)
    assert not np.array_equal(expected, base)


def test_goal_camera_settings_validate_and_round_trip_through_the_episode_file():
    gc = GoalCameraConfig(
        hfov_deg=60.0,
        height_m=1.3,
        exposure_ev=-0.5,
        white_balance_rgb=[1.1, 1, 0.9],
        gamma=1.2,
        jpeg_quality=70,
    )
    assert gc.white_balance_rgb == (1.1, 1.0, 0.9) and not gc.is_default
    ep = _episode(settings=TaskSettings(goal_camera=gc))
    d = episode_to_dict(ep)
    assert d["settings"]["goal_camera"]["hfov_deg"] == 60.0
    assert episode_from_dict(d).settings.goal_camera == gc
    assert "goal_camera" not in episode_to_dict(_episode())["settings"]
    for field, value in [("gamma", 0.1), ("gamma", True), ("jpeg_quality", 0),
                         ("jpeg_quality", 101), ("jpeg_quality", 50.5), ("jpeg_quality", True)]:  # fmt: skip
        with pytest.raises(ConfigError, match=f"GoalCameraConfig.{field}"):
            GoalCameraConfig(**{field: value})  # type: ignore[arg-type]
    bads = [{"hfov_deg": 200}, {"white_balance_rgb": [1, 1]}, {"zoom": 2}, {"jpeg_quality": 0}]
    for bad in bads:
        d2 = episode_to_dict(ep)
        d2["settings"]["goal_camera"] = bad
        with pytest.raises(ConfigError, match="goal_camera"):
            episode_from_dict(d2)


def test_imagenav_generation_uses_the_goal_camera():
    pytest.importorskip("open3d")
    scene = ProceduralScene(3, ProceduralSceneConfig(texture_size=32, photo_size=32))
    cfg = SimConfig(sensor=SensorConfig(width=32, height=32))
    gc = GoalCameraConfig(hfov_deg=60.0, height_m=1.3)
    eps = generate_episodes(
        scene,
        "imagenav",
        2,
        seed=0,
        sim_config=cfg,
        difficulties=("easy",),
        settings=TaskSettings(goal_camera=gc),
    )
    for ep in eps:
        assert ep.goal_intrinsics == CameraIntrinsics.from_hfov(32, 32, 60.0)
        assert ep.goal_camera_height_m == pytest.approx(1.3, abs=0.12)  # floor may step
        assert ep.settings.goal_camera == gc
    same = generate_episodes(scene, "imagenav", 2, seed=0, sim_config=cfg, difficulties=("easy",))
    assert all(e.goal_intrinsics == cfg.sensor.intrinsics for e in same)
    assert all(e.goal_camera_height_m == pytest.approx(0.88, abs=0.12) for e in same)
