"""Tests for the error hierarchy, optional imports and the shared types."""

from __future__ import annotations

import math

import numpy as np
import pytest

import anyimagenav
from anyimagenav import errors
from anyimagenav._optional import is_available, require
from anyimagenav.errors import (
    AnyImageNavError,
    BackendError,
    ConfigError,
    ConventionError,
    DegenerateInputError,
    MissingDependencyError,
    ShapeError,
)
from anyimagenav.types import CameraIntrinsics, Observation

# --- errors ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "builtin"),
    [
        (ShapeError, ValueError),
        (ConventionError, ValueError),
        (DegenerateInputError, ValueError),
        (ConfigError, ValueError),
        (MissingDependencyError, ImportError),
        (BackendError, RuntimeError),
    ],
)
def test_error_hierarchy(cls: type[Exception], builtin: type[Exception]) -> None:
    assert issubclass(cls, AnyImageNavError)
    assert issubclass(cls, builtin)
    exc = ShapeError("x", "(3,)", (2,)) if cls is ShapeError else cls("boom")
    with pytest.raises(builtin):
        raise exc
    with pytest.raises(AnyImageNavError):
        raise exc


def test_errors_exported_at_top_level() -> None:
    for name in errors.__all__:
        assert getattr(anyimagenav, name) is getattr(errors, name)


def test_shape_error_payload_and_message() -> None:
    exc = ShapeError("world_from_cam", "(4, 4)", (3, 3))
    assert exc.name == "world_from_cam"
    assert exc.expected == "(4, 4)"
    assert exc.actual == (3, 3)
    assert str(exc) == "world_from_cam: expected (4, 4), got (3, 3)"


# --- optional imports --------------------------------------------------------------------


def test_require_names_the_extra() -> None:
    with pytest.raises(MissingDependencyError) as info:
        require("anyimagenav_no_such_module", extra="dinov2", purpose="The DINOv2 backend")
    msg = str(info.value)
    assert "pip install 'anyimagenav[dinov2]'" in msg
    assert "The DINOv2 backend" in msg
    assert "anyimagenav_no_such_module" in msg
    assert isinstance(info.value.__cause__, ImportError)
    assert isinstance(info.value, ImportError)  # `except ImportError` keeps working


def test_require_hint_for_packages_off_the_index() -> None:
    if is_available("vggt"):
        pytest.skip("vggt is installed here")
    with pytest.raises(
        MissingDependencyError, match=r"git\+https://github\.com/facebookresearch/vggt"
    ):
        require("vggt.models", extra="vggt", purpose="The VGGT backend")


def test_require_returns_the_module() -> None:
    mod = require("json", extra="none", purpose="test")
    assert mod.dumps([1]) == "[1]"
    assert is_available("json")
    assert not is_available("anyimagenav_no_such_module")


# --- CameraIntrinsics -------------------------------------------------------------------


def test_intrinsics_from_hfov_numbers() -> None:
    k = CameraIntrinsics.from_hfov(640, 480, 90.0)
    assert k.fx == pytest.approx(320.0)  # (W/2) / tan(45 deg)
    assert k.fy == k.fx
    assert (k.cx, k.cy) == (320.0, 240.0)
    assert k.hfov_deg == pytest.approx(90.0)
    assert k.vfov_deg == pytest.approx(math.degrees(2 * math.atan(240 / 320)))
    np.testing.assert_allclose(k.K, [[320, 0, 320], [0, 320, 240], [0, 0, 1]])
    # Instance ImageNav v1: 640x480, HFOV 79.
    k79 = CameraIntrinsics.from_hfov(640, 480, 79.0)
    assert k79.fx == pytest.approx(320.0 / math.tan(math.radians(39.5)))
    assert k79.fx == pytest.approx(388.19, abs=0.01)
    k60 = CameraIntrinsics.from_hfov(256, 256, 60.0)
    assert k60.fx == pytest.approx(128.0 * math.sqrt(3.0))


