"""View agreement: does an RGB-D frame, re-rendered from a hypothesised camera, look like a photo?

The frame's pixels are lifted with their depth and pose, projected into the
hypothesised camera (any intrinsics: another field of view, another size,
another height) with a z-buffer, and the re-rendered grey image is correlated
with the photo (zero-mean NCC over the pixels the frame covers, after a light
blur and a band-pass that removes large-scale shading on both). When the hypothesis is right, the two agree up to sensor noise
and lighting; when it is wrong they show different things.

This is the camera-independent form of "the current view matches the goal
photo": it needs no same-camera assumption and holds for any action space,
because the frame is re-rendered from where the hypothesis says the photo was
taken, not from where the robot happens to stand.

Pure numpy.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import as_pose
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry.transforms import rot_z
from anyimagenav.types import CameraIntrinsics

__all__ = ["LocalAgreement", "ViewAgreement", "best_view_agreement", "view_agreement"]


@dataclass(frozen=True, slots=True)
class ViewAgreement:
    """How well a re-rendered frame matches a photo."""

    ncc: float
    """Zero-mean normalised cross-correlation over the covered pixels, in [-1, 1]
    (0 when nothing is covered or either image is flat there)."""
    coverage: float
    """Fraction of the photo's pixels (at the comparison resolution) the frame covers."""


def _channels(rgb: NDArray[np.uint8], colour: bool) -> list[NDArray[np.float64]]:
    f = rgb.astype(np.float64) / 255.0
    if not colour:
        return [np.asarray(f.mean(axis=2), np.float64)]
    return [np.ascontiguousarray(f[:, :, c]) for c in range(3)]


