"""Swappable backends: dense feature extractors and multi-view geometry models.

Protocols and result types live in :mod:`anyimagenav.backends.base`; names
resolve through :mod:`anyimagenav.backends.registry`::

    from anyimagenav import backends

    features = backends.create_feature_backend()  # "handcrafted", no weights
    geometry = backends.create_geometry_backend("weightfree")
    backends.available()  # every registered name

Importing this package loads no torch, OpenCV or model package; a backend
imports what it needs when it is constructed.
"""

from anyimagenav.backends.base import (
    FeatureBackend,
    FeatureMap,
    GeometryBackend,
    GeometryView,
    MultiViewPrediction,
)
from anyimagenav.backends.registry import (
    available,
    create,
    create_feature_backend,
    create_geometry_backend,
    register,
)

__all__ = [
    "FeatureBackend",
    "FeatureMap",
    "GeometryBackend",
    "GeometryView",
    "MultiViewPrediction",
    "available",
    "create",
    "create_feature_backend",
    "create_geometry_backend",
    "register",
]
