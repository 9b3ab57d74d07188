"""Input checks shared by every public function (internal).

Each check names the argument and what was expected, and raises the
library's own errors; none of them copies the array unless it must.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import ConventionError, DegenerateInputError, ShapeError

__all__ = [
    "as_array",
    "as_finite_float",
    "as_pose",
    "as_poses",
    "as_rotation",
    "check_finite",
    "check_image",
]


def as_finite_float(name: str, value: object) -> float:
    """A real, finite scalar as ``float``.

    Raises:
        ShapeError: ``value`` is not a real number (a string, a list, a bool, None).
        DegenerateInputError: It is NaN or infinite.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf":
            value = value.item()
        else:
            raise ShapeError(name, "a real number", repr(value))
    v = float(value)  # type: ignore[arg-type]
    if not math.isfinite(v):
        raise DegenerateInputError(f"{name} must be finite, got {v}")
    return v


# Tolerance for ||R^T R - I|| and det(R) = 1 on float64 rotations.
ROTATION_ATOL = 1e-6


def _shape_str(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"


def as_array(
    name: str,
    value: object,
    shape: Sequence[int | None],
    *,
    dtype: type | np.dtype = np.float64,
    finite: bool = True,
) -> NDArray[np.float64]:
    """Convert ``value`` to a float array of ``shape`` (``None`` = any size).

    Raises:
        ShapeError: Wrong rank or size, or not numeric.
        DegenerateInputError: ``finite`` and the array holds NaN or inf.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ShapeError(
            name, f"a numeric array of shape {_shape_str(shape)}", type(value).__name__
        ) from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise ShapeError(name, f"shape {_shape_str(shape)}", arr.shape)
    if finite:
        check_finite(name, arr)
    return arr


def check_finite(name: str, arr: NDArray[np.generic]) -> None:
    """Raise :class:`DegenerateInputError` if ``arr`` holds NaN or inf."""
    if not np.all(np.isfinite(arr)):
        raise DegenerateInputError(f"{name}: contains non-finite values (NaN or inf)")


def as_rotation(name: str, value: object, *, atol: float = ROTATION_ATOL) -> NDArray[np.float64]:
    """Return a (3, 3) float64 proper rotation, or raise.

    Raises:
        ShapeError: Not (3, 3).
        ConventionError: Not orthonormal, or a reflection (det = -1).
    """
    rot = as_array(name, value, (3, 3))
    err = float(np.abs(rot.T @ rot - np.eye(3)).max())
    if err > atol:
        raise ConventionError(f"{name}: rotation is not orthonormal (max |R^T R - I| = {err:.2e})")
    if np.linalg.det(rot) < 0:
        raise ConventionError(f"{name}: rotation has det = -1 (a reflection, not a rotation)")
    return rot


def as_pose(name: str, value: object, *, atol: float = ROTATION_ATOL) -> NDArray[np.float64]:
    """Return a (4, 4) float64 rigid transform, or raise.

    Raises:
        ShapeError: Not (4, 4).
        DegenerateInputError: Non-finite entries.
        ConventionError: Bottom row not ``[0, 0, 0, 1]`` or rotation block not in SO(3).
    """
    pose = as_array(name, value, (4, 4))
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ConventionError(f"{name}: bottom row must be [0, 0, 0, 1], got {pose[3].tolist()}")
    as_rotation(f"{name}[:3, :3]", pose[:3, :3], atol=atol)
    return pose


def as_poses(name: str, value: object, *, atol: float = ROTATION_ATOL) -> NDArray[np.float64]:
    """Return an (N, 4, 4) float64 stack of rigid transforms, or raise (see :func:`as_pose`)."""
    poses = as_array(name, value, (None, 4, 4))
    if not np.allclose(poses[:, 3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ConventionError(f"{name}: every bottom row must be [0, 0, 0, 1]")
    rots = poses[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", rots, rots) - np.eye(3)).max(initial=0.0)
    if err > atol:
        raise ConventionError(f"{name}: a rotation block is not orthonormal (max error {err:.2e})")
    if poses.shape[0] and np.any(np.linalg.det(rots) < 0):
        raise ConventionError(f"{name}: a rotation block has det = -1 (a reflection)")
    return poses


def check_image(
    name: str, value: object, *, channels: int | None, dtype: type | None = None
) -> NDArray[np.generic]:
    """Check an image array: (H, W) when ``channels`` is None else (H, W, channels).

    Raises:
        ShapeError: Wrong rank, channel count or dtype.
    """
    if not isinstance(value, np.ndarray):
        raise ShapeError(name, "a numpy array", type(value).__name__)
    want = 2 if channels is None else 3
    if value.ndim != want or (channels is not None and value.shape[2] != channels):
        exp = "(H, W)" if channels is None else f"(H, W, {channels})"
        raise ShapeError(name, exp, value.shape)
    if value.shape[0] == 0 or value.shape[1] == 0:
        raise ShapeError(name, "a non-empty image", value.shape)
    if dtype is not None and value.dtype != np.dtype(dtype):
        raise ShapeError(name, f"dtype {np.dtype(dtype)}", value.dtype)
    return value
