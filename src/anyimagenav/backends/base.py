"""Backend seams: dense feature extractors and multi-view geometry models.

A backend is a :class:`typing.Protocol` plus a result dataclass. Components
receive backend *instances*; only the reference agent resolves names through
:mod:`anyimagenav.backends.registry`. Any class with the right methods is a
backend; :mod:`anyimagenav.testing` has conformance checks for them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import as_array, as_pose, as_poses, check_image
from anyimagenav.errors import BackendError, ShapeError
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "FeatureBackend",
    "FeatureMap",
    "GeometryBackend",
    "GeometryView",
    "MultiViewPrediction",
]


@dataclass(frozen=True, slots=True, eq=False)
class FeatureMap:
    """Dense patch features of one image.

    Feature ``features[i, j]`` describes the image patch whose centre lies at
    pixel ``((j + 0.5) * stride_px, (i + 0.5) * stride_px)`` of an image of
    ``image_size`` (width, height) pixels.
    """

    features: NDArray[np.float32]
    """(h, w, d) float32 descriptors, not necessarily normalised."""
    stride_px: float
    """Patch stride in pixels of the *input* image."""
    image_size: tuple[int, int]
    """(width, height) of the image the features refer to."""

    def __post_init__(self) -> None:
        feats = self.features
        if not isinstance(feats, np.ndarray) or feats.ndim != 3 or min(feats.shape) == 0:
            raise ShapeError(
                "features", "a non-empty (h, w, d) array", getattr(feats, "shape", feats)
            )
        if feats.dtype != np.float32:
            raise ShapeError("features", "dtype float32", feats.dtype)
        if not np.all(np.isfinite(feats)):
            raise ShapeError("features", "finite values", "NaN or inf")
        if not self.stride_px > 0:
            raise ShapeError("stride_px", "> 0", self.stride_px)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(h, w) of the patch grid."""
        return (int(self.features.shape[0]), int(self.features.shape[1]))


@runtime_checkable
class FeatureBackend(Protocol):
    """Dense feature extractor: RGB image in, patch-feature grid out."""

    name: str
    """Registry key or a descriptive name."""

    def extract(self, rgb: NDArray[np.uint8]) -> FeatureMap:
        """Return dense features of an (H, W, 3) uint8 image."""
        ...


@dataclass(frozen=True, slots=True, eq=False)
class GeometryView:
    """One input view of a multi-view geometry model.

    Keyframes know their depth, intrinsics and pose; the goal image usually has
    only ``rgb`` (and sometimes intrinsics).
    """

    rgb: NDArray[np.uint8]
    """(H, W, 3) uint8 image."""
    depth_m: NDArray[np.float32] | None = None
    """(H, W) metric z-depth, 0 = invalid; None when unknown."""
    intrinsics: CameraIntrinsics | None = None
    """Pinhole intrinsics at ``rgb``'s resolution; None when unknown."""
    world_from_cam: NDArray[np.float64] | None = None
    """(4, 4) recorded camera-to-world pose (odometry); None when unknown."""

    def __post_init__(self) -> None:
        rgb = check_image("rgb", self.rgb, channels=3, dtype=np.uint8)
        if self.depth_m is not None:
            depth = check_image("depth_m", self.depth_m, channels=None)
            if depth.shape != rgb.shape[:2]:
                raise ShapeError("depth_m", f"shape {rgb.shape[:2]} (same as rgb)", depth.shape)
        if self.intrinsics is not None and (self.intrinsics.width, self.intrinsics.height) != (
            rgb.shape[1],
            rgb.shape[0],
        ):
            raise ShapeError(
                "intrinsics",
                f"size {rgb.shape[1]}x{rgb.shape[0]} (from rgb)",
                f"{self.intrinsics.width}x{self.intrinsics.height}",
            )
        if self.world_from_cam is not None:
            object.__setattr__(
                self, "world_from_cam", as_pose("world_from_cam", self.world_from_cam)
            )


