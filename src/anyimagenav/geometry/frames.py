"""Converters between the frame conventions met in practice.

- Ours: world Z-up, camera OpenCV (x right, y down, z forward).
- OpenGL / Habitat camera: x right, y up, z backward (looks along -z).
- Habitat world: Y-up; a Habitat point ``(x, y, z)`` is ``(x, -z, y)`` in ours.

Quaternion helpers carry their component order in the name.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array, as_pose, as_rotation
from anyimagenav.errors import DegenerateInputError

__all__ = [
    "OPENCV_FROM_OPENGL",
    "OURS_FROM_HABITAT",
    "habitat_pose_to_ours",
    "habitat_to_ours_points",
    "matrix_from_quat_wxyz",
    "matrix_from_quat_xyzw",
    "opencv_from_opengl_pose",
    "opengl_from_opencv_pose",
    "ours_pose_to_habitat",
    "ours_to_habitat_points",
    "quat_wxyz_from_matrix",
    "quat_xyzw_from_matrix",
]

OPENCV_FROM_OPENGL: NDArray[np.float64] = np.diag([1.0, -1.0, -1.0])
"""Camera axes change: an OpenGL-camera vector ``v`` is ``OPENCV_FROM_OPENGL @ v`` in OpenCV axes."""

OURS_FROM_HABITAT: NDArray[np.float64] = np.array(
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
)
"""World change: Habitat ``(x, y, z)`` (Y-up) maps to ours ``(x, -z, y)`` (Z-up)."""


def _pose_with_rot(rot: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = t
    return out


def opencv_from_opengl_pose(world_from_cam_gl: ArrayLike) -> NDArray[np.float64]:
    """``world_from_cam`` with OpenGL camera axes -> the same camera with OpenCV axes."""
    pose = as_pose("world_from_cam_gl", world_from_cam_gl)
    return _pose_with_rot(pose[:3, :3] @ OPENCV_FROM_OPENGL, pose[:3, 3])


def opengl_from_opencv_pose(world_from_cam_cv: ArrayLike) -> NDArray[np.float64]:
    """``world_from_cam`` with OpenCV camera axes -> the same camera with OpenGL axes."""
    pose = as_pose("world_from_cam_cv", world_from_cam_cv)
    return _pose_with_rot(pose[:3, :3] @ OPENCV_FROM_OPENGL, pose[:3, 3])


def habitat_to_ours_points(points_habitat: ArrayLike) -> NDArray[np.float64]:
    """(N, 3) Habitat world points (Y-up) -> (N, 3) points in our Z-up world."""
    pts = as_array("points_habitat", points_habitat, (None, 3))
    out: NDArray[np.float64] = pts @ OURS_FROM_HABITAT.T
    return out


def ours_to_habitat_points(points_ours: ArrayLike) -> NDArray[np.float64]:
    """(N, 3) points in our Z-up world -> (N, 3) Habitat world points (Y-up)."""
    pts = as_array("points_ours", points_ours, (None, 3))
    out: NDArray[np.float64] = pts @ OURS_FROM_HABITAT
    return out


def habitat_pose_to_ours(habitat_world_from_cam_gl: ArrayLike) -> NDArray[np.float64]:
    """A Habitat sensor pose (Y-up world, OpenGL camera) -> our ``world_from_cam``
    (Z-up world, OpenCV camera)."""
    pose = as_pose("habitat_world_from_cam_gl", habitat_world_from_cam_gl)
    rot = OURS_FROM_HABITAT @ pose[:3, :3] @ OPENCV_FROM_OPENGL
    return _pose_with_rot(rot, OURS_FROM_HABITAT @ pose[:3, 3])


def ours_pose_to_habitat(world_from_cam: ArrayLike) -> NDArray[np.float64]:
    """Our ``world_from_cam`` -> a Habitat sensor pose (Y-up world, OpenGL camera)."""
    pose = as_pose("world_from_cam", world_from_cam)
    rot = OURS_FROM_HABITAT.T @ pose[:3, :3] @ OPENCV_FROM_OPENGL
    return _pose_with_rot(rot, OURS_FROM_HABITAT.T @ pose[:3, 3])


def matrix_from_quat_wxyz(quat_wxyz: ArrayLike) -> NDArray[np.float64]:
    """(3, 3) rotation from a unit quaternion ``(w, x, y, z)`` (normalised first).

    Raises:
        DegenerateInputError: Zero-norm quaternion.
    """
    q = as_array("quat_wxyz", quat_wxyz, (4,))
    n = float(np.linalg.norm(q))
    if n < 1e-12:
        raise DegenerateInputError("quat_wxyz: zero-norm quaternion")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_from_quat_xyzw(quat_xyzw: ArrayLike) -> NDArray[np.float64]:
    """(3, 3) rotation from a unit quaternion ``(x, y, z, w)`` (Habitat episode files)."""
    q = as_array("quat_xyzw", quat_xyzw, (4,))
    return matrix_from_quat_wxyz(np.array([q[3], q[0], q[1], q[2]]))


def quat_wxyz_from_matrix(rotation: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` from a (3, 3) rotation."""
    r = as_rotation("rotation", rotation)
    tr = float(np.trace(r))
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array(
            [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        )
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array(
            [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
        )
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array(
            [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
        )
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_xyzw_from_matrix(rotation: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` from a (3, 3) rotation."""
    w, x, y, z = quat_wxyz_from_matrix(rotation)
    return np.array([x, y, z, w])
