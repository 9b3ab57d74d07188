"""Conformance checks and pose assertions for backend authors (ours or yours).

Run the checks on any backend, like scikit-learn's ``check_estimator``::

    from anyimagenav.testing import check_feature_backend, check_geometry_backend

    check_feature_backend(MyFeatures())
    check_geometry_backend(MyGeometry(), metric_world=False)

Each check raises :class:`ConformanceError` (an ``AssertionError``) saying
what failed. The geometry check renders a small synthetic textured room with
known cameras in pure numpy (:class:`SyntheticRoom`, no open3d) and verifies
shapes, dtypes, finiteness, the frame convention, pose accuracy (optional),
determinism and the rejection of bad input.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anyimagenav._validate import as_pose
from anyimagenav.backends.base import (
    FeatureBackend,
    FeatureMap,
    GeometryBackend,
    GeometryView,
    MultiViewPrediction,
)
from anyimagenav.errors import AnyImageNavError, BackendError, ConfigError, ShapeError
from anyimagenav.geometry.transforms import invert_se3, look_at, yaw_of
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "Block",
    "ConformanceError",
    "GeometryCase",
    "SyntheticRoom",
    "assert_pose_close",
    "check_feature_backend",
    "check_geometry_backend",
    "make_geometry_case",
    "pose_error",
    "procedural_texture",
    "yaw_error_deg",
]


_T = TypeVar("_T")


class ConformanceError(AnyImageNavError, AssertionError):
    """A backend or pose failed a check of :mod:`anyimagenav.testing`."""


# ---------------------------------------------------------------------------------------
# Pose comparison
# ---------------------------------------------------------------------------------------


def pose_error(actual: ArrayLike, expected: ArrayLike) -> tuple[float, float]:
    """Position error (metres) and rotation error (degrees) between two poses.

    Args:
        actual: (4, 4) ``world_from_cam``.
        expected: (4, 4) ``world_from_cam``.

    Returns:
        ``(||t_a - t_e||, angle(R_e^T R_a))``.
    """
    a = as_pose("actual", actual, atol=1e-4)
    e = as_pose("expected", expected, atol=1e-4)
    pos = float(np.linalg.norm(a[:3, 3] - e[:3, 3]))
    rel = e[:3, :3].T @ a[:3, :3]
    cos = float(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
    return pos, math.degrees(math.acos(cos))


def yaw_error_deg(actual: ArrayLike, expected: ArrayLike) -> float:
    """Absolute yaw difference of two cameras' optical axes, wrapped to [0, 180] degrees."""
    diff = yaw_of(actual) - yaw_of(expected)
    return abs(math.degrees((diff + math.pi) % (2.0 * math.pi) - math.pi))


def assert_pose_close(
    actual: ArrayLike,
    expected: ArrayLike,
    *,
    pos_atol_m: float,
    rot_atol_deg: float,
    what: str = "pose",
) -> None:
    """Raise :class:`ConformanceError` unless two ``world_from_cam`` poses agree.

    Args:
        actual: (4, 4) pose under test.
        expected: (4, 4) reference pose.
        pos_atol_m: Largest allowed camera-centre distance (metres).
        rot_atol_deg: Largest allowed rotation angle between them (degrees).
        what: Name used in the message.
    """
    pos, rot = pose_error(actual, expected)
    if pos > pos_atol_m or rot > rot_atol_deg:
        raise ConformanceError(
            f"{what}: position error {pos:.4f} m (tolerance {pos_atol_m} m), "
            f"rotation error {rot:.3f} deg (tolerance {rot_atol_deg} deg)"
        )


# ---------------------------------------------------------------------------------------
# A synthetic textured room, rendered by a numpy ray caster
# ---------------------------------------------------------------------------------------


def _resize_bilinear(img: NDArray[np.float64], out_h: int, out_w: int) -> NDArray[np.float64]:
    """Separable bilinear resize of an (h, w, c) array (pixel-centre aligned)."""
    h, w = img.shape[:2]
    ys = np.clip((np.arange(out_h) + 0.5) * h / out_h - 0.5, 0, h - 1)
    xs = np.clip((np.arange(out_w) + 0.5) * w / out_w - 0.5, 0, w - 1)
    y0 = np.floor(ys).astype(np.intp)
    x0 = np.floor(xs).astype(np.intp)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    fy, fx = (ys - y0)[:, None, None], (xs - x0)[None, :, None]
    top = img[y0][:, x0] * (1 - fx) + img[y0][:, x1] * fx
    bottom = img[y1][:, x0] * (1 - fx) + img[y1][:, x1] * fx
    out: NDArray[np.float64] = top * (1 - fy) + bottom * fy
    return out


