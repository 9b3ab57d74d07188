"""Goal photos from files: the user's own picture instead of one the simulator renders.

An episode names its goal photo with ``goal_image_path``
(:class:`~anyimagenav.sim.episode.ImageNavEpisode`); its ``goal_intrinsics``
are then that photo's intrinsics and its ``goal_world_from_cam`` the pose used
only for scoring. :class:`~anyimagenav.sim.mesh_sim.MeshSimulator` and the
Habitat adapter read the photo at ``reset`` with :func:`load_goal_photo` and
render nothing.

A photo whose intrinsics are unknown gets :data:`DEFAULT_GOAL_HFOV_DEG` square
pixels from :func:`goal_photo_intrinsics`; an agent can instead be given no
intrinsics at all (``run_episode(..., give_goal_intrinsics=False)``), so that
the weight-free geometry backend searches the field of view itself.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._optional import require
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.types import CameraIntrinsics

__all__ = ["DEFAULT_GOAL_HFOV_DEG", "goal_photo_intrinsics", "load_goal_photo"]

DEFAULT_GOAL_HFOV_DEG = 79.0
"""Field of view assumed for a goal photo of unknown intrinsics: Instance ImageNav v1's
goal cameras and a typical phone's main camera (about 26 mm equivalent, 70-80 deg)."""


def load_goal_photo(
    path: str | os.PathLike[str],
    intrinsics: CameraIntrinsics | None = None,
    *,
    field: str = "goal_image_path",
) -> NDArray[np.uint8]:
    """Read a goal photo as ``(H, W, 3)`` uint8 RGB and check it against its intrinsics.

    Any format OpenCV reads works (PNG, JPEG, ...); grey images become RGB and
    an alpha channel is dropped.

    Args:
        path: The image file.
        intrinsics: The photo's intrinsics, when known: their ``width`` and
            ``height`` must be the image's.
        field: What the path is called where it came from (an episode field, a
            command-line option), for the error messages.

    Returns:
        The photo.

    Raises:
        ConfigError: No such file, or not an image OpenCV can decode (the message
            names ``field`` and the file).
        ShapeError: ``intrinsics`` are for another image size.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{field}: no such image file {str(p)!r}")
    cv2 = require("cv2", extra="core", purpose="reading goal photos")
    raw = np.fromfile(str(p), dtype=np.uint8)  # imdecode also reads non-ASCII paths
    img = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED) if raw.size else None
    if img is None:
        raise ConfigError(f"{field}: {str(p)!r} is not an image OpenCV can read")
    if img.dtype == np.uint16:
        img = (img // 257).astype(np.uint8)
    if img.dtype != np.uint8:
        raise ConfigError(f"{field}: {str(p)!r} has {img.dtype} pixels; expected 8-bit")
    if img.ndim == 2:
        rgb = np.repeat(img[:, :, None], 3, axis=2)
    elif img.shape[2] == 4:
        rgb = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    else:
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (
        rgb.shape[1],
        rgb.shape[0],
    ):
        raise ShapeError(
            f"intrinsics of {field} {str(p)!r}",
            f"the photo's size {rgb.shape[1]}x{rgb.shape[0]}",
            f"{intrinsics.width}x{intrinsics.height}",
        )
    out: NDArray[np.uint8] = np.ascontiguousarray(rgb)
    return out


def goal_photo_intrinsics(
    width: int,
    height: int,
    *,
    K: ArrayLike | None = None,
    hfov_deg: float | None = None,
    field: str = "goal_intrinsics",
) -> CameraIntrinsics:
    """Intrinsics of a ``width`` x ``height`` goal photo from a K matrix or a field of view.

    Args:
        width: Photo width in pixels.
        height: Photo height in pixels.
        K: A (3, 3) pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in
            pixels (principal point in the library's convention: pixel centres at
            +0.5, see ``docs/conventions.md``).
        hfov_deg: Horizontal field of view instead (square pixels, centred principal
            point). With neither, :data:`DEFAULT_GOAL_HFOV_DEG`.
        field: Name for the error messages.

    Returns:
        The intrinsics.

    Raises:
        ConfigError: Both ``K`` and ``hfov_deg``, or a field of view outside (0, 180).
        ShapeError: ``K`` is not (3, 3), not finite, or not a pinhole matrix.
    """
    if K is not None and hfov_deg is not None:
        raise ConfigError(f"{field}: give a K matrix or a field of view, not both")
    if K is not None:
        k = np.asarray(K, dtype=np.float64)
        if k.shape != (3, 3):
            raise ShapeError(field, "a (3, 3) K matrix", k.shape)
        if not np.all(np.isfinite(k)) or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1:
            raise ShapeError(field, "a pinhole K with last row [0, 0, 1]", k.tolist())
        return CameraIntrinsics(
            fx=float(k[0, 0]),
            fy=float(k[1, 1]),
            cx=float(k[0, 2]),
            cy=float(k[1, 2]),
            width=int(width),
            height=int(height),
        )
    hfov = DEFAULT_GOAL_HFOV_DEG if hfov_deg is None else float(hfov_deg)
    if not (math.isfinite(hfov) and 0.0 < hfov < 180.0):
        raise ConfigError(f"{field}: a field of view must be in (0, 180) degrees, got {hfov}")
    return CameraIntrinsics.from_hfov(int(width), int(height), hfov)
