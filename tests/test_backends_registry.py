"""Backend registry: built-in names, kinds, registration, entry points, errors."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import subprocess
import sys

import numpy as np
import pytest

from anyimagenav.backends import registry
from anyimagenav.backends.base import FeatureMap, MultiViewPrediction
from anyimagenav.backends.features.handcrafted import HandcraftedFeatures
from anyimagenav.backends.geometry.weightfree import WeightFreeGeometry
from anyimagenav.backends.registry import BackendRegistry
from anyimagenav.errors import BackendError, ConfigError


class _MyFeatures:
    name = "mine"

    def __init__(self, scale: float = 1.0) -> None:
        self.scale = scale

    def extract(self, rgb: np.ndarray) -> FeatureMap:
        return FeatureMap(np.ones((1, 1, 2), np.float32) * self.scale, 8.0, (8, 8))


class _MyGeometry:
    name = "mygeom"

    def infer(self, views: object) -> MultiViewPrediction:  # pragma: no cover - not called
        raise NotImplementedError


class _NotABackend:
    def __init__(self) -> None:
        pass


def test_builtin_names_and_kinds() -> None:
    reg = BackendRegistry(entry_points=False)
    assert reg.available() == [
        "clip",
        "da3",
        "dinov2",
        "efficientnet-lite0",
        "handcrafted",
        "pi3",
        "vggt",
        "weightfree",
    ]
    assert reg.available("feature") == ["clip", "dinov2", "efficientnet-lite0", "handcrafted"]
    assert reg.available("geometry") == ["da3", "pi3", "vggt", "weightfree"]
    assert registry.DEFAULT_FEATURE_BACKEND in reg.available("feature")
    assert registry.DEFAULT_GEOMETRY_BACKEND in reg.available("geometry")


def test_builtin_targets_name_the_adapter_classes() -> None:
    expected = {
        "handcrafted": "HandcraftedFeatures",
        "efficientnet-lite0": "EfficientNetLite0Features",
        "dinov2": "DINOv2Features",
        "clip": "CLIPFeatures",
        "weightfree": "WeightFreeGeometry",
        "da3": "DepthAnything3Geometry",
        "vggt": "VGGTGeometry",
        "pi3": "Pi3Geometry",
    }
    for name, cls_name in expected.items():
        kind, target = registry.BUILTIN_BACKENDS[name]
        module, _, attr = target.partition(":")
        assert attr == cls_name
        package = "features" if kind == "feature" else "geometry"
        assert module.startswith(f"anyimagenav.backends.{package}.")
        # Where the adapter module exists, the class must be there (imports no weights).
        if importlib.util.find_spec(module) is not None:
            assert registry.resolve(name).__name__ == cls_name


def test_create_defaults_and_options() -> None:
    feats = registry.create_feature_backend()
    assert isinstance(feats, HandcraftedFeatures)
    geom = registry.create_geometry_backend("weightfree", min_inliers=20)
    assert isinstance(geom, WeightFreeGeometry)
    assert geom.config.min_inliers == 20
    any_kind = registry.create("handcrafted", stride_px=8)
    assert isinstance(any_kind, HandcraftedFeatures)
    assert any_kind.config.stride_px == 8


def test_unknown_name_lists_available() -> None:
    with pytest.raises(ConfigError) as info:
        registry.create("vggt2")
    msg = str(info.value)
    assert "vggt2" in msg
    for name in ("handcrafted", "weightfree", "vggt", "pi3"):
        assert repr(name) in msg


def test_wrong_kind_is_refused() -> None:
    with pytest.raises(ConfigError, match="geometry backend, not a feature backend"):
        registry.create_feature_backend("weightfree")
    with pytest.raises(ConfigError, match="feature backend, not a geometry backend"):
        registry.create_geometry_backend("handcrafted")


def test_bad_options_raise_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown option"):
        registry.create("handcrafted", no_such_option=1)
    with pytest.raises(ConfigError):
        registry.create("handcrafted", stride_px=7)


def test_register_class_and_string() -> None:
    reg = BackendRegistry(builtins={}, entry_points=False)
    reg.register("mine", _MyFeatures, kind="feature")
    reg.register(
        "hc", "anyimagenav.backends.features.handcrafted:HandcraftedFeatures", kind="feature"
    )
    assert reg.available() == ["hc", "mine"]
    assert "mine" in reg and "nope" not in reg
    made = reg.create_feature_backend("mine", scale=2.0)
    assert isinstance(made, _MyFeatures) and made.scale == 2.0
    assert isinstance(reg.create("hc"), HandcraftedFeatures)
    assert reg.spec("mine").origin == "registered"
    reg.unregister("mine")
    assert reg.available() == ["hc"]
    with pytest.raises(ConfigError):
        reg.unregister("mine")


def test_register_rejects_bad_entries() -> None:
    reg = BackendRegistry(builtins={}, entry_points=False)
    reg.register("g", _MyGeometry, kind="geometry")
    with pytest.raises(ConfigError, match="already registered"):
        reg.register("g", _MyGeometry, kind="geometry")
    reg.register("g", _MyGeometry, kind="geometry", overwrite=True)
    with pytest.raises(ConfigError, match="looks like a geometry backend"):
        reg.register("f", _MyGeometry, kind="feature")
    for bad_target in ("no_colon", "a:b:c", ":Cls", "mod:", 3):
        with pytest.raises(ConfigError, match="module:Class"):
            reg.register("x", bad_target, kind="feature")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="kind"):
        reg.register("x", _MyFeatures, kind="depth")  # type: ignore[arg-type]
    for bad_name in ("", "two words", 5):
        with pytest.raises(ConfigError, match="name"):
            reg.register(bad_name, _MyFeatures, kind="feature")  # type: ignore[arg-type]


def test_missing_target_module_or_class_is_backend_error() -> None:
    reg = BackendRegistry(builtins={}, entry_points=False)
    reg.register("ghost", "anyimagenav.no_such_module:Ghost", kind="feature")
    with pytest.raises(BackendError, match="cannot be found"):
        reg.create("ghost")
    reg.register("ghost2", "anyimagenav.backends.registry:NoSuchClass", kind="feature")
    with pytest.raises(BackendError, match="has no"):
        reg.create("ghost2")
    reg.register("notcls", "anyimagenav.backends.registry:available", kind="feature")
    with pytest.raises(BackendError, match="not a class"):
        reg.create("notcls")
    reg.register("plain", _NotABackend, kind="feature")
    with pytest.raises(BackendError, match="neither extract"):
        reg.create("plain")


def test_entry_points_are_found_and_typed_by_their_class(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    eps = [
        importlib.metadata.EntryPoint(
            name="thirdparty-feats",
            value="anyimagenav.backends.features.handcrafted:HandcraftedFeatures",
            group=registry.ENTRY_POINT_GROUP,
        ),
        importlib.metadata.EntryPoint(
            name="weightfree",  # shadowed by the built-in of the same name
            value="anyimagenav.backends.features.handcrafted:HandcraftedFeatures",
            group=registry.ENTRY_POINT_GROUP,
        ),
        importlib.metadata.EntryPoint(
            name="broken", value="anyimagenav.nowhere:X", group=registry.ENTRY_POINT_GROUP
        ),
    ]

    def fake_entry_points(*, group: str) -> list[importlib.metadata.EntryPoint]:
        return eps if group == registry.ENTRY_POINT_GROUP else []

    monkeypatch.setattr(registry.importlib.metadata, "entry_points", fake_entry_points)
    reg = BackendRegistry()
    assert "thirdparty-feats" in reg.available()
    assert "thirdparty-feats" in reg.available("feature")
    assert "thirdparty-feats" not in reg.available("geometry")
    assert "broken" in reg.available() and "broken" not in reg.available("feature")
    assert reg.spec("thirdparty-feats").origin == "entry-point"
    assert isinstance(reg.create_feature_backend("thirdparty-feats"), HandcraftedFeatures)
    with pytest.raises(ConfigError, match="not a geometry backend"):
        reg.create_geometry_backend("thirdparty-feats")
    assert isinstance(reg.create("weightfree"), WeightFreeGeometry)


def test_registry_lookup_imports_nothing_heavy() -> None:
    code = (
        "import sys\n"
        "from anyimagenav import backends\n"
        "from anyimagenav.backends import registry\n"
        "registry.available(); registry.available('geometry'); registry.default_registry.spec('vggt')\n"
        "heavy = [m for m in ('torch', 'cv2', 'open3d', 'transformers') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