def _box_blur(img: NDArray[np.float64], radius: int) -> NDArray[np.float64]:
    """Cheap separable box blur (edge-clamped) to band-limit textures against aliasing."""
    if radius <= 0:
        return img
    k = 2 * radius + 1
    for axis in (0, 1):
        pad = [(0, 0)] * img.ndim
        pad[axis] = (radius + 1, radius)
        c = np.cumsum(np.pad(img, pad, mode="edge"), axis=axis)
        img = (
            np.take(c, np.arange(k, c.shape[axis]), axis=axis)
            - np.take(c, np.arange(0, c.shape[axis] - k), axis=axis)
        ) / k
    return img


def procedural_texture(
    height: int, width: int, rng: np.random.Generator, *, shapes: int = 40, contrast: float = 1.0
) -> NDArray[np.uint8]:
    """A band-limited, feature-rich random texture (noise octaves + coloured shapes).

    Args:
        height: Texture rows.
        width: Texture columns.
        rng: Source of randomness (the texture is a pure function of its state).
        shapes: Number of random rectangles and ellipses (corners and blobs for SIFT).
        contrast: Scales the deviation from mid-grey; small values make texture-poor walls.

    Returns:
        (height, width, 3) uint8 texture.
    """
    base = rng.uniform(0.25, 0.75, 3)
    img = np.tile(base, (height, width, 1)).astype(np.float64)
    for cells in (3, 7, 17, 41):
        grid = rng.uniform(-1.0, 1.0, (cells, max(2, cells * width // height), 3))
        img += (0.35 / math.sqrt(cells)) * _resize_bilinear(grid, height, width)
    scale = min(height, width)
    for _ in range(shapes):
        colour = rng.uniform(0.0, 1.0, 3)
        cy, cx = rng.uniform(0, height), rng.uniform(0, width)
        ry = rng.uniform(0.03, 0.15) * scale
        rx = rng.uniform(0.03, 0.15) * scale
        r0, r1 = max(0, int(cy - ry)), min(height, int(cy + ry) + 1)
        c0, c1 = max(0, int(cx - rx)), min(width, int(cx + rx) + 1)
        if r0 >= r1 or c0 >= c1:
            continue
        rows, cols = np.mgrid[r0:r1, c0:c1]
        if rng.uniform() < 0.5:
            mask = (np.abs(rows - cy) < ry) & (np.abs(cols - cx) < rx)
        else:
            mask = ((rows - cy) / ry) ** 2 + ((cols - cx) / rx) ** 2 < 1.0
        patch = img[r0:r1, c0:c1]
        patch[mask] = 0.6 * colour + 0.4 * patch[mask]
    img = _box_blur(img, 1)
    img = 0.5 + contrast * (img - 0.5)
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


@dataclass(frozen=True, slots=True, eq=False)
class Block:
    """An axis-aligned textured box inside the room (furniture), seen from outside."""

    lo: tuple[float, float, float]
    """Minimum corner (x, y, z) in metres."""
    hi: tuple[float, float, float]
    """Maximum corner (x, y, z) in metres."""
    texture: NDArray[np.uint8]
    """(h, w, 3) texture stretched over each face."""


_FACES = ("x0", "x1", "y0", "y1", "z0", "z1")


@dataclass(frozen=True, slots=True, eq=False)
class SyntheticRoom:
    """An axis-aligned box room ``[0, size_x] x [0, size_y] x [0, size_z]`` (Z up).

    Each inner face (``x0``, ``x1``, ``y0``, ``y1``, ``z0`` floor, ``z1``
    ceiling) carries a texture stretched over it, and optional
    :class:`Block` s stand in the room. :meth:`render` ray-casts exact RGB and
    z-depth for any OpenCV camera, in numpy.
    """

    size_m: tuple[float, float, float]
    """Room extent (x, y, z) in metres."""
    textures: dict[str, NDArray[np.uint8]]
    """Face name -> (h, w, 3) uint8 texture."""
    blocks: tuple[Block, ...] = ()
    """Furniture boxes."""
    seed: int | None = field(default=None)
    """The seed it was generated from (None for hand-built rooms)."""

    def __post_init__(self) -> None:
        if len(self.size_m) != 3 or min(self.size_m) <= 0:
            raise ConfigError(f"SyntheticRoom.size_m must be 3 positive extents, got {self.size_m}")
        missing = set(_FACES) - set(self.textures)
        if missing:
            raise ConfigError(f"SyntheticRoom.textures lacks faces {sorted(missing)}")

    @classmethod
    def generate(
        cls,
        seed: int,
        *,
        size_m: tuple[float, float, float] = (5.0, 4.0, 2.6),
        texels_per_m: float = 110.0,
        n_blocks: int = 2,
        contrast: float = 1.0,
    ) -> SyntheticRoom:
        """A random room: textured walls, floor, ceiling and ``n_blocks`` boxes.

        Args:
            seed: Seed of everything random; different seeds give different rooms.
            size_m: Room extent (x, y, z) in metres.
            texels_per_m: Texture resolution.
            n_blocks: Furniture boxes placed against the walls.
            contrast: Texture contrast (small = texture-poor room).
        """
        rng = np.random.default_rng(seed)
        sx, sy, sz = size_m
        dims = {"x0": (sy, sz), "x1": (sy, sz), "y0": (sx, sz), "y1": (sx, sz)}
        dims.update({"z0": (sx, sy), "z1": (sx, sy)})
        textures = {}
        for face in _FACES:
            w_m, h_m = dims[face]
            textures[face] = procedural_texture(
                max(8, int(h_m * texels_per_m)),
                max(8, int(w_m * texels_per_m)),
                rng,
                shapes=int(6 * w_m * h_m),
                contrast=contrast,
            )
        blocks = []
        for _ in range(n_blocks):
            w, d, h = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.6), rng.uniform(0.4, 1.1)
            x = rng.uniform(0.3, sx - 0.3 - w)
            along_y0 = rng.uniform() < 0.5
            y = 0.05 if along_y0 else sy - 0.05 - d
            tex = procedural_texture(96, 96, rng, shapes=12, contrast=contrast)
            blocks.append(Block((x, y, 0.0), (x + w, y + d, h), tex))
        return cls(size_m=(sx, sy, sz), textures=textures, blocks=tuple(blocks), seed=seed)

    def render(
        self, world_from_cam: ArrayLike, intrinsics: CameraIntrinsics
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """Ray-cast the room from a camera.

        Args:
            world_from_cam: (4, 4) camera pose, OpenCV axes.
            intrinsics: Pinhole intrinsics of the output image.

        Returns:
            ``(rgb, depth_m)``: (H, W, 3) uint8 and (H, W) float32 z-depth
            (every pixel hits a surface inside the room).

        Raises:
            ConfigError: The camera is outside the room.
        """
        pose = as_pose("world_from_cam", world_from_cam)
        eye = pose[:3, 3]
        size = np.asarray(self.size_m)
        if np.any(eye <= 0) or np.any(eye >= size):
            raise ConfigError(f"camera at {eye.tolist()} is outside the room {self.size_m}")
        h, w = intrinsics.height, intrinsics.width
        j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        xr = ((j - intrinsics.cx) / intrinsics.fx).ravel()
        yr = ((i - intrinsics.cy) / intrinsics.fy).ravel()
        rot = pose[:3, :3]
        # Rays with z = 1 in the camera frame: the ray parameter t IS the z-depth.
        # Kept as three (N,) columns: numpy reduces over a length-3 axis slowly.
        d = [rot[a, 0] * xr + rot[a, 1] * yr + rot[a, 2] for a in range(3)]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = [1.0 / da for da in d]
            # Inside the room: the exit wall along each axis.
            t_axes = [
                np.where(
                    np.abs(da) < 1e-12, np.inf, np.where(da > 0, size[a] - eye[a], -eye[a]) * ia
                )
                for a, (da, ia) in enumerate(zip(d, inv))
            ]
        t, axis = _arg_extreme3(t_axes, np.less)
        positive = np.where(axis == 0, d[0] > 0, np.where(axis == 1, d[1] > 0, d[2] > 0))
        face_ids = axis * 2 + positive
        hit_block = np.full(t.shape, -1)
        for b, block in enumerate(self.blocks):
            tmins, tmaxs = [], []
            for a in range(3):
                with np.errstate(divide="ignore", invalid="ignore"):
                    t1 = (block.lo[a] - eye[a]) * inv[a]
                    t2 = (block.hi[a] - eye[a]) * inv[a]
                tmins.append(np.nan_to_num(np.minimum(t1, t2), nan=-np.inf))
                tmaxs.append(np.nan_to_num(np.maximum(t1, t2), nan=np.inf))
            t_near, near_axis = _arg_extreme3(tmins, np.greater)
            t_far = np.minimum(np.minimum(tmaxs[0], tmaxs[1]), tmaxs[2])
            hit = (t_near <= t_far) & (t_near > 1e-9) & (t_near < t)
            t = np.where(hit, t_near, t)
            hit_block = np.where(hit, b, hit_block)
            axis = np.where(hit, near_axis, axis)
        d_arr = np.stack(d, axis=1)
        points = eye + t[:, None] * d_arr
        colour = np.zeros((t.shape[0], 3))
        room_hit = hit_block < 0
        for f, face in enumerate(_FACES):
            sel = room_hit & (face_ids == f)
            if np.any(sel):
                colour[sel] = self._sample_face(face, points[sel], self.textures[face])
        for b, block in enumerate(self.blocks):
            sel = hit_block == b
            if np.any(sel):
                colour[sel] = _sample_block(block, points[sel], axis[sel])
        rgb = np.clip(colour + 0.5, 0, 255).astype(np.uint8).reshape(h, w, 3)
        return rgb, t.reshape(h, w).astype(np.float32)

    def _sample_face(
        self, face: str, points: NDArray[np.float64], texture: NDArray[np.uint8]
    ) -> NDArray[np.float64]:
        sx, sy, sz = self.size_m
        if face[0] == "x":
            s, tt = points[:, 1] / sy, 1.0 - points[:, 2] / sz
        elif face[0] == "y":
            s, tt = points[:, 0] / sx, 1.0 - points[:, 2] / sz
        else:
            s, tt = points[:, 0] / sx, points[:, 1] / sy
        return _bilinear_lookup(texture, s, tt)


def _arg_extreme3(
    values: list[NDArray[np.float64]], better: np.ufunc
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Element-wise best of three arrays and which one it was (first wins ties)."""
    best, arg = values[0], np.zeros(values[0].shape, np.intp)
    for k in (1, 2):
        take = better(values[k], best)
        best = np.where(take, values[k], best)
        arg = np.where(take, k, arg)
    return best, arg


def _sample_block(
    block: Block, points: NDArray[np.float64], axis: NDArray[np.intp]
) -> NDArray[np.float64]:
    lo, hi = np.asarray(block.lo), np.asarray(block.hi)
    rel = (points - lo) / (hi - lo)
    # Tangential coordinates of the face hit: the two axes other than its normal.
    other_a = np.where(axis == 0, 1, 0)
    other_b = np.where(axis == 2, 1, 2)
    n = np.arange(points.shape[0])
    return _bilinear_lookup(block.texture, rel[n, other_a], 1.0 - rel[n, other_b])


def _bilinear_lookup(
    texture: NDArray[np.uint8], s: NDArray[np.float64], t: NDArray[np.float64]
) -> NDArray[np.float64]:
    th, tw = texture.shape[:2]
    x = np.clip(s * tw - 0.5, 0, tw - 1.001)
    y = np.clip(t * th - 0.5, 0, th - 1.001)
    x0, y0 = x.astype(np.intp), y.astype(np.intp)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    flat = texture.reshape(-1, texture.shape[2])
    i00 = y0 * tw + x0
    # Gather the four neighbours first, convert only what was gathered.
    c00, c01 = flat[i00].astype(np.float64), flat[i00 + 1].astype(np.float64)
    c10, c11 = flat[i00 + tw].astype(np.float64), flat[i00 + tw + 1].astype(np.float64)
    out: NDArray[np.float64] = (c00 + (c01 - c00) * fx) * (1 - fy) + (c10 + (c11 - c10) * fx) * fy
    return out


@dataclass(frozen=True, slots=True, eq=False)
class GeometryCase:
    """A synthetic registration problem with its ground truth."""

    views: tuple[GeometryView, ...]
    """Keyframes (rgb, depth, intrinsics, pose) then the goal view (rgb, maybe intrinsics)."""
    world_from_cam: NDArray[np.float64]
    """(N, 4, 4) true poses of all views, the goal's last."""
    intrinsics: tuple[CameraIntrinsics, ...]
    """True intrinsics of all views."""
    room: SyntheticRoom
    """The room the keyframes were rendered in."""

    @property
    def goal_index(self) -> int:
        """Index of the goal view (the last)."""
        return len(self.views) - 1


def _sample_goal_and_keyframes(
    room: SyntheticRoom,
    rng: np.random.Generator,
    n_keyframes: int,
    distance_m: tuple[float, float],
    max_angle_deg: float,
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    sx, sy, _ = room.size_m
    margin = 0.35
    for _ in range(1000):
        eye = np.array([rng.uniform(margin, sx - margin), rng.uniform(margin, sy - margin), 0.0])
        eye[2] = rng.uniform(0.9, 1.5)
        yaw = rng.uniform(-math.pi, math.pi)
        pitch = math.radians(rng.uniform(-12, 8))
        fwd = np.array(
            [math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), math.sin(pitch)]
        )
        # Look at the wall ahead: keep goals whose view is not blocked up close.
        t_exit = min(
            ((sx if fwd[0] > 0 else 0.0) - eye[0]) / fwd[0] if abs(fwd[0]) > 1e-6 else np.inf,
            ((sy if fwd[1] > 0 else 0.0) - eye[1]) / fwd[1] if abs(fwd[1]) > 1e-6 else np.inf,
        )
        if t_exit < 1.6:
            continue
        target = eye + min(t_exit, 4.0) * fwd
        goal = look_at(eye, target)
        keyframes: list[NDArray[np.float64]] = []
        for _ in range(200):
            if len(keyframes) == n_keyframes:
                break
            r = rng.uniform(*distance_m)
            ang = rng.uniform(-math.pi, math.pi)
            kf_eye = eye + np.array(
                [r * math.cos(ang), r * math.sin(ang), rng.uniform(-0.15, 0.15)]
            )
            if not (margin < kf_eye[0] < sx - margin and margin < kf_eye[1] < sy - margin):
                continue
            kf_target = target + rng.normal(0.0, 0.25, 3)
            kf = look_at(kf_eye, kf_target)
            rel = goal[:3, :3].T @ kf[:3, :3]
            angle = math.degrees(math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
            if angle <= max_angle_deg:
                keyframes.append(kf)
        if len(keyframes) == n_keyframes:
            return goal, keyframes
    raise ConfigError("could not place the requested cameras in the room; relax the ranges")


def make_geometry_case(
    seed: int = 0,
    *,
    n_keyframes: int = 4,
    image_size: tuple[int, int] = (224, 168),
    hfov_deg: float = 90.0,
    goal_hfov_deg: float | None = None,
    goal_intrinsics_known: bool = True,
    distance_m: tuple[float, float] = (0.5, 2.0),
    max_angle_deg: float = 45.0,
    room: SyntheticRoom | None = None,
    goal_room: SyntheticRoom | None = None,
) -> GeometryCase:
    """Keyframes around a goal camera in a synthetic room, with ground truth.

    Args:
        seed: Seed of the room (when ``room`` is None) and of the cameras.
        n_keyframes: Number of posed RGB-D keyframes.
        image_size: (width, height) of every view.
        hfov_deg: Keyframes' horizontal field of view.
        goal_hfov_deg: The goal camera's field of view (default ``hfov_deg``).
        goal_intrinsics_known: Whether the goal view carries its intrinsics.
        distance_m: Range of keyframe-to-goal camera distances.
        max_angle_deg: Largest rotation between a keyframe and the goal camera.
        room: Room to use (default ``SyntheticRoom.generate(seed)``).
        goal_room: Render the goal in this room instead (a photo of another room).

    Returns:
        The :class:`GeometryCase`; the goal view is last and has no depth or pose.
    """
    if n_keyframes < 1:
        raise ConfigError(f"n_keyframes must be >= 1, got {n_keyframes}")
    room = room if room is not None else SyntheticRoom.generate(seed)
    rng = np.random.default_rng([seed, 7])
    goal_pose, kf_poses = _sample_goal_and_keyframes(
        room, rng, n_keyframes, distance_m, max_angle_deg
    )
    width, height = image_size
    k_kf = CameraIntrinsics.from_hfov(width, height, hfov_deg)
    k_goal = CameraIntrinsics.from_hfov(width, height, goal_hfov_deg or hfov_deg)
    views = []
    for pose in kf_poses:
        rgb, depth = room.render(pose, k_kf)
        views.append(GeometryView(rgb=rgb, depth_m=depth, intrinsics=k_kf, world_from_cam=pose))
    scene = goal_room if goal_room is not None else room
    goal_rgb, _ = scene.render(goal_pose, k_goal)
    views.append(GeometryView(rgb=goal_rgb, intrinsics=k_goal if goal_intrinsics_known else None))
    return GeometryCase(
        views=tuple(views),
        world_from_cam=np.stack([*kf_poses, goal_pose]),
        intrinsics=(*([k_kf] * n_keyframes), k_goal),
        room=room,
    )


# ---------------------------------------------------------------------------------------
# Conformance checks
# ---------------------------------------------------------------------------------------


def _fail(backend: object, message: str) -> ConformanceError:
    name = getattr(backend, "name", type(backend).__name__)
    return ConformanceError(f"backend {name!r}: {message}")


def _call(backend: object, what: str, call: Callable[..., _T], *args: object) -> _T:
    """Run ``call(*args)`` on *valid* input; any exception is a conformance failure."""
    try:
        return call(*args)
    except Exception as exc:
        raise _fail(backend, f"{what} raised {type(exc).__name__}: {exc}") from exc


def _expect_rejection(backend: object, what: str, call: Callable[[], object]) -> None:
    try:
        call()
    except (BackendError, ShapeError):
        return
    except Exception as exc:
        raise _fail(
            backend,
            f"{what} raised {type(exc).__name__} ({exc}); expected BackendError or ShapeError",
        ) from exc
    raise _fail(backend, f"{what} was accepted; expected BackendError or ShapeError")


def check_feature_backend(
    backend: FeatureBackend,
    *,
    image_sizes: Sequence[tuple[int, int]] = ((224, 168),),
    seed: int = 0,
) -> None:
    """Check a feature backend: shapes, dtypes, finiteness, determinism, bad input.

    Args:
        backend: The backend under test.
        image_sizes: (width, height) sizes to try; pick sizes your model accepts.
        seed: Seed of the synthetic test images.

    Raises:
        ConformanceError: With what failed.
    """
    if not isinstance(getattr(backend, "name", None), str):
        raise _fail(backend, "needs a string attribute 'name'")
    if not isinstance(backend, FeatureBackend):
        raise _fail(backend, "does not implement FeatureBackend (an extract(rgb) method)")
    room = SyntheticRoom.generate(seed, n_blocks=1)
    eye = np.array([2.5, 2.0, 1.2])
    dims: int | None = None
    for width, height in image_sizes:
        k = CameraIntrinsics.from_hfov(width, height, 80.0)
        rgb, _ = room.render(look_at(eye, eye + np.array([1.0, 0.6, -0.1])), k)
        other, _ = room.render(look_at(eye, eye + np.array([-1.0, -0.5, 0.0])), k)
        fm = _call(backend, f"extract() on a valid {width}x{height} image", backend.extract, rgb)
        if not isinstance(fm, FeatureMap):
            raise _fail(backend, f"extract() returned {type(fm).__name__}, not FeatureMap")
        if fm.features.dtype != np.float32 or not np.all(np.isfinite(fm.features)):
            raise _fail(backend, "features must be finite float32")
        if tuple(fm.image_size) != (width, height):
            raise _fail(
                backend, f"image_size is {fm.image_size}, expected the input's {(width, height)}"
            )
        gh, gw = fm.grid_shape
        for n_cells, extent, label in ((gh, height, "rows"), (gw, width, "columns")):
            if abs(n_cells * fm.stride_px - extent) > fm.stride_px + 1e-6:
                raise _fail(
                    backend,
                    f"{n_cells} patch {label} x stride {fm.stride_px} px does not cover "
                    f"the {extent}-pixel input",
                )
        d = int(fm.features.shape[2])
        if dims is not None and d != dims:
            raise _fail(backend, f"descriptor size changed with image size ({dims} -> {d})")
        dims = d
        if float(fm.features.reshape(-1, d).std(axis=0).max()) <= 0.0:
            raise _fail(backend, "every patch of a textured image got the same descriptor")
        again = _call(backend, "extract() (second call)", backend.extract, rgb.copy())
        if again.features.shape != fm.features.shape or not np.allclose(
            again.features, fm.features, rtol=1e-4, atol=1e-5
        ):
            raise _fail(backend, "extract() is not deterministic (same image, different features)")
        fo = _call(backend, "extract() on a second image", backend.extract, other)
        if fo.features.shape == fm.features.shape and np.array_equal(fo.features, fm.features):
            raise _fail(backend, "different images gave identical features")
    rgb_ok = np.zeros((image_sizes[0][1], image_sizes[0][0], 3), np.uint8)
    _expect_rejection(
        backend,
        "a float32 image",
        lambda: backend.extract(rgb_ok.astype(np.float32)),  # type: ignore[arg-type]
    )
    _expect_rejection(backend, "a single-channel image", lambda: backend.extract(rgb_ok[..., 0]))
    _expect_rejection(backend, "a list instead of an array", lambda: backend.extract([[0]]))  # type: ignore[arg-type]


def _rotation_angle_deg(rot: NDArray[np.float64]) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0))))


def check_geometry_backend(
    backend: GeometryBackend,
    *,
    metric_world: bool | None = None,
    pose_tolerance: tuple[float, float] | None = (0.05, 2.0),
    case: GeometryCase | None = None,
    seed: int = 0,
) -> None:
    """Check a geometry backend on a synthetic round trip with known cameras.

    Checks: output type and view count, intrinsics at each input's size, the
    declared frame (``"view0"``: view 0 is the identity; ``"world"``: the
    keyframes' given poses come back), pose accuracy, determinism, and that an
    empty view list raises ``BackendError`` or ``ShapeError``.

    Args:
        backend: The backend under test.
        metric_world: True: the prediction must be in the ``"world"`` frame
            (metric, the keyframes' frame); False: in ``"view0"``; None: either.
        pose_tolerance: ``(pos_m, rot_deg)``. In ``"world"`` the goal pose must be
            within it (and valid); in ``"view0"`` every valid view's rotation
            relative to view 0 must be within ``rot_deg`` and its direction from
            view 0 within ``4 * rot_deg``. None skips accuracy (random weights).
        case: The problem to use (default ``make_geometry_case(seed)``); pass
            one to build fakes that know the ground truth.
        seed: Seed of the default case.

    Raises:
        ConformanceError: With what failed.
    """
    if not isinstance(getattr(backend, "name", None), str):
        raise _fail(backend, "needs a string attribute 'name'")
    if not isinstance(backend, GeometryBackend):
        raise _fail(backend, "does not implement GeometryBackend (an infer(views) method)")
    case = case if case is not None else make_geometry_case(seed)
    views = list(case.views)
    n = len(views)
    pred = _call(backend, "infer() on a valid synthetic case", backend.infer, views)
    if not isinstance(pred, MultiViewPrediction):
        raise _fail(backend, f"infer() returned {type(pred).__name__}, not MultiViewPrediction")
    if pred.n_views != n:
        raise _fail(backend, f"{pred.n_views} poses for {n} views")
    for i, (view, k) in enumerate(zip(views, pred.intrinsics)):
        if not isinstance(k, CameraIntrinsics):
            raise _fail(backend, f"intrinsics[{i}] is {type(k).__name__}, not CameraIntrinsics")
        if (k.width, k.height) != (view.rgb.shape[1], view.rgb.shape[0]):
            raise _fail(
                backend,
                f"intrinsics[{i}] is for {k.width}x{k.height}, the input is "
                f"{view.rgb.shape[1]}x{view.rgb.shape[0]}",
            )
    if metric_world is True and pred.frame != "world":
        raise _fail(backend, f"frame is {pred.frame!r}, expected 'world' (metric_world=True)")
    if metric_world is False and pred.frame != "view0":
        raise _fail(backend, f"frame is {pred.frame!r}, expected 'view0' (metric_world=False)")
    valid = np.asarray(pred.pose_valid, dtype=bool)
    poses = pred.world_from_cam
    for bad in np.flatnonzero(~valid):
        if not np.allclose(poses[bad], np.eye(4), atol=1e-9):
            raise _fail(backend, f"view {bad} is marked invalid but its pose is not the identity")
    truth = case.world_from_cam
    goal = int(case.goal_index)
    if pred.frame == "view0":
        if not valid[0]:
            raise _fail(backend, "view 0 (the reference) is marked invalid")
        try:
            assert_pose_close(poses[0], np.eye(4), pos_atol_m=1e-3, rot_atol_deg=0.1, what="view 0")
        except ConformanceError as exc:
            raise _fail(backend, f"frame 'view0' but view 0 is not the identity: {exc}") from exc
        if pose_tolerance is not None:
            _check_relative_accuracy(backend, poses, truth, valid, pose_tolerance[1])
    else:
        for i, view in enumerate(views):
            if view.world_from_cam is not None:
                if not valid[i]:
                    raise _fail(backend, f"keyframe {i} with a known pose is marked invalid")
                try:
                    assert_pose_close(
                        poses[i],
                        view.world_from_cam,
                        pos_atol_m=0.02,
                        rot_atol_deg=1.0,
                        what=f"keyframe {i}",
                    )
                except ConformanceError as exc:
                    raise _fail(
                        backend, f"frame 'world' must keep the keyframes' given poses: {exc}"
                    ) from exc
        if pose_tolerance is not None:
            if not valid[goal]:
                raise _fail(backend, "the goal view could not be posed on an easy synthetic case")
            try:
                assert_pose_close(
                    poses[goal],
                    truth[goal],
                    pos_atol_m=pose_tolerance[0],
                    rot_atol_deg=pose_tolerance[1],
                    what="goal",
                )
            except ConformanceError as exc:
                raise _fail(backend, str(exc)) from exc
    again = _call(backend, "infer() (second call)", backend.infer, list(case.views))
    same = (
        again.n_views == n
        and np.array_equal(np.asarray(again.pose_valid), valid)
        and np.allclose(again.world_from_cam, pred.world_from_cam, rtol=0, atol=1e-5)
    )
    for name in ("attention_scores", "feature_scores"):
        a, b = getattr(pred, name), getattr(again, name)
        same = same and ((a is None) == (b is None)) and (a is None or np.allclose(a, b, atol=1e-6))
    if not same:
        raise _fail(backend, "infer() is not deterministic (same views, different output)")
    _expect_rejection(backend, "an empty view list", lambda: backend.infer([]))


def _check_relative_accuracy(
    backend: object,
    poses: NDArray[np.float64],
    truth: NDArray[np.float64],
    valid: NDArray[np.bool_],
    rot_tol_deg: float,
) -> None:
    # Scale-free: rotations relative to view 0 and baseline directions seen from view 0.
    t0_inv, p0_inv = invert_se3(truth[0]), invert_se3(poses[0])
    for i in range(1, poses.shape[0]):
        if not valid[i]:
            continue
        rel_true = t0_inv @ truth[i]
        rel_pred = p0_inv @ poses[i]
        err = _rotation_angle_deg(rel_true[:3, :3].T @ rel_pred[:3, :3])
        if err > rot_tol_deg:
            raise _fail(
                backend,
                f"view {i}: rotation relative to view 0 is off by {err:.2f} deg "
                f"(tolerance {rot_tol_deg}); a camera-from-world / world-from-camera "
                "mix-up looks like this",
            )
        bt, bp = rel_true[:3, 3], rel_pred[:3, 3]
        if np.linalg.norm(bt) > 0.2 and np.linalg.norm(bp) > 1e-9:
            cos = float(bt @ bp / (np.linalg.norm(bt) * np.linalg.norm(bp)))
            ang = math.degrees(math.acos(min(1.0, max(-1.0, cos))))
            if ang > 4 * rot_tol_deg:
                raise _fail(
                    backend,
                    f"view {i}: direction from view 0 is off by {ang:.1f} deg "
                    f"(tolerance {4 * rot_tol_deg})",
                )