def test_intrinsics_scaled() -> None:
    k = CameraIntrinsics.from_hfov(640, 480, 90.0).scaled(320, 240)
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == pytest.approx(
        (160.0, 160.0, 160.0, 120.0, 320, 240)
    )
    assert k.hfov_deg == pytest.approx(90.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fx": 0.0}, "focal"),
        ({"fy": -1.0}, "focal"),
        ({"fx": math.nan}, "fx"),
        ({"cy": math.inf}, "cy"),
        ({"width": 0}, "width and height"),
    ],
)
def test_intrinsics_validation(kwargs: dict[str, float], message: str) -> None:
    base = {"fx": 100.0, "fy": 100.0, "cx": 50.0, "cy": 50.0, "width": 100, "height": 100}
    base.update(kwargs)
    with pytest.raises(ConfigError, match=message):
        CameraIntrinsics(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize("hfov", [0.0, 180.0, -10.0, 200.0])
def test_intrinsics_from_hfov_bad(hfov: float) -> None:
    with pytest.raises(ConfigError, match="hfov_deg"):
        CameraIntrinsics.from_hfov(64, 64, hfov)


# --- Observation ---------------------------------------------------------------------------


def _obs(**overrides: object) -> Observation:
    k = CameraIntrinsics.from_hfov(4, 3, 90.0)
    args: dict[str, object] = {
        "rgb": np.zeros((3, 4, 3), dtype=np.uint8),
        "depth_m": np.ones((3, 4), dtype=np.float32),
        "world_from_cam": np.eye(4),
        "intrinsics": k,
    }
    args.update(overrides)
    return Observation(**args)  # type: ignore[arg-type]


def test_observation_valid() -> None:
    obs = _obs(step=3, timestamp_s=0.5)
    assert (obs.height, obs.width) == (3, 4)
    assert obs.depth_m.dtype == np.float32
    assert obs.world_from_cam.dtype == np.float64
    assert obs.step == 3


def test_observation_invalid_depth_replaced_by_zero() -> None:
    depth = np.array(
        [[1.0, np.nan, 2.0, -1.0], [np.inf, 0.0, 3.0, 4.0], [5.0, 6.0, -np.inf, 7.0]],
        dtype=np.float32,
    )
    obs = _obs(depth_m=depth)
    expected = np.array([[1, 0, 2, 0], [0, 0, 3, 4], [5, 6, 0, 7]], dtype=np.float32)
    np.testing.assert_array_equal(obs.depth_m, expected)
    assert obs.depth_m.dtype == np.float32
    assert np.isnan(depth[0, 1])  # the caller's array is not modified
    # float64 depth is accepted and stored as float32.
    assert _obs(depth_m=np.ones((3, 4))).depth_m.dtype == np.float32


@pytest.mark.parametrize(
    ("overrides", "error", "message"),
    [
        ({"rgb": np.zeros((3, 4), dtype=np.uint8)}, ShapeError, "rgb"),
        ({"rgb": np.zeros((3, 4, 4), dtype=np.uint8)}, ShapeError, "rgb"),
        ({"rgb": np.zeros((3, 4, 3), dtype=np.float32)}, ShapeError, "rgb"),
        ({"rgb": [[0]]}, ShapeError, "rgb"),
        ({"depth_m": np.ones((4, 3), dtype=np.float32)}, ShapeError, "depth_m"),
        ({"depth_m": np.ones((3, 4), dtype=np.int32)}, ShapeError, "depth_m"),
        ({"world_from_cam": np.eye(3)}, ShapeError, "world_from_cam"),
        ({"world_from_cam": np.diag([1.0, 1.0, 2.0, 1.0])}, ConventionError, "world_from_cam"),
        ({"world_from_cam": np.full((4, 4), np.nan)}, DegenerateInputError, "world_from_cam"),
        ({"intrinsics": CameraIntrinsics.from_hfov(8, 6, 90.0)}, ShapeError, "intrinsics"),
        ({"timestamp_s": math.nan}, DegenerateInputError, "timestamp_s"),
    ],
)
def test_observation_bad_input(
    overrides: dict[str, object], error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message):
        _obs(**overrides)


def test_observation_is_frozen() -> None:
    obs = _obs()
    with pytest.raises(AttributeError):
        obs.step = 5  # type: ignore[misc]
