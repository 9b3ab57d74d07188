"""Pinhole projection and depth unprojection (OpenCV camera axes).

Pixel ``(u, v)`` is the continuous image coordinate; integer pixel ``(i, j)``
(row, column) has its centre at ``(u, v) = (j + 0.5, i + 0.5)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array, as_pose, check_image
from anyimagenav.errors import ShapeError
from anyimagenav.types import CameraIntrinsics

__all__ = ["pixel_rays", "project_points", "unproject_depth", "unproject_pixels"]


def project_points(
    points_cam: ArrayLike, intrinsics: CameraIntrinsics
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Project (N, 3) camera-frame points to (N, 2) continuous pixel coordinates.

    Returns:
        ``(uv, in_front)``: ``uv`` (N, 2) as ``(u, v)``; ``in_front`` (N,) is
        False for points with ``z <= 0``, whose ``uv`` is NaN-free but meaningless (0).
    """
    pts = as_array("points_cam", points_cam, (None, 3))
    z = pts[:, 2]
    in_front = z > 1e-12
    safe_z = np.where(in_front, z, 1.0)
    uv = np.empty((pts.shape[0], 2))
    uv[:, 0] = intrinsics.fx * pts[:, 0] / safe_z + intrinsics.cx
    uv[:, 1] = intrinsics.fy * pts[:, 1] / safe_z + intrinsics.cy
    uv[~in_front] = 0.0
    return uv, in_front


def unproject_pixels(
    uv: ArrayLike, depth_m: ArrayLike, intrinsics: CameraIntrinsics
) -> NDArray[np.float64]:
    """Lift (N, 2) pixel coordinates with (N,) z-depths to (N, 3) camera-frame points."""
    pix = as_array("uv", uv, (None, 2))
    z = as_array("depth_m", depth_m, (pix.shape[0],))
    out = np.empty((pix.shape[0], 3))
    out[:, 0] = (pix[:, 0] - intrinsics.cx) / intrinsics.fx * z
    out[:, 1] = (pix[:, 1] - intrinsics.cy) / intrinsics.fy * z
    out[:, 2] = z
    return out


def pixel_rays(intrinsics: CameraIntrinsics) -> NDArray[np.float64]:
    """(H, W, 3) camera-frame ray directions with z = 1 through every pixel centre.

    Scaling ray ``[i, j]`` by the z-depth at that pixel gives the 3-D point.
    """
    j = np.arange(intrinsics.width) + 0.5
    i = np.arange(intrinsics.height) + 0.5
    uu, vv = np.meshgrid(j, i)
    rays = np.empty((intrinsics.height, intrinsics.width, 3))
    rays[..., 0] = (uu - intrinsics.cx) / intrinsics.fx
    rays[..., 1] = (vv - intrinsics.cy) / intrinsics.fy
    rays[..., 2] = 1.0
    return rays


def unproject_depth(
    depth_m: NDArray[np.floating],
    intrinsics: CameraIntrinsics,
    world_from_cam: ArrayLike | None = None,
    *,
    stride: int = 1,
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Lift a depth image to 3-D points (valid pixels only).

    Args:
        depth_m: (H, W) z-depth in metres; 0, negative, NaN or inf are invalid.
        intrinsics: Intrinsics of the depth image.
        world_from_cam: Optional (4, 4) pose; points are returned in the world
            frame when given, in the camera frame otherwise.
        stride: Take every ``stride``-th row and column.

    Returns:
        ``(points, pixels)``: (M, 3) points and their (M, 2) integer ``(row, col)``.
    """
    depth = check_image("depth_m", depth_m, channels=None)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ShapeError(
            "depth_m", f"({intrinsics.height}, {intrinsics.width}) from intrinsics", depth.shape
        )
    if stride < 1:
        raise ShapeError("stride", ">= 1", stride)
    d = np.asarray(depth, dtype=np.float64)[::stride, ::stride]
    rows, cols = np.nonzero(np.isfinite(d) & (d > 0))
    z = d[rows, cols]
    rows, cols = rows * stride, cols * stride
    pts = np.empty((z.shape[0], 3))
    pts[:, 0] = (cols + 0.5 - intrinsics.cx) / intrinsics.fx * z
    pts[:, 1] = (rows + 0.5 - intrinsics.cy) / intrinsics.fy * z
    pts[:, 2] = z
    if world_from_cam is not None:
        pose = as_pose("world_from_cam", world_from_cam)
        pts = pts @ pose[:3, :3].T + pose[:3, 3]
    return pts, np.stack([rows, cols], axis=1)
