"""Backends by name: built-in ``"module:Class"`` targets, user registrations, entry points.

One namespace holds both kinds of backend; each entry knows whether it is a
``"feature"`` or a ``"geometry"`` backend::

    from anyimagenav.backends import registry

    feats = registry.create_feature_backend("handcrafted", stride_px=16)
    geom = registry.create_geometry_backend("weightfree")
    registry.available("geometry")  # ['da3', 'pi3', 'vggt', 'weightfree']
    registry.create("vggt", device="cuda")  # any kind, by name

Built-in names map to ``"module:Class"`` strings, so listing and looking up
names imports nothing heavy; the class is imported only by :func:`create`.
Third-party packages add backends through the entry-point group
``anyimagenav.backends`` (entry point name = registry key, value =
``"module:Class"``), e.g. in their ``pyproject.toml``::

    [project.entry-points."anyimagenav.backends"]
    my-geometry = "my_pkg.geometry:MyGeometry"

An entry point's kind is read from the loaded class (a class with
``extract`` is a feature backend, one with ``infer`` a geometry backend).

Components take backend *instances*; only the reference agent resolves names.
The module-level functions use one default :class:`BackendRegistry`; build
your own instance for isolation (tests, plug-in sandboxes).
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, cast

from anyimagenav.backends.base import FeatureBackend, GeometryBackend
from anyimagenav.errors import BackendError, ConfigError, format_choices

__all__ = [
    "BUILTIN_BACKENDS",
    "DEFAULT_FEATURE_BACKEND",
    "DEFAULT_GEOMETRY_BACKEND",
    "ENTRY_POINT_GROUP",
    "BackendKind",
    "BackendRegistry",
    "BackendSpec",
    "available",
    "create",
    "create_feature_backend",
    "create_geometry_backend",
    "default_registry",
    "register",
    "resolve",
]

BackendKind = Literal["feature", "geometry"]
_KINDS: tuple[BackendKind, ...] = ("feature", "geometry")

ENTRY_POINT_GROUP = "anyimagenav.backends"
"""Entry-point group third-party packages use to add backends."""

DEFAULT_FEATURE_BACKEND = "handcrafted"
"""The feature backend that needs no weights."""
DEFAULT_GEOMETRY_BACKEND = "weightfree"
"""The geometry backend that needs no weights (keyframe depth + odometry)."""


@dataclass(frozen=True, slots=True)
class BackendSpec:
    """One registry entry."""

    name: str
    """Registry key, e.g. ``"vggt"``."""
    kind: BackendKind | None
    """``"feature"`` or ``"geometry"``; None for an entry point not loaded yet."""
    target: str | type
    """``"module:Class"`` (imported on use) or the class itself."""
    origin: Literal["builtin", "registered", "entry-point"]
    """Where the entry came from."""


# name -> (kind, "module:Class"). Strings only: nothing is imported until create().
BUILTIN_BACKENDS: dict[str, tuple[BackendKind, str]] = {
    "handcrafted": ("feature", "anyimagenav.backends.features.handcrafted:HandcraftedFeatures"),
    "efficientnet-lite0": (
        "feature",
        "anyimagenav.backends.features.efficientnet:EfficientNetLite0Features",
    ),
    "dinov2": ("feature", "anyimagenav.backends.features.dinov2:DINOv2Features"),
    "clip": ("feature", "anyimagenav.backends.features.clip:CLIPFeatures"),
    "weightfree": ("geometry", "anyimagenav.backends.geometry.weightfree:WeightFreeGeometry"),
    "da3": ("geometry", "anyimagenav.backends.geometry.da3:DepthAnything3Geometry"),
    "vggt": ("geometry", "anyimagenav.backends.geometry.vggt:VGGTGeometry"),
    "pi3": ("geometry", "anyimagenav.backends.geometry.pi3:Pi3Geometry"),
}


def _check_kind(kind: object) -> BackendKind:
    if kind not in _KINDS:
        raise ConfigError(f"kind must be one of {format_choices(_KINDS)}, got {kind!r}")
    return kind  # type: ignore[return-value]  # narrowed by the membership test


def _check_target(name: str, target: object) -> str | type:
    if isinstance(target, type):
        return target
    if isinstance(target, str):
        module, sep, attr = target.partition(":")
        if sep and module and attr and ":" not in attr:
            return target
    raise ConfigError(
        f"backend {name!r}: target must be a class or a 'module:Class' string, got {target!r}"
    )


def _kind_of_class(cls: type) -> BackendKind | None:
    if callable(getattr(cls, "extract", None)):
        return "feature"
    if callable(getattr(cls, "infer", None)):
        return "geometry"
    return None


def _import_target(name: str, target: str | type) -> type:
    if isinstance(target, type):
        return target
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        # A missing optional package inside the module surfaces as the adapter's own
        # MissingDependencyError (via require); this branch is a target that does not exist.
        if exc.name is not None and module_name.startswith(exc.name):
            raise BackendError(
                f"backend {name!r} points to {target!r}, but module {module_name!r} "
                f"cannot be found ({exc})"
            ) from exc
        raise
    obj = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError as exc:
            raise BackendError(
                f"backend {name!r} points to {target!r}, but {module_name!r} has no {attr!r}"
            ) from exc
    if not isinstance(obj, type):
        raise BackendError(f"backend {name!r}: {target!r} is not a class")
    return obj


class BackendRegistry:
    """Name -> backend class, for both kinds.

    Args:
        builtins: Entries to start from (name -> (kind, ``"module:Class"``));
            defaults to :data:`BUILTIN_BACKENDS`.
        entry_points: Whether to also look up the ``anyimagenav.backends``
            entry-point group (read on each lookup, never at import).
    """

    def __init__(
        self,
        builtins: dict[str, tuple[BackendKind, str]] | None = None,
        *,
        entry_points: bool = True,
    ) -> None:
        source = BUILTIN_BACKENDS if builtins is None else builtins
        self._specs: dict[str, BackendSpec] = {}
        for name, (kind, target) in source.items():
            self._specs[name] = BackendSpec(
                name, _check_kind(kind), _check_target(name, target), "builtin"
            )
        self._use_entry_points = entry_points

    # -- entries --------------------------------------------------------------------

    def _entry_point_specs(self) -> dict[str, BackendSpec]:
        if not self._use_entry_points:
            return {}
        found: dict[str, BackendSpec] = {}
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            found[ep.name] = BackendSpec(ep.name, None, ep.value, "entry-point")
        return found

    def _all_specs(self) -> dict[str, BackendSpec]:
        # Explicit registrations and built-ins win over entry points of the same name.
        specs = self._entry_point_specs()
        specs.update(self._specs)
        return specs

    def register(
        self,
        name: str,
        target: str | type,
        *,
        kind: BackendKind,
        overwrite: bool = False,
    ) -> None:
        """Add a backend under ``name``.

        Args:
            name: Registry key (non-empty, no whitespace).
            target: The class, or ``"module:Class"`` imported on first use.
            kind: ``"feature"`` or ``"geometry"``.
            overwrite: Replace an existing entry of that name.

        Raises:
            ConfigError: Bad name, target or kind, or the name is taken and
                ``overwrite`` is False.
        """
        if not isinstance(name, str) or not name or any(c.isspace() for c in name):
            raise ConfigError(
                f"backend name must be a non-empty string without spaces, got {name!r}"
            )
        kind = _check_kind(kind)
        checked = _check_target(name, target)
        if isinstance(checked, type):
            found = _kind_of_class(checked)
            if found is not None and found != kind:
                raise ConfigError(
                    f"backend {name!r}: {checked.__name__} looks like a {found} backend, "
                    f"not a {kind} backend"
                )
        if name in self._specs and not overwrite:
            raise ConfigError(f"backend {name!r} is already registered; pass overwrite=True")
        self._specs[name] = BackendSpec(name, kind, checked, "registered")

    def unregister(self, name: str) -> None:
        """Remove a registered (or built-in) entry.

        Raises:
            ConfigError: ``name`` is not registered here.
        """
        if name not in self._specs:
            raise ConfigError(f"no backend {name!r} to unregister")
        del self._specs[name]

    # -- lookup ---------------------------------------------------------------------

    def available(self, kind: BackendKind | None = None) -> list[str]:
        """Sorted backend names, optionally of one kind.

        Listing all names imports nothing; filtering by ``kind`` loads the
        class of entry-point backends (whose kind is unknown until then).
        """
        specs = self._all_specs()
        if kind is None:
            return sorted(specs)
        kind = _check_kind(kind)
        names = []
        for name, spec in specs.items():
            spec_kind = spec.kind
            if spec_kind is None:
                try:
                    spec_kind = _kind_of_class(_import_target(name, spec.target))
                except (ImportError, BackendError):
                    continue
            if spec_kind == kind:
                names.append(name)
        return sorted(names)

    def spec(self, name: str) -> BackendSpec:
        """The entry for ``name``.

        Raises:
            ConfigError: Not a string, or an unknown name; the message lists the
                available ones.
        """
        specs = self._all_specs()
        if not isinstance(name, str):
            raise ConfigError(
                f"backend name must be a string, got {type(name).__name__} {name!r}; "
                f"available: {format_choices(list(specs))}"
            )
        if name not in specs:
            raise ConfigError(f"unknown backend {name!r}; available: {format_choices(list(specs))}")
        return specs[name]

    def resolve(self, name: str, kind: BackendKind | None = None) -> type:
        """Import and return the class registered as ``name``.

        Raises:
            ConfigError: Unknown name, or not of ``kind``.
            BackendError: The target module or class does not exist.
            MissingDependencyError: The backend's optional package is missing.
        """
        spec = self.spec(name)
        if kind is not None:
            kind = _check_kind(kind)
            if spec.kind is not None and spec.kind != kind:
                raise ConfigError(
                    f"backend {name!r} is a {spec.kind} backend, not a {kind} backend; "
                    f"{kind} backends: {format_choices(self.available(kind))}"
                )
        cls = _import_target(name, spec.target)
        if kind is not None and spec.kind is None and _kind_of_class(cls) != kind:
            raise ConfigError(
                f"entry-point backend {name!r} ({cls.__name__}) is not a {kind} backend"
            )
        return cls

    def create(self, name: str, /, **options: object) -> FeatureBackend | GeometryBackend:
        """Instantiate backend ``name`` with ``options`` as keyword arguments."""
        return self._create(name, None, options)

    def create_feature_backend(
        self, name: str = DEFAULT_FEATURE_BACKEND, /, **options: object
    ) -> FeatureBackend:
        """Instantiate feature backend ``name`` (default ``"handcrafted"``)."""
        return cast(FeatureBackend, self._create(name, "feature", options))

    def create_geometry_backend(
        self, name: str = DEFAULT_GEOMETRY_BACKEND, /, **options: object
    ) -> GeometryBackend:
        """Instantiate geometry backend ``name`` (default ``"weightfree"``)."""
        return cast(GeometryBackend, self._create(name, "geometry", options))

    def _create(
        self, name: str, kind: BackendKind | None, options: dict[str, object]
    ) -> FeatureBackend | GeometryBackend:
        cls = self.resolve(name, kind)
        factory = cast(Callable[..., object], cls)
        try:
            backend = factory(**options)
        except TypeError as exc:
            raise ConfigError(f"backend {name!r} ({cls.__name__}): bad options ({exc})") from exc
        found = _kind_of_class(type(backend))
        if found is None:
            raise BackendError(
                f"backend {name!r} ({cls.__name__}) has neither extract() nor infer(); "
                "see anyimagenav.backends.base for the protocols"
            )
        return cast("FeatureBackend | GeometryBackend", backend)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._all_specs()


default_registry = BackendRegistry()
"""The registry behind the module-level functions."""


def available(kind: BackendKind | None = None) -> list[str]:
    """Sorted names in the default registry (see :meth:`BackendRegistry.available`)."""
    return default_registry.available(kind)


def register(name: str, target: str | type, *, kind: BackendKind, overwrite: bool = False) -> None:
    """Add a backend to the default registry (see :meth:`BackendRegistry.register`)."""
    default_registry.register(name, target, kind=kind, overwrite=overwrite)


def resolve(name: str, kind: BackendKind | None = None) -> type:
    """Import the class of ``name`` (see :meth:`BackendRegistry.resolve`)."""
    return default_registry.resolve(name, kind)


def create(name: str, /, **options: object) -> FeatureBackend | GeometryBackend:
    """Instantiate backend ``name`` of either kind from the default registry.

    Raises:
        ConfigError: Unknown name (the message lists the available ones) or bad options.
        BackendError: The target cannot be imported or is not a backend.
        MissingDependencyError: The backend's optional package is not installed.
    """
    return default_registry.create(name, **options)


def create_feature_backend(
    name: str = DEFAULT_FEATURE_BACKEND, /, **options: object
) -> FeatureBackend:
    """Instantiate a feature backend (default ``"handcrafted"``) from the default registry."""
    return default_registry.create_feature_backend(name, **options)


def create_geometry_backend(
    name: str = DEFAULT_GEOMETRY_BACKEND, /, **options: object
) -> GeometryBackend:
    """Instantiate a geometry backend (default ``"weightfree"``) from the default registry."""
    return default_registry.create_geometry_backend(name, **options)
