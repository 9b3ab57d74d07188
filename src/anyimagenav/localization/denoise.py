"""Multi-frame denoising of posed RGB-D frames: the previous frames, warped and averaged.

A noisy camera's frames carry independent noise, while the scene stays put. Each
frame knows its depth and its (odometry) pose, so the pixels of the previous frames
can be brought into the newest one: lift the newest frame's pixels with its depth,
move them into a previous camera, sample that frame's colour there. Where the
sample is consistent (inside the image, in front of the camera, and the previous
frame's own depth there agrees, i.e. not occluded), it is averaged in. With ``n``
frames agreeing, white noise falls by ``sqrt(n)`` and, unlike spatial smoothing,
the texture that registration needs stays sharp.

Odometry between consecutive frames is good to about 1 % of the motion, which at a
few hundred pixels of focal length is still a pixel or so of misalignment after a
turn; each warped frame is therefore re-aligned to the newest by the sub-pixel image
shift that phase correlation finds (a small rotation moves the image almost
rigidly), and rejected when the correlation is weak. Each warped frame's brightness
is matched to the newest frame's (auto exposure changes from frame to frame).

The filter is noise-adaptive: frames whose estimated noise (Immerkaer's estimator,
:func:`~anyimagenav.geometry.image_noise.estimate_noise_grey`) is at most
``noise_threshold_grey`` pass unchanged, so a clean camera's frames, and everything
computed from them, stay exactly as they were.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav._optional import require
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry.image_noise import estimate_noise_grey
from anyimagenav.geometry.transforms import invert_se3
from anyimagenav.types import CameraIntrinsics, Observation

__all__ = ["DenoiseOutcome", "FrameDenoiser", "FrameDenoiserConfig"]

_ALIGN_BLUR_PX = 1.5
"""Gaussian sigma (pixels) applied to both images before phase correlation."""


@dataclass(frozen=True, slots=True)
class FrameDenoiserConfig:
    """Options of :class:`FrameDenoiser`."""

    enabled: bool = True
    """Off: every frame passes unchanged."""
    previous_frames: int = 3
    """How many previous frames are warped into the newest (noise std falls by up to
    ``sqrt(previous_frames + 1)``)."""
    noise_threshold_grey: float = 6.0
    """Frames whose estimated noise (grey levels, 0-255) is at most this pass unchanged.
    Clean renders estimate 1.5-4 (texture); habitat-like Gaussian RGB noise (0.1 of the
    range) about 17. The weight-free backend smooths above the same level."""
    depth_tolerance: float = 0.05
    """A warped pixel is used when the previous frame's depth there is within this
    fraction of the predicted depth (otherwise it is occluded or a depth edge)."""
    min_overlap: float = 0.3
    """A previous frame is skipped when fewer than this fraction of the newest frame's
    pixels land on consistent pixels of it."""
    align_shift: bool = True
    """Re-align each warped frame to the newest by phase correlation (sub-pixel shift)."""
    max_shift_px: float = 3.0
    """Larger corrections than this are taken as a failed alignment: the frame is skipped."""
    min_phase_response: float = 0.05
    """Phase-correlation peaks weaker than this are taken as a failed alignment."""
    max_magnification: float | None = 1.15
    """A previous frame's pixel is used only where it saw the point at most this much
    coarser than the newest frame does (its depth over the newest frame's, times the
    focal-length ratio): a frame taken from farther away, magnified into the newest,
    blurs the texture registration needs. None uses every consistent pixel."""
    max_motion_m: float | None = None
    """Previous frames taken farther than this (by their poses) from the newest are not
    used. With ``max_motion_deg``, a small value limits the filter to frames taken
    standing still (:mod:`anyimagenav.navigation.hold`), which align exactly. None:
    no limit."""
    max_motion_deg: float | None = None
    """Previous frames whose heading differs from the newest by more than this are not
    used (None: no limit)."""

    def __post_init__(self) -> None:
        if self.previous_frames < 0:
            raise ConfigError(
                f"FrameDenoiserConfig.previous_frames must be >= 0, got {self.previous_frames}"
            )
        if not self.noise_threshold_grey >= 0:
            raise ConfigError("FrameDenoiserConfig.noise_threshold_grey must be >= 0")
        if not 0 < self.depth_tolerance < 1:
            raise ConfigError("FrameDenoiserConfig.depth_tolerance must be in (0, 1)")
        if not 0 <= self.min_overlap <= 1:
            raise ConfigError("FrameDenoiserConfig.min_overlap must be in [0, 1]")
        if self.max_magnification is not None and not self.max_magnification >= 1:
            raise ConfigError("FrameDenoiserConfig.max_magnification must be >= 1 or None")
        for name in ("max_motion_m", "max_motion_deg"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"FrameDenoiserConfig.{name} must be >= 0 or None, got {value}")
        if not self.max_shift_px > 0 or not self.min_phase_response >= 0:
            raise ConfigError(
                "FrameDenoiserConfig needs max_shift_px > 0 and min_phase_response >= 0"
            )


@dataclass(frozen=True, slots=True)
class DenoiseOutcome:
    """What :meth:`FrameDenoiser.process` did to one frame."""

    observation: Observation
    """The frame to use downstream: the input itself when nothing was averaged, else a
    copy with the averaged ``rgb`` (depth, pose and the rest unchanged)."""
    noise_grey: float
    """The input frame's estimated noise (grey levels); 0 when the filter is off."""
    frames_used: int
    """Previous frames averaged in (0: the frame passed unchanged)."""
    mean_samples: float
    """Mean number of samples per pixel, the newest frame included (1 when unchanged)."""
    skipped: tuple[str, ...] = ()
    """Why previous frames were left out (one entry per skipped frame)."""


