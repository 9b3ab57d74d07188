"""Sensor noise models on plain arrays: structured-light depth and camera RGB.

Pure functions of an image, a config (:mod:`anyimagenav.sim.noise`) and a numpy
generator, plus :class:`RgbNoise`, which holds the per-episode exposure and white
balance. The simulator calls them on every agent observation; they work as well on
any depth map or image (a robot log, a test array). Conventions: z-depth in metres
with 0 marking invalid pixels, RGB (H, W, 3) uint8.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import DegenerateInputError
from anyimagenav.sim.noise import DepthNoiseConfig, RgbNoiseConfig
from anyimagenav.types import CameraIntrinsics

__all__ = [
    "RgbNoise",
    "apply_depth_noise",
    "apply_exposure_white_balance",
    "apply_tone_gamma",
    "depth_edges",
    "jpeg_round_trip",
    "motion_blur",
]


def depth_edges(depth_m: NDArray[np.floating], threshold_rel: float) -> NDArray[np.bool_]:
    """Pixels on a depth discontinuity.

    A valid pixel is on an edge when one of its 4-neighbours is valid and their depths
    differ by more than ``threshold_rel`` times the nearer of the two.

    Args:
        depth_m: (H, W) z-depth, 0 = invalid.
        threshold_rel: Relative jump, e.g. 0.1.

    Returns:
        (H, W) bool mask.
    """
    z = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(z) & (z > 0)
    z = np.where(valid, z, np.float32(0.0))
    edge = np.zeros(z.shape, dtype=bool)
    thr = np.float32(threshold_rel)
    for a, b in (
        (np.s_[:, 1:], np.s_[:, :-1]),
        (np.s_[1:, :], np.s_[:-1, :]),
    ):
        za, zb = z[a], z[b]
        jump = valid[a] & valid[b] & (np.abs(za - zb) > thr * np.minimum(za, zb))
        edge[a] |= jump
        edge[b] |= jump
    return edge


def apply_depth_noise(
    depth_m: NDArray[np.floating], config: DepthNoiseConfig, rng: np.random.Generator
) -> NDArray[np.float32]:
    """The Redwood-like depth model of :class:`~anyimagenav.sim.noise.DepthNoiseConfig`.

    Steps, per pixel: read the depth at a jittered pixel (``pixel_jitter_px``), apply
    the radial distortion, add Gaussian noise in disparity and quantise it, then drop
    returns at or beyond ``max_range_m`` and, with ``edge_dropout_prob``, on depth edges
    of the input. Invalid input pixels (0, NaN, inf) stay invalid.

    Args:
        depth_m: (H, W) z-depth in metres, 0 (or non-finite) = invalid.
        config: The model's parameters.
        rng: Random generator (the simulator's per-episode depth stream).

    Returns:
        (H, W) float32 noisy z-depth, 0 = invalid.
    """
    # float32 throughout: ~4x cheaper per frame than float64, and far finer than the
    # model's own quantisation.
    z = np.asarray(depth_m, dtype=np.float32)
    z = np.where(np.isfinite(z) & (z > 0), z, np.float32(0.0))
    h, w = z.shape
    edges = depth_edges(z, config.edge_threshold_rel)
    if config.pixel_jitter_px > 0:
        jit = np.float32(config.pixel_jitter_px)
        rows = (
            np.arange(h, dtype=np.float32)[:, None]
            + rng.standard_normal((h, w), dtype=np.float32) * jit
        )
        cols = (
            np.arange(w, dtype=np.float32)[None, :]
            + rng.standard_normal((h, w), dtype=np.float32) * jit
        )
        r = np.clip(np.rint(rows), 0, h - 1).astype(np.intp)
        c = np.clip(np.rint(cols), 0, w - 1).astype(np.intp)
        flat = r * w + c
        z = z.ravel()[flat]
        edges = edges.ravel()[flat]
    valid = z > 0
    if config.distortion_at_corner > 0:
        # Normalised squared radius: 0 at the centre, 1 at the corners.
        du = (np.arange(w, dtype=np.float32) + 0.5 - w / 2) / (w / 2)
        dv = (np.arange(h, dtype=np.float32) + 0.5 - h / 2) / (h / 2)
        r2 = (du[None, :] ** 2 + dv[:, None] ** 2) / 2
        k = np.float32(config.distortion_at_corner / config.distortion_ref_depth_m)
        z = z * (1 + k * r2 * z)
    s = np.float32(config.disparity_scale)
    disp = np.where(valid, s / np.where(valid, z, np.float32(1.0)), np.float32(0.0))
    if config.disparity_noise_std > 0:
        disp += rng.standard_normal((h, w), dtype=np.float32) * np.float32(
            config.disparity_noise_std
        )
    if config.quantization_subpixel > 0:
        q = np.float32(config.quantization_subpixel)
        disp = np.rint(disp * q) / q
    ok = valid & (disp > 1e-6)
    out = np.where(ok, s / np.where(ok, disp, np.float32(1.0)), np.float32(0.0))
    out[out >= config.max_range_m] = 0.0
    if config.edge_dropout_prob > 0 and edges.any():
        drop = edges & (rng.random((h, w), dtype=np.float32) < config.edge_dropout_prob)
        out[drop] = 0.0
    res: NDArray[np.float32] = out.astype(np.float32, copy=False)
    return res


def apply_exposure_white_balance(
    rgb: NDArray[np.uint8], exposure_ev: float, gains_rgb: tuple[float, float, float]
) -> NDArray[np.uint8]:
    """Scale an image by ``2**exposure_ev`` and per-channel gains, clipped to uint8.

    Args:
        rgb: (H, W, 3) uint8.
        exposure_ev: Exposure change in stops (+1 doubles the brightness).
        gains_rgb: White-balance gains of the red, green and blue channels.

    Returns:
        (H, W, 3) uint8 (the input itself when nothing changes).
    """
    g = np.asarray(gains_rgb, dtype=np.float64) * 2.0 ** float(exposure_ev)
    if np.all(g == 1.0):
        return rgb
    out = np.asarray(rgb, dtype=np.float64) * g[None, None, :]
    res: NDArray[np.uint8] = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return res


def apply_tone_gamma(rgb: NDArray[np.uint8], gamma: float) -> NDArray[np.uint8]:
    """Apply another camera's tone curve: ``out = 255 (in / 255) ** (1 / gamma)``.

    Args:
        rgb: (H, W, 3) uint8.
        gamma: Tone exponent; > 1 lifts the mid-tones, < 1 darkens them, 1 leaves the
            image unchanged.

    Returns:
        (H, W, 3) uint8 (the input itself when ``gamma`` is 1).
    """
    if float(gamma) == 1.0:
        return rgb
    lut = np.rint(255.0 * (np.arange(256) / 255.0) ** (1.0 / float(gamma)))
    res: NDArray[np.uint8] = lut.astype(np.uint8)[np.asarray(rgb, dtype=np.uint8)]
    return res


def jpeg_round_trip(rgb: NDArray[np.uint8], quality: int) -> NDArray[np.uint8]:
    """Encode an image as JPEG at ``quality`` (1-100) and decode it again (OpenCV).

    Args:
        rgb: (H, W, 3) uint8.
        quality: JPEG quality, 1 (smallest file) to 100.

    Returns:
        (H, W, 3) uint8 with the compression's blocking and colour subsampling.
    """
    import cv2

    bgr = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[..., ::-1])
    ok, buf = cv2.imencode(".jpg", bgr, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise DegenerateInputError("jpeg_round_trip: OpenCV could not encode the image")
    dec = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if dec is None:  # pragma: no cover - OpenCV decodes what it encoded
        raise DegenerateInputError("jpeg_round_trip: OpenCV could not decode the image")
    res: NDArray[np.uint8] = np.ascontiguousarray(dec[..., ::-1])
    return res


def _box_blur_axis(img: NDArray[np.floating], length_px: float, axis: int) -> NDArray[np.floating]:
    """Average over a centred window of ``length_px`` pixels along ``axis`` (edges clamped);
    fractional lengths weight the two end taps."""
    if length_px <= 1.0:
        return img
    half = (length_px - 1.0) / 2.0
    k = math.ceil(half)
    n = img.shape[axis]
    acc = np.zeros_like(img)
    total = 0.0
    for o in range(-k, k + 1):
        wgt = 1.0 if abs(o) <= half else (half - (abs(o) - 1))
        if wgt <= 0:
            continue
        idx = np.clip(np.arange(n) + o, 0, n - 1)
        acc += wgt * np.take(img, idx, axis=axis)
        total += wgt
    out: NDArray[np.floating] = acc / total
    return out


def motion_blur(
    rgb_float: NDArray[np.floating], dx_px: float, dy_px: float, zoom: float
) -> NDArray[np.floating]:
    """Blur along the image motion of a step.

    Args:
        rgb_float: (H, W, 3) float image.
        dx_px: Horizontal smear in pixels (box length).
        dy_px: Vertical smear in pixels.
        zoom: Relative scale change during the exposure (forward motion); 0 = none.

    Returns:
        (H, W, 3) float image.
    """
    out = _box_blur_axis(rgb_float, abs(dx_px), axis=1)
    out = _box_blur_axis(out, abs(dy_px), axis=0)
    h, w = out.shape[:2]
    # Largest radial displacement at the corners, in pixels: one tap per pixel, <= 9.
    reach = abs(zoom) * math.hypot(w / 2, h / 2)
    if reach > 1.0:
        taps = min(9, math.ceil(reach) + 1)
        v, u = np.arange(h), np.arange(w)
        acc = np.zeros_like(out)
        for t in range(taps):
            sc = 1.0 + abs(zoom) * t / (taps - 1)
            # The scaling is separable: rows, then columns.
            r = np.clip(np.rint((v + 0.5 - h / 2) / sc + h / 2 - 0.5), 0, h - 1).astype(np.intp)
            c = np.clip(np.rint((u + 0.5 - w / 2) / sc + w / 2 - 0.5), 0, w - 1).astype(np.intp)
            acc += out[r][:, c]
        out = acc / taps
    return out


class RgbNoise:
    """The camera model of :class:`~anyimagenav.sim.noise.RgbNoiseConfig` for one episode.

    :meth:`reset` draws the episode's exposure offset and white balance; :meth:`apply`
    adds each frame's exposure jitter, blur and noise.

    Args:
        config: The model's parameters.
    """

    def __init__(self, config: RgbNoiseConfig) -> None:
        self.config = config
        self.exposure_ev = 0.0
        self.gains_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode: draw its exposure offset and white-balance gains from ``rng``."""
        self._rng = rng
        c = self.config
        self.exposure_ev = float(rng.normal(0.0, c.exposure_std_ev)) if c.exposure_std_ev else 0.0
        if c.white_balance_std > 0:
            lr, lb = rng.normal(0.0, c.white_balance_std, size=2)
            self.gains_rgb = (math.exp(float(lr)), 1.0, math.exp(float(lb)))
        else:
            self.gains_rgb = (1.0, 1.0, 1.0)

    def apply(
        self,
        rgb: NDArray[np.uint8],
        intrinsics: CameraIntrinsics,
        *,
        dyaw_rad: float = 0.0,
        dpitch_rad: float = 0.0,
        forward_m: float = 0.0,
    ) -> NDArray[np.uint8]:
        """One frame through the camera model.

        Args:
            rgb: (H, W, 3) uint8 rendered image.
            intrinsics: The camera's intrinsics (``fx``, ``fy`` size the blur).
            dyaw_rad: The step's true heading change.
            dpitch_rad: The step's true pitch change.
            forward_m: The step's true distance moved.

        Returns:
            (H, W, 3) uint8 image.
        """
        c = self.config
        ev = self.exposure_ev
        if c.exposure_jitter_ev > 0:
            ev += float(self._rng.normal(0.0, c.exposure_jitter_ev))
        g = (np.asarray(self.gains_rgb) * 2.0**ev / 255.0).astype(np.float32)
        img = np.asarray(rgb, dtype=np.float32) * g[None, None, :]
        f = c.blur_exposure_fraction
        if f > 0:
            img = motion_blur(
                img,
                f * intrinsics.fx * abs(dyaw_rad),
                f * intrinsics.fy * abs(dpitch_rad),
                f * abs(forward_m) / c.blur_ref_depth_m,
            )
        if c.gaussian_std > 0:
            img += self._rng.standard_normal(img.shape, dtype=np.float32) * np.float32(
                c.gaussian_std
            )
        img *= np.float32(255.0)
        res: NDArray[np.uint8] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        return res