PoseFrame = Literal["view0", "world"]


@dataclass(frozen=True, slots=True, eq=False)
class MultiViewPrediction:
    """What a geometry model says about N views.

    ``frame == "view0"``: poses are in the model's own frame, re-anchored so
    view 0 is the identity, at the model's arbitrary scale (foundation
    models); metric alignment is left to :class:`~anyimagenav.geometry.Sim3Aligner`.
    ``frame == "world"``: poses are already metric, in the world frame of the
    input views' ``world_from_cam`` (the weight-free backend), and the
    localizer skips the alignment.
    """

    world_from_cam: NDArray[np.float64]
    """(N, 4, 4) predicted camera-to-world poses, OpenCV axes, in ``frame``."""
    intrinsics: tuple[CameraIntrinsics, ...]
    """N predicted (or passed-through) intrinsics at each input's resolution."""
    frame: PoseFrame = "view0"
    """Which frame ``world_from_cam`` is expressed in (see class docstring)."""
    pose_valid: NDArray[np.bool_] | None = None
    """(N,) False where the model could not pose a view (its pose is then identity)."""
    depth: NDArray[np.float32] | None = None
    """(N, H, W) predicted depth in the model's scale, when the model gives it."""
    depth_confidence: NDArray[np.float32] | None = None
    """(N, H, W) per-pixel confidence (higher is better), when available."""
    attention_scores: NDArray[np.float64] | None = None
    """(N,) raw cross-view attention of each view to the reference view 0 (Eq. 7 input)."""
    feature_scores: NDArray[np.float64] | None = None
    """(N,) raw feature similarity of each view to the reference view 0 (Eq. 7 input)."""
    extras: dict[str, object] = field(default_factory=dict)
    """Backend-specific diagnostics (inlier counts, photometric scores, timings)."""

    def __post_init__(self) -> None:
        raw = np.asarray(self.world_from_cam, dtype=np.float64)
        if not np.all(np.isfinite(raw)):
            # A prediction is a backend's output: NaN here is the model failing, not bad input.
            raise BackendError("world_from_cam: the backend returned non-finite poses (NaN or inf)")
        poses = as_poses("world_from_cam", raw, atol=1e-4)
        n = poses.shape[0]
        if n == 0:
            raise ShapeError("world_from_cam", "at least one view", poses.shape)
        object.__setattr__(self, "world_from_cam", poses)
        if len(self.intrinsics) != n:
            raise ShapeError("intrinsics", f"{n} entries", len(self.intrinsics))
        if self.frame not in ("view0", "world"):
            raise ShapeError("frame", "'view0' or 'world'", self.frame)
        valid = np.ones(n, bool) if self.pose_valid is None else np.asarray(self.pose_valid, bool)
        if valid.shape != (n,):
            raise ShapeError("pose_valid", f"shape ({n},)", valid.shape)
        object.__setattr__(self, "pose_valid", valid)
        for name in ("attention_scores", "feature_scores"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, as_array(name, value, (n,)))
        for name in ("depth", "depth_confidence"):
            value = getattr(self, name)
            if value is not None:
                if not isinstance(value, np.ndarray) or value.ndim != 3 or value.shape[0] != n:
                    raise ShapeError(name, f"({n}, H, W)", getattr(value, "shape", value))
                if not np.all(np.isfinite(value)):
                    raise ShapeError(name, "finite values", "NaN or inf")

    @property
    def n_views(self) -> int:
        """Number of views N."""
        return int(self.world_from_cam.shape[0])


@runtime_checkable
class GeometryBackend(Protocol):
    """Multi-view geometry model: N views in, N camera poses (and scores) out."""

    name: str
    """Registry key or a descriptive name."""

    def infer(self, views: Sequence[GeometryView]) -> MultiViewPrediction:
        """Register ``views`` jointly; view 0 is the reference."""
        ...
