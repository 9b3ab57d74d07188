"""Which pixels of a re-rendered view the source frame never saw: free-space consistency.

Forward-warping an RGB-D frame into another camera (the goal photo's, in the
photometric checks) fills every target pixel with the nearest *observed* surface
along its ray. Where the target camera looks at something the frame could not see
(the top of a table a lower camera saw edge-on, the floor behind a box seen from
higher up), the surface it would have hit is missing, and the warp fills the pixel
with what lies behind it: a view that disagrees with the photo at the right pose.

A target ray is trustworthy only if the frame saw through the space in front of the
surface it reached. Points on the ray between the target camera and that surface
are projected into the frame: a point that lies *behind* the frame's observed depth
at its pixel was hidden from the frame, so something the frame never saw may stand
there, and the pixel is marked unobserved. Points outside the frame's image, behind
its camera or on invalid depth say nothing (neutral). With several frames, a point is
hidden only if every frame that images it saw a nearer surface there.

Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry.transforms import invert_se3, transform_points_blas_free
from anyimagenav.types import CameraIntrinsics

__all__ = ["FreeSpaceSource", "VisibilityConfig", "unobserved_rays"]


@dataclass(frozen=True, slots=True)
class VisibilityConfig:
    """How the free-space test samples a target ray and what counts as hidden."""

    fractions: tuple[float, ...] = (0.5, 0.65, 0.8, 0.9)
    """Where on each ray the test looks, as fractions of the depth the warp put there
    (in (0, 1)): a missing surface at least 10 % in front of the background it exposed
    is found. Empty: no test."""
    rel_tol: float = 0.05
    """A point is hidden from a frame when its depth there exceeds the frame's observed
    depth by more than this fraction of it plus :attr:`abs_tol_m` (sensor noise and the
    nearest-pixel lookup)."""
    abs_tol_m: float = 0.05
    """Absolute part of that tolerance, metres."""

    def __post_init__(self) -> None:
        if not all(isinstance(f, (int, float)) and 0.0 < f < 1.0 for f in self.fractions):
            raise ConfigError(
                f"VisibilityConfig.fractions must lie in (0, 1), got {self.fractions!r}"
            )
        if not (self.rel_tol >= 0.0 and self.abs_tol_m >= 0.0):
            raise ConfigError("VisibilityConfig.rel_tol and abs_tol_m must be >= 0")


@dataclass(frozen=True, slots=True)
class FreeSpaceSource:
    """A frame as the free-space test needs it: its depth, intrinsics and pose."""

    depth_m: NDArray[np.float64]
    """(H, W) z-depth in metres; 0 or non-finite: invalid (neutral)."""
    intrinsics: CameraIntrinsics
    """Intrinsics at ``depth_m``'s size."""
    world_from_cam: NDArray[np.float64]
    """(4, 4) the frame's pose."""

    def __post_init__(self) -> None:
        d = self.depth_m
        if not (isinstance(d, np.ndarray) and d.ndim == 2):
            raise ShapeError("depth_m", "an (H, W) array", getattr(d, "shape", type(d).__name__))
        if (self.intrinsics.width, self.intrinsics.height) != (d.shape[1], d.shape[0]):
            raise ShapeError(
                "intrinsics",
                f"width x height {d.shape[1]} x {d.shape[0]} (the depth map's)",
                (self.intrinsics.width, self.intrinsics.height),
            )


def unobserved_rays(
    rays: NDArray[np.float64],
    depth: NDArray[np.float64],
    world_from_target: NDArray[np.float64],
    sources: Sequence[FreeSpaceSource],
    config: VisibilityConfig | None = None,
) -> NDArray[np.bool_]:
    """Which target rays pass through space no source frame saw before their surface.

    Args:
        rays: (N, 3) target-camera rays with z = 1 (``((u - cx) / fx, (v - cy) / fy, 1)``).
        depth: (N,) the z-depth the warp reached along each ray, metres (> 0).
        world_from_target: (4, 4) the target camera's pose.
        sources: The frames the warp came from.
        config: Sampling and tolerance (defaults: :class:`VisibilityConfig`).

    Returns:
        (N,) bool: True where some point in front of the reached surface was hidden
        from every source frame that images it (the pixel is unobserved).

    Raises:
        ShapeError: ``rays`` not (N, 3) or ``depth`` not (N,).
    """
    cfg = config or VisibilityConfig()
    rays = np.asarray(rays, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    if rays.ndim != 2 or rays.shape[1] != 3:
        raise ShapeError("rays", "an (N, 3) array", rays.shape)
    if depth.shape != (rays.shape[0],):
        raise ShapeError("depth", f"shape ({rays.shape[0]},)", depth.shape)
    n = rays.shape[0]
    out = np.zeros(n, dtype=bool)
    if n == 0 or not cfg.fractions or not sources:
        return out
    f = np.asarray(cfg.fractions, dtype=np.float64)
    # (N * F, 3) points in the target camera, then in the world.
    pts = (rays[:, None, :] * (depth[:, None] * f[None, :])[..., None]).reshape(-1, 3)
    world = transform_points_blas_free(np.asarray(world_from_target, dtype=np.float64), pts)
    seen = np.zeros(world.shape[0], dtype=bool)  # imaged by some source
    free = np.zeros(world.shape[0], dtype=bool)  # in front of what some source saw
    for src in sources:
        q = transform_points_blas_free(invert_se3(src.world_from_cam), world)
        z = q[:, 2]
        front = z > 1e-3
        safe = np.where(front, z, 1.0)
        k = src.intrinsics
        ui = np.floor(k.fx * q[:, 0] / safe + k.cx).astype(np.intp)
        vi = np.floor(k.fy * q[:, 1] / safe + k.cy).astype(np.intp)
        inside = front & (ui >= 0) & (ui < k.width) & (vi >= 0) & (vi < k.height)
        idx = np.flatnonzero(inside)
        d = src.depth_m[vi[idx], ui[idx]]
        valid = np.isfinite(d) & (d > 0)
        idx, d = idx[valid], d[valid]
        seen[idx] = True
        free[idx[z[idx] <= d * (1.0 + cfg.rel_tol) + cfg.abs_tol_m]] = True
    hidden = (seen & ~free).reshape(n, f.size)
    out[:] = hidden.any(axis=1)
    return out
