"""Swappable backends: dense feature extractors and multi-view geometry models.

Importing this package loads no torch or model package.
"""

from anyimagenav.backends.base import (
    FeatureBackend,
    FeatureMap,
    GeometryBackend,
    GeometryView,
    MultiViewPrediction,
)

__all__ = ["FeatureBackend", "FeatureMap", "GeometryBackend", "GeometryView", "MultiViewPrediction"]