class FrameDenoiser:
    """Averages each new frame with its warped predecessors (see the module docstring).

    Stateful: it keeps the last ``previous_frames`` *input* frames (never its own
    outputs, so errors do not compound). Call :meth:`reset` at the start of an episode.

    Args:
        config: Options; defaults to :class:`FrameDenoiserConfig`.
    """

    def __init__(self, config: FrameDenoiserConfig | None = None) -> None:
        self.config = config if config is not None else FrameDenoiserConfig()
        self._previous: deque[Observation] = deque(maxlen=max(1, self.config.previous_frames))
        self._cv2: Any = None
        self._rays_key: tuple[float, ...] | None = None
        self._rays_cache: tuple[NDArray[np.float32], NDArray[np.float32]] = (
            np.zeros((1, 0), np.float32),
            np.zeros((0, 1), np.float32),
        )
        self._window_cache: NDArray[np.float32] | None = None

    def reset(self) -> None:
        """Forget the previous frames."""
        self._previous.clear()

    def process(self, observation: Observation) -> DenoiseOutcome:
        """Denoise ``observation`` with the stored frames, then store it.

        Args:
            observation: The newest frame (its pose in the same frame as the stored ones).

        Returns:
            The outcome; ``outcome.observation`` is ``observation`` itself when the frame
            is clean, the filter is off, or no previous frame could be used.

        Raises:
            ShapeError: ``observation`` is not an :class:`~anyimagenav.types.Observation`.
        """
        if not isinstance(observation, Observation):
            raise ShapeError("observation", "an Observation", type(observation).__name__)
        cfg = self.config
        if not cfg.enabled or cfg.previous_frames == 0:
            return DenoiseOutcome(observation, 0.0, 0, 1.0)
        if self._cv2 is None:
            self._cv2 = require("cv2", extra="core", purpose="multi-frame denoising")
        cv2 = self._cv2
        grey = cv2.cvtColor(np.ascontiguousarray(observation.rgb), cv2.COLOR_RGB2GRAY)
        noise = estimate_noise_grey(cv2, grey)
        previous = list(self._previous)[::-1]  # newest first
        self._previous.append(observation)
        if noise <= cfg.noise_threshold_grey or not previous:
            return DenoiseOutcome(observation, noise, 0, 1.0)
        acc = observation.rgb.astype(np.float32)
        count = np.ones(acc.shape[:2], np.float32)
        skipped: list[str] = []
        used = 0
        for prev in previous:
            moved = self._moved(prev, observation)
            if moved:
                skipped.append(f"step {prev.step}: {moved}")
                continue
            warped, valid, why = self._warp(prev, observation, grey)
            if warped is None:
                skipped.append(f"step {prev.step}: {why}")
                continue
            acc += warped * valid[..., None]
            count += valid
            used += 1
        if used == 0:
            return DenoiseOutcome(observation, noise, 0, 1.0, tuple(skipped))
        rgb = np.clip(np.rint(acc / count[..., None]), 0, 255).astype(np.uint8)
        out = replace(observation, rgb=rgb)
        return DenoiseOutcome(out, noise, used, float(count.mean()), tuple(skipped))

    # -- internals -----------------------------------------------------------------------

    def _moved(self, prev: Observation, cur: Observation) -> str:
        """Why ``prev`` was taken too far from ``cur`` (``max_motion_*``), or ""."""
        cfg = self.config
        a, b = prev.world_from_cam, cur.world_from_cam
        if cfg.max_motion_m is not None:
            d = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
            if d > cfg.max_motion_m:
                return f"taken {d:.2f} m away"
        if cfg.max_motion_deg is not None:
            # The angle of the relative rotation (trace formula), in degrees.
            c = (float(np.trace(a[:3, :3].T @ b[:3, :3])) - 1.0) / 2.0
            ang = math.degrees(math.acos(min(1.0, max(-1.0, c))))
            if ang > cfg.max_motion_deg:
                return f"turned {ang:.1f} deg away"
        return ""

    def _rays(self, k: CameraIntrinsics) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(1, W) and (H, 1) normalised ray coordinates x/z, y/z of ``k``'s pixel centres."""
        key = (k.fx, k.fy, k.cx, k.cy, k.width, k.height)
        if self._rays_key != key:
            u = (np.arange(k.width, dtype=np.float32) + 0.5 - np.float32(k.cx)) / np.float32(k.fx)
            v = (np.arange(k.height, dtype=np.float32) + 0.5 - np.float32(k.cy)) / np.float32(k.fy)
            self._rays_cache = (u[None, :], v[:, None])
            self._rays_key = key
        return self._rays_cache

    def _warp(
        self, prev: Observation, cur: Observation, cur_grey: NDArray[np.uint8]
    ) -> tuple[NDArray[np.float32] | None, NDArray[np.float32], str]:
        """``prev``'s colours at ``cur``'s pixels, the consistency mask, or why not."""
        cfg = self.config
        cv2 = self._cv2
        h, w = cur.depth_m.shape
        ph, pw = prev.depth_m.shape
        none = np.zeros((h, w), np.float32)
        kp = prev.intrinsics
        rx, ry = self._rays(cur.intrinsics)
        z = cur.depth_m
        rel = (invert_se3(prev.world_from_cam) @ cur.world_from_cam).astype(np.float32)
        r, t = rel[:3, :3], rel[:3, 3]  # prev_from_cur
        # Points in prev's camera: R (z * ray) + t, with ray = (x/z, y/z, 1).
        zs = z * (r[2, 0] * rx + r[2, 1] * ry + r[2, 2]) + t[2]
        front = (z > 0) & (zs > 1e-3)
        inv = np.float32(1.0) / np.where(front, zs, np.float32(1.0))
        xs = z * (r[0, 0] * rx + r[0, 1] * ry + r[0, 2]) + t[0]
        ys = z * (r[1, 0] * rx + r[1, 1] * ry + r[1, 2]) + t[1]
        # OpenCV samples with pixel centres at integers: continuous coordinate - 0.5.
        map_x = xs * inv * np.float32(kp.fx) + np.float32(kp.cx - 0.5)
        map_y = ys * inv * np.float32(kp.fy) + np.float32(kp.cy - 0.5)
        inside = front & (map_x >= 0) & (map_x <= pw - 1) & (map_y >= 0) & (map_y <= ph - 1)
        if inside.mean() < cfg.min_overlap:
            return None, none, "too little overlap"
        if cfg.align_shift:
            # The residual image shift between the warped previous frame and the newest
            # (odometry errors), by phase correlation at half resolution on whole images
            # (a shared mask would pull the peak to zero shift), lightly smoothed: the
            # frames' noise is independent, their structure is not. The shift is folded
            # into the sampling maps, so the colours are interpolated once.
            prev_grey = cv2.cvtColor(np.ascontiguousarray(prev.rgb), cv2.COLOR_RGB2GRAY)
            warped_grey = cv2.remap(prev_grey, map_x, map_y, cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
            half = (max(8, w // 2), max(8, h // 2))
            a = cv2.GaussianBlur(
                cv2.resize(cur_grey, half, interpolation=cv2.INTER_AREA).astype(np.float32),
                (0, 0), _ALIGN_BLUR_PX,
            )  # fmt: skip
            b = cv2.GaussianBlur(
                cv2.resize(warped_grey, half, interpolation=cv2.INTER_AREA).astype(np.float32),
                (0, 0), _ALIGN_BLUR_PX,
            )  # fmt: skip
            window = self._window(half)
            (dx, dy), response = cv2.phaseCorrelate(b, a, window)
            dx, dy = dx * w / half[0], dy * h / half[1]
            if not np.isfinite(response) or response < cfg.min_phase_response:
                return None, none, f"weak alignment (phase response {response:.3f})"
            if np.hypot(dx, dy) > cfg.max_shift_px:
                return None, none, f"alignment shift {np.hypot(dx, dy):.1f} px too large"
            # out(x) = warped(x - d): sample prev at map(x) - d (the warp is locally a shift).
            map_x = map_x - np.float32(dx)
            map_y = map_y - np.float32(dy)
            inside &= (map_x >= 0) & (map_x <= pw - 1) & (map_y >= 0) & (map_y <= ph - 1)
        prev_depth = cv2.remap(
            prev.depth_m, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
        )
        consistent = inside & (np.abs(prev_depth - zs) <= np.float32(cfg.depth_tolerance) * zs)
        if cfg.max_magnification is not None:
            # A previous frame that saw a point from farther away (and through a wider
            # pixel) resolves it more coarsely: magnified into the newest frame, it blurs.
            mag = (zs * np.float32(cur.intrinsics.fx)) / np.maximum(z * np.float32(kp.fx), 1e-6)
            consistent &= mag <= np.float32(cfg.max_magnification)
        if consistent.mean() < cfg.min_overlap:
            return None, none, "too few consistent pixels (occlusion or depth noise)"
        warped = cv2.remap(
            np.ascontiguousarray(prev.rgb), map_x, map_y, cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).astype(np.float32)  # fmt: skip
        # Brightness: match the warped frame's per-channel mean to the newest frame's.
        mask8 = consistent.astype(np.uint8)
        m_prev = cv2.mean(warped, mask=mask8)[:3]
        m_cur = cv2.mean(np.ascontiguousarray(cur.rgb), mask=mask8)[:3]
        gain = np.array(
            [mc / mp if mp > 1.0 else 1.0 for mc, mp in zip(m_cur, m_prev, strict=True)], np.float32
        )
        warped *= gain
        return warped, consistent.astype(np.float32), ""

    def _window(self, size: tuple[int, int]) -> NDArray[np.float32]:
        if self._window_cache is None or self._window_cache.shape != (size[1], size[0]):
            self._window_cache = self._cv2.createHanningWindow(size, self._cv2.CV_32F)
        return self._window_cache