def _area_resize(img: NDArray[np.float64], width: int, height: int) -> NDArray[np.float64]:
    """Area-average resize (each output pixel the mean of the input pixels it covers)."""
    h, w = img.shape
    ys = np.minimum((np.arange(h) * height) // h, height - 1)
    xs = np.minimum((np.arange(w) * width) // w, width - 1)
    out = np.zeros((height, width))
    cnt = np.zeros((height, width))
    np.add.at(out, (ys[:, None], xs[None, :]), img)
    np.add.at(cnt, (ys[:, None], xs[None, :]), 1.0)
    return out / np.maximum(cnt, 1.0)


def _blur(img: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    if sigma <= 0:
        return img
    r = max(1, math.ceil(3 * sigma))
    x = np.arange(-r, r + 1)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    k /= k.sum()
    pad = np.pad(img, r, mode="edge")
    rows = np.zeros((pad.shape[0], img.shape[1]))
    for i in range(2 * r + 1):
        rows += k[i] * pad[:, i : i + img.shape[1]]
    out = np.zeros(img.shape)
    for i in range(2 * r + 1):
        out += k[i] * rows[i : i + img.shape[0], :]
    return out


def view_agreement(
    frame_rgb: NDArray[np.uint8],
    frame_depth_m: NDArray[np.floating],
    frame_intrinsics: CameraIntrinsics,
    frame_world_from_cam: NDArray[np.float64],
    photo_rgb: NDArray[np.uint8],
    photo_intrinsics: CameraIntrinsics,
    photo_world_from_cam: NDArray[np.float64],
    *,
    width: int = 64,
    blur_sigma_px: float = 1.0,
    depth_range_m: tuple[float, float] = (0.05, 20.0),
    colour: bool = False,
    highpass_sigma_px: float | None = 4.0,
) -> ViewAgreement:
    """Re-render an RGB-D frame from a hypothesised photo camera and correlate with the photo.

    Args:
        frame_rgb: (H, W, 3) uint8 frame colour.
        frame_depth_m: (H, W) z-depth in metres (0, non-finite or out of
            ``depth_range_m``: invalid).
        frame_intrinsics: The frame's intrinsics (any size; rescaled to the image).
        frame_world_from_cam: (4, 4) the frame's pose.
        photo_rgb: (h, w, 3) uint8 photo.
        photo_intrinsics: The photo camera's intrinsics (known or estimated).
        photo_world_from_cam: (4, 4) the hypothesised pose of the photo camera.
        width: Most pixels across the comparison (the photo's aspect is kept); fewer
            when the photo camera resolves finer angles than the frame.
        blur_sigma_px: Gaussian blur of both images at that width, pixels.
        depth_range_m: Valid depths.
        colour: Correlate the R, G and B channels separately and average the three
            NCCs (each invariant to its channel's gain and offset); False (default)
            correlates grey images, which measured more robust to sensor noise.
        highpass_sigma_px: Subtract a Gaussian blur of this sigma (pixels at the
            comparison width) first: a band-pass that ignores large-scale shading.
            Without it, the bright-ceiling / wall / dark-floor layout every room
            shares correlated unrelated views at up to 0.90; with it (4 px) at most
            0.34. None keeps the low frequencies.

    Returns:
        The agreement; ``ncc`` 0 and ``coverage`` 0 when no frame pixel lands in the photo.

    Raises:
        ShapeError: Images of the wrong shape or dtype, or depth not matching the frame.
        ConventionError / DegenerateInputError: A pose is not a rigid (4, 4) transform.
        ConfigError: ``width`` < 8 or a bad ``depth_range_m``.
    """
    prepared = _prepare(
        frame_rgb,
        frame_depth_m,
        frame_intrinsics,
        frame_world_from_cam,
        photo_rgb,
        photo_intrinsics,
        width=width,
        blur_sigma_px=blur_sigma_px,
        depth_range_m=depth_range_m,
        colour=colour,
    )
    return _score(
        prepared,
        as_pose("photo_world_from_cam", photo_world_from_cam),
        blur_sigma_px=blur_sigma_px,
        highpass_sigma_px=highpass_sigma_px,
    )


@dataclass(frozen=True, slots=True, eq=False)
class _Prepared:
    """What does not depend on the photo camera's pose: lifted frame pixels, photo targets."""

    src_pose: NDArray[np.float64]
    cam: NDArray[np.float64]
    """(M, 3) the frame's valid pixels in its camera frame."""
    values: NDArray[np.float64]
    """(M, C) their channel values."""
    targets: list[NDArray[np.float64]]
    """The photo's channels, area-resized and blurred to (th, tw)."""
    k_dst: CameraIntrinsics
    tw: int
    th: int


def _prepare(
    frame_rgb: NDArray[np.uint8],
    frame_depth_m: NDArray[np.floating],
    frame_intrinsics: CameraIntrinsics,
    frame_world_from_cam: NDArray[np.float64],
    photo_rgb: NDArray[np.uint8],
    photo_intrinsics: CameraIntrinsics,
    *,
    width: int,
    blur_sigma_px: float,
    depth_range_m: tuple[float, float],
    colour: bool,
) -> _Prepared:
    """Validate the inputs and do the pose-independent work once."""
    if width < 8:
        raise ConfigError(f"view_agreement: width must be >= 8, got {width}")
    lo, hi = depth_range_m
    if not 0.0 <= lo < hi:
        raise ConfigError(
            f"view_agreement: depth_range_m must satisfy 0 <= lo < hi, got {depth_range_m}"
        )
    for name, arr in (("frame_rgb", frame_rgb), ("photo_rgb", photo_rgb)):
        if not (
            isinstance(arr, np.ndarray)
            and arr.ndim == 3
            and arr.shape[2] == 3
            and arr.dtype == np.uint8
        ):
            raise ShapeError(
                name, "an (H, W, 3) uint8 array", getattr(arr, "shape", type(arr).__name__)
            )
    depth = np.asarray(frame_depth_m, np.float64)
    if depth.shape != frame_rgb.shape[:2]:
        raise ShapeError("frame_depth_m", f"shape {frame_rgb.shape[:2]}", depth.shape)
    src_pose = as_pose("frame_world_from_cam", frame_world_from_cam)

    fh, fw = frame_rgb.shape[:2]
    k_src = frame_intrinsics.scaled(fw, fh)
    ph, pw = photo_rgb.shape[:2]
    k_photo = photo_intrinsics.scaled(pw, ph)
    # Compare at most at the frame's angular resolution: a forward warp into a
    # finer (narrower or larger) photo camera would leave holes between its pixels.
    tw = min(width, pw, math.floor(pw * k_src.fx / k_photo.fx))
    tw = max(tw, 8)
    th = max(1, round(ph * tw / pw))
    targets = [_blur(_area_resize(c, tw, th), blur_sigma_px) for c in _channels(photo_rgb, colour)]

    src = np.stack(_channels(frame_rgb, colour), axis=-1)
    z = depth
    ok = np.isfinite(z) & (z > lo) & (z < hi)
    ii, jj = np.nonzero(ok)
    zz = z[ii, jj]
    cam = np.stack(
        [(jj + 0.5 - k_src.cx) / k_src.fx * zz, (ii + 0.5 - k_src.cy) / k_src.fy * zz, zz], axis=1
    )
    return _Prepared(src_pose, cam, src[ii, jj], targets, k_photo.scaled(tw, th), tw, th)


def _score(
    prep: _Prepared,
    dst_pose: NDArray[np.float64],
    *,
    blur_sigma_px: float,
    highpass_sigma_px: float | None,
) -> ViewAgreement:
    """Re-render the prepared frame into the photo camera at ``dst_pose`` and correlate."""
    tw, th, k_dst = prep.tw, prep.th, prep.k_dst
    dst_from_src = np.linalg.inv(dst_pose) @ prep.src_pose
    p = prep.cam @ dst_from_src[:3, :3].T + dst_from_src[:3, 3]
    front = p[:, 2] > 1e-3
    p, vals = p[front], prep.values[front]
    u = k_dst.fx * p[:, 0] / p[:, 2] + k_dst.cx
    v = k_dst.fy * p[:, 1] / p[:, 2] + k_dst.cy
    ui, vi = np.floor(u).astype(np.intp), np.floor(v).astype(np.intp)
    inside = (ui >= 0) & (ui < tw) & (vi >= 0) & (vi < th)
    if not inside.any():
        return ViewAgreement(0.0, 0.0)
    lin = vi[inside] * tw + ui[inside]
    depth_dst, vals = p[inside, 2], vals[inside]
    # z-buffer: the nearest point per pixel wins.
    order = np.lexsort((depth_dst, lin))
    lin, vals = lin[order], vals[order]
    first = np.ones(lin.size, bool)
    first[1:] = lin[1:] != lin[:-1]
    mask: NDArray[np.float64] = np.zeros(tw * th)
    mask[lin[first]] = 1.0
    mask = mask.reshape(th, tw)
    coverage = float(mask.mean())
    sel = mask > 0
    if sel.sum() < 16:
        return ViewAgreement(0.0, coverage)
    wsum = _blur(mask, blur_sigma_px)
    scores = []
    for c, photo_blurred in enumerate(prep.targets):
        img: NDArray[np.float64] = np.zeros(tw * th)
        img[lin[first]] = vals[first, c]
        img = img.reshape(th, tw)
        # Normalised convolution: blur the masked image and the mask, divide.
        rendered = _blur(img * mask, blur_sigma_px) / np.maximum(wsum, 1e-9)
        photo = photo_blurred
        if highpass_sigma_px is not None:
            wide = _blur(mask, highpass_sigma_px)
            rendered = rendered - _blur(rendered * mask, highpass_sigma_px) / np.maximum(wide, 1e-9)
            photo = photo - _blur(photo * mask, highpass_sigma_px) / np.maximum(wide, 1e-9)
        a = rendered[sel] - rendered[sel].mean()
        b = photo[sel] - photo[sel].mean()
        denom = float(np.sqrt((a * a).sum() * (b * b).sum()))
        scores.append(float((a * b).sum() / denom) if denom > 1e-12 else 0.0)
    return ViewAgreement(float(np.mean(scores)), coverage)


@dataclass(frozen=True, slots=True)
class LocalAgreement:
    """The best :class:`ViewAgreement` over small perturbations of a hypothesis."""

    agreement: ViewAgreement
    """The best-scoring perturbation's agreement (highest NCC among those covering
    at least ``min_coverage``; the unperturbed one when none does)."""
    photo_world_from_cam: NDArray[np.float64]
    """(4, 4) the hypothesis that scored it."""
    evaluated: int
    """How many hypotheses were rendered."""


def best_view_agreement(
    frame_rgb: NDArray[np.uint8],
    frame_depth_m: NDArray[np.floating],
    frame_intrinsics: CameraIntrinsics,
    frame_world_from_cam: NDArray[np.float64],
    photo_rgb: NDArray[np.uint8],
    photo_intrinsics: CameraIntrinsics,
    photo_world_from_cam: NDArray[np.float64],
    *,
    search_m: float = 0.1,
    search_deg: float = 3.0,
    min_coverage: float = 0.0,
    good_ncc: float | None = None,
    width: int = 64,
    blur_sigma_px: float = 1.0,
    depth_range_m: tuple[float, float] = (0.05, 20.0),
    colour: bool = False,
    highpass_sigma_px: float | None = 4.0,
) -> LocalAgreement:
    """:func:`view_agreement` at the hypothesis and, unless it already reaches
    ``good_ncc``, at its 26 neighbours: offsets of ``-search_m, 0, +search_m``
    along the camera's horizontal right and forward directions, and yaw turns of
    ``-search_deg, 0, +search_deg`` about the world's vertical through the camera.

    A pose estimate a few centimetres or a degree off re-renders a view that is
    shifted against the photo, and a band-passed NCC falls quickly with such a
    shift; a hypothesis metres off stays unrelated whichever neighbour is tried.
    The search makes the agreement a test of "the right place" rather than of
    the estimate's last centimetre. The frame is lifted once for all hypotheses.

    Args:
        frame_rgb, frame_depth_m, frame_intrinsics, frame_world_from_cam,
        photo_rgb, photo_intrinsics, photo_world_from_cam: As :func:`view_agreement`.
        search_m: Offset step, metres (>= 0; 0 with ``search_deg`` 0: no search).
        search_deg: Yaw step, degrees (>= 0).
        min_coverage: Perturbations covering less of the photo do not count.
        good_ncc: Stop at the first hypothesis (the unperturbed one first) reaching it.
        width, blur_sigma_px, depth_range_m, colour, highpass_sigma_px: As
            :func:`view_agreement`.

    Returns:
        The best agreement, its hypothesis and the number evaluated.

    Raises:
        ConfigError: Negative ``search_m`` or ``search_deg``; as :func:`view_agreement`.
    """
    if not (search_m >= 0 and search_deg >= 0):
        raise ConfigError(
            f"best_view_agreement: search_m and search_deg must be >= 0, got {search_m}, {search_deg}"
        )
    base = as_pose("photo_world_from_cam", photo_world_from_cam)
    prepared = _prepare(
        frame_rgb,
        frame_depth_m,
        frame_intrinsics,
        frame_world_from_cam,
        photo_rgb,
        photo_intrinsics,
        width=width,
        blur_sigma_px=blur_sigma_px,
        depth_range_m=depth_range_m,
        colour=colour,
    )
    right = base[:3, 0].copy()
    fwd = base[:3, 2].copy()
    right[2] = fwd[2] = 0.0
    for v in (right, fwd):
        n = float(np.linalg.norm(v))
        if n > 1e-9:
            v /= n
    hypotheses = [base]
    if search_m > 0 or search_deg > 0:
        steps = (0.0, -1.0, 1.0)
        for a, b, c in itertools.product(steps, steps, steps):
            if a == b == c == 0.0:
                continue
            pose = base.copy()
            pose[:3, :3] = rot_z(math.radians(c * search_deg)) @ base[:3, :3]
            pose[:3, 3] = base[:3, 3] + search_m * (a * right + b * fwd)
            hypotheses.append(pose)
    best: tuple[ViewAgreement, NDArray[np.float64]] | None = None
    first: ViewAgreement | None = None
    n = 0
    for pose in hypotheses:
        agreement = _score(
            prepared, pose, blur_sigma_px=blur_sigma_px, highpass_sigma_px=highpass_sigma_px
        )
        n += 1
        if first is None:
            first = agreement
        if agreement.coverage >= min_coverage and (best is None or agreement.ncc > best[0].ncc):
            best = (agreement, pose)
            if good_ncc is not None and agreement.ncc >= good_ncc:
                break
    if best is None:
        assert first is not None
        return LocalAgreement(first, base, n)
    return LocalAgreement(best[0], best[1], n)
