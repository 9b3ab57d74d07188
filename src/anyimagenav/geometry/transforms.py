"""SE(3) and Sim(3) transforms as 4x4 numpy arrays.

Names carry direction: ``a_from_b`` maps coordinates in frame ``b`` to frame
``a``, so ``a_from_c = a_from_b @ b_from_c`` reads right to left. World is Z-up
and yaw is counter-clockwise about +Z from +X (``docs/conventions.md``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_array, as_finite_float, as_pose, as_rotation
from anyimagenav.errors import DegenerateInputError, ShapeError

__all__ = [
    "camera_yaw_pitch",
    "compose",
    "invert_se3",
    "look_at",
    "make_pose",
    "rot_x",
    "rot_y",
    "rot_z",
    "transform_points",
    "transform_points_blas_free",
    "wrap_angle",
    "yaw_of",
]


def rot_x(angle_rad: float) -> NDArray[np.float64]:
    """(3, 3) rotation by ``angle_rad`` about +X (right-handed).

    Raises:
        ShapeError: ``angle_rad`` is not a real number.
        DegenerateInputError: It is not finite.
    """
    a = as_finite_float("angle_rad", angle_rad)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> NDArray[np.float64]:
    """(3, 3) rotation by ``angle_rad`` about +Y (right-handed).

    Raises:
        ShapeError: ``angle_rad`` is not a real number.
        DegenerateInputError: It is not finite.
    """
    a = as_finite_float("angle_rad", angle_rad)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> NDArray[np.float64]:
    """(3, 3) rotation by ``angle_rad`` about +Z (right-handed).

    Raises:
        ShapeError: ``angle_rad`` is not a real number.
        DegenerateInputError: It is not finite.
    """
    a = as_finite_float("angle_rad", angle_rad)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_pose(rotation: ArrayLike, translation: ArrayLike) -> NDArray[np.float64]:
    """Stack a (3, 3) rotation and a (3,) translation into a (4, 4) rigid transform.

    Raises:
        ShapeError: Wrong shapes.
        ConventionError: ``rotation`` is not in SO(3).
    """
    rot = as_rotation("rotation", rotation)
    t = as_array("translation", translation, (3,))
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = t
    return pose


def invert_se3(pose: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a (4, 4) rigid transform, ``b_from_a`` from ``a_from_b``.

    Uses the closed form ``[R^T, -R^T t]``, exact for rigid transforms.
    """
    p = as_pose("pose", pose)
    out = np.eye(4)
    rt = p[:3, :3].T
    out[:3, :3] = rt
    out[:3, 3] = -rt @ p[:3, 3]
    return out


def compose(*poses: ArrayLike) -> NDArray[np.float64]:
    """Matrix product of (4, 4) transforms, left to right: ``compose(a_from_b, b_from_c)``.

    Raises:
        DegenerateInputError: Called with no transforms.
    """
    if not poses:
        raise DegenerateInputError("compose: needs at least one transform")
    out = as_array("poses[0]", poses[0], (4, 4))
    for i, p in enumerate(poses[1:], start=1):
        out = out @ as_array(f"poses[{i}]", p, (4, 4))
    return out


def transform_points(a_from_b: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]:
    """Apply a (4, 4) transform (rigid or similarity) to (N, 3) points."""
    t = as_array("a_from_b", a_from_b, (4, 4))
    pts = as_array("points_b", points_b, (None, 3))
    out: NDArray[np.float64] = pts @ t[:3, :3].T + t[:3, 3]
    return out


def transform_points_blas_free(
    a_from_b: NDArray[np.float64], points_b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N, 3) points mapped by a (4, 4) or (3, 4) transform, without a BLAS call.

    numpy's (N, 3) @ (3, 3) goes through multi-threaded BLAS, which on a shared
    CPU (or right after open3d's ray casting) was 5-40x slower than these nine
    multiply-adds (DESIGN.md section 5). No validation: for inner loops.
    """
    out = np.empty((points_b.shape[0], 3))
    x, y, z = points_b[:, 0], points_b[:, 1], points_b[:, 2]
    for r in range(3):
        out[:, r] = a_from_b[r, 0] * x + a_from_b[r, 1] * y + a_from_b[r, 2] * z + a_from_b[r, 3]
    return out


def wrap_angle(angle_rad: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Wrap an angle (or array of angles) to [-pi, pi).

    Raises:
        ShapeError: Not a real number or a numeric array.
        DegenerateInputError: A NaN or infinite angle (it has no wrapped value).
    """
    if np.ndim(angle_rad) == 0:
        a: float | NDArray[np.float64] = as_finite_float("angle_rad", angle_rad)
    else:
        arr = np.asarray(angle_rad)
        if arr.dtype.kind not in "iuf":
            raise ShapeError("angle_rad", "real numbers", f"dtype {arr.dtype}")
        if not np.isfinite(arr).all():
            raise DegenerateInputError("angle_rad must be finite (it holds NaN or inf)")
        a = arr.astype(np.float64)
    wrapped = (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return np.asarray(wrapped, dtype=np.float64)


def camera_yaw_pitch(world_from_cam: ArrayLike) -> tuple[float, float]:
    """Yaw and pitch (radians) of an OpenCV camera's optical axis in the Z-up world.

    Yaw is the heading of the optical axis (camera +z) projected on the ground
    plane, counter-clockwise from world +X; pitch is its elevation, positive
    looking up.

    Raises:
        DegenerateInputError: The optical axis is vertical, so yaw is undefined.
    """
    pose = as_pose("world_from_cam", world_from_cam)
    fwd = pose[:3, 2]
    horiz = math.hypot(fwd[0], fwd[1])
    if horiz < 1e-9:
        raise DegenerateInputError("world_from_cam: the optical axis is vertical, yaw is undefined")
    return math.atan2(fwd[1], fwd[0]), math.atan2(fwd[2], horiz)


def yaw_of(world_from_cam: ArrayLike) -> float:
    """Yaw (radians, CCW about +Z from +X) of an OpenCV camera's optical axis."""
    return camera_yaw_pitch(world_from_cam)[0]


def look_at(
    eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)
) -> NDArray[np.float64]:
    """``world_from_cam`` of an OpenCV camera at ``eye`` looking at ``target``.

    The camera's +z points at the target, +x to the right and +y down in the
    image, relative to ``up`` (world +Z by default).

    Raises:
        DegenerateInputError: ``eye == target`` or the view direction is parallel to ``up``.
    """
    e = as_array("eye", eye, (3,))
    t = as_array("target", target, (3,))
    u = as_array("up", up, (3,))
    z = t - e
    nz = float(np.linalg.norm(z))
    if nz < 1e-12:
        raise DegenerateInputError("look_at: eye and target coincide")
    z /= nz
    x = np.cross(z, u)
    nx = float(np.linalg.norm(x))
    if nx < 1e-9:
        raise DegenerateInputError("look_at: view direction is parallel to up")
    x /= nx
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, e
    return pose
