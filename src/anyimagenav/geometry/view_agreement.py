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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from anyimagenav._validate import as_pose
from anyimagenav.errors import ConfigError, ShapeError
from anyimagenav.geometry.transforms import rot_z
from anyimagenav.geometry.visibility import FreeSpaceSource, unobserved_rays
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
    worst_cell_ncc: float = 0.0
    """The lowest NCC over the cells of a ``cells`` x ``cells`` grid on the photo that
    the frame covers at least half of and where the photo has structure (band-passed
    energy at least ``cell_min_energy`` of its most structured such cell's); the
    whole-image ``ncc`` when no cell is covered that well. A view that agrees on a
    repeated wall texture but lacks the photo's picture, shelf or doorway agrees
    overall and disagrees in that cell."""
    chroma_distance: float = 0.0
    """How much the colours differ: the mean over the grid cells covered at least half
    of the distance between frame and photo in log-chromaticity (log R/G, log B/G,
    each image's mean removed: exposure and white balance drop out; the photo's
    spread fitted to the frame's: gamma and saturation mostly do). About 0.01-0.05
    at the same place, 0.1-0.2 when a wooden floor is compared with a tiled one;
    0 when no cell is covered that well."""
    chroma_correlation: float = 1.0
    """How alike the *arrangement* of colours is: the correlation, over the grid cells
    covered at least half, of the frame's and the photo's per-cell log-chromaticity
    (log R/G, log B/G, each image's mean removed). Exposure and white balance shift
    these and drop out with the mean; a gamma or saturation change scales them and
    leaves the correlation alone. Measured on a development split with a person's
    goal photos: 0.96-1.00 at the true place, 0.33-0.79 at the wrong places that
    matched in grey (a purple wall where the photo shows a pink striped one). 1.0
    (nothing to tell) when the photo's cells vary in colour by less than
    0.03 (RMS) or fewer than two cells are covered; 0.0 when the
    photo's colours vary and the frame's do not."""
    structure_coverage: float = 0.0
    """Fraction of the photo's *structure* the frame covers: the share of the photo's
    band-passed energy (over the whole photo, the band-pass of ``highpass_sigma_px``;
    the mean removed without it) that lies on covered pixels. ``coverage`` counts
    pixels, this weighs them by what they show: a frame that covers a third of the
    photo, all of it bare floor, while the photo's furniture falls outside, covers
    a third of its area and almost none of its structure, and its NCC says nothing
    about the furniture. Equals ``coverage`` for a flat photo."""
    structure_in_view: float = 1.0
    """Fraction of the photo's structure that lies inside the frame camera's field of
    view turned to the hypothesis (directions only: where the frame's camera would
    see from the photo's viewpoint): the most ``structure_coverage`` can reach. 1
    when the frame's camera sees all the photo does; less when it is narrower, has
    another aspect, or looks elsewhere (a 69 deg 4:3 robot camera sees about 0.4 of
    a 90 deg square photo)."""

    @property
    def structure_coverage_in_view(self) -> float:
        """``structure_coverage`` relative to ``structure_in_view`` (in [0, 1]; 0 when
        the frame's camera sees none of the photo's structure): how much of what the
        frame's camera could show of the photo it does show."""
        if self.structure_in_view <= 1e-12:
            return 0.0
        return float(min(1.0, self.structure_coverage / self.structure_in_view))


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
    cells: int = 4,
    cell_min_energy: float = 0.5,
    free_space: bool = True,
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
        cells: Grid size of :attr:`ViewAgreement.worst_cell_ncc` (cells per side, >= 1).
        cell_min_energy: Structure a cell needs to count there, as a fraction of the
            most structured covered cell's band-passed energy (in [0, 1]).
        free_space: Leave out (as uncovered) the photo pixels whose ray crosses space
            the frame never saw before the surface the re-rendering put there
            (:func:`~anyimagenav.geometry.visibility.unobserved_rays`): from a higher or
            displaced photo camera, a table top the frame saw edge-on would otherwise
            show the floor behind it. False: every re-rendered pixel counts.

    Returns:
        The agreement; ``ncc`` 0 and ``coverage`` 0 when no frame pixel lands in the photo.

    Raises:
        ShapeError: Images of the wrong shape or dtype, or depth not matching the frame.
        ConventionError / DegenerateInputError: A pose is not a rigid (4, 4) transform.
        ConfigError: ``width`` < 8, a bad ``depth_range_m``, ``cells`` or ``cell_min_energy``.
    """
    return best_view_agreement(
        frame_rgb,
        frame_depth_m,
        frame_intrinsics,
        frame_world_from_cam,
        photo_rgb,
        photo_intrinsics,
        photo_world_from_cam,
        search_m=0.0,
        search_deg=0.0,
        width=width,
        blur_sigma_px=blur_sigma_px,
        depth_range_m=depth_range_m,
        colour=colour,
        highpass_sigma_px=highpass_sigma_px,
        cells=cells,
        cell_min_energy=cell_min_energy,
        free_space=free_space,
    ).agreement


def _check_cells(cells: int, cell_min_energy: float) -> None:
    if not (isinstance(cells, int) and cells >= 1):
        raise ConfigError(f"view_agreement: cells must be an int >= 1, got {cells!r}")
    if not 0.0 <= cell_min_energy <= 1.0:
        raise ConfigError(
            f"view_agreement: cell_min_energy must be in [0, 1], got {cell_min_energy!r}"
        )


def _cell_index(shape: tuple[int, int], cells: int) -> NDArray[np.intp]:
    """(h, w) grid-cell index of each pixel (row-major cells, ``cells`` per side)."""
    th, tw = shape
    rows = np.minimum(np.arange(th) * cells // th, cells - 1)
    cols = np.minimum(np.arange(tw) * cells // tw, cells - 1)
    return np.asarray(rows[:, None] * cells + cols[None, :], np.intp)


def _cell_sums(
    index: NDArray[np.intp], values: NDArray[np.float64], n_cells: int
) -> NDArray[np.float64]:
    return np.asarray(np.bincount(index, weights=values, minlength=n_cells), np.float64)


def _cell_nccs(
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    sel: NDArray[np.bool_],
    cell: NDArray[np.intp],
    covered: NDArray[np.float64],
    usable: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """NCC of ``a`` and ``b`` and ``b``'s energy (variance) in each usable grid cell
    (``covered``: the selected pixels per cell)."""
    n_cells = covered.size
    idx, x, y = cell[sel], a[sel], b[sel]
    n = np.maximum(covered, 1.0)
    sx, sy = _cell_sums(idx, x, n_cells), _cell_sums(idx, y, n_cells)
    vxx = np.maximum(_cell_sums(idx, x * x, n_cells) - sx * sx / n, 0.0)
    vyy = np.maximum(_cell_sums(idx, y * y, n_cells) - sy * sy / n, 0.0)
    vxy = _cell_sums(idx, x * y, n_cells) - sx * sy / n
    denom = np.sqrt(vxx * vyy)
    ncc = np.where(denom > 1e-12, vxy / np.maximum(denom, 1e-300), 0.0)
    return ncc[usable], (vyy / n)[usable]


_CHROMA_MIN_SPREAD = 0.03
"""RMS of a photo's per-cell log-chromaticity deviations below which its colours are
too uniform for :attr:`ViewAgreement.chroma_correlation` to tell anything (1.0)."""


def _cell_chroma_distances(
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    sel: NDArray[np.bool_],
    cell: NDArray[np.intp],
    covered: NDArray[np.float64],
    usable: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], float]:
    """Colour difference of (h, w, 3) images ``a`` and ``b`` in each usable grid cell,
    and the correlation of their colour arrangements.

    Each cell's mean colour becomes a log-chromaticity (log R/G, log B/G), minus the
    image's mean over the cells: exposure and white-balance gains drop out, and a
    gamma or saturation change scales what is left, so ``b``'s is scaled by the one
    gain in [0.5, 2.5] that fits ``a``'s best. The distance is the rest. The
    correlation (see :attr:`ViewAgreement.chroma_correlation`) is 1.0 when ``b``'s
    per-cell deviations have an RMS below ``_CHROMA_MIN_SPREAD`` or fewer than two
    cells are usable.
    """
    n_cells = covered.size
    idx = cell[sel]
    count = covered[usable]
    weight = count / max(float(count.sum()), 1.0)
    dev = []
    for img in (a, b):
        px = img[sel]
        sums = np.stack([_cell_sums(idx, px[:, c], n_cells) for c in range(3)], axis=1)
        logs = np.log(np.maximum(sums[usable] / np.maximum(count, 1.0)[:, None], 1.0 / 255.0))
        chroma = np.stack([logs[:, 0] - logs[:, 1], logs[:, 2] - logs[:, 1]], axis=1)
        dev.append(chroma - (weight[:, None] * chroma).sum(axis=0))
    da, db = dev
    power = float((db * db).sum())
    gain = float(np.clip((da * db).sum() / power, 0.5, 2.5)) if power > 1e-12 else 1.0
    dist = np.asarray(np.linalg.norm(da - gain * db, axis=1), np.float64)
    corr = 1.0
    if len(db) >= 2 and math.sqrt(power / len(db)) >= _CHROMA_MIN_SPREAD:
        power_a = float((da * da).sum())
        corr = float((da * db).sum() / math.sqrt(power_a * power)) if power_a > 1e-18 else 0.0
    return dist, corr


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
    rgb: NDArray[np.float64]
    """(M, 3) the frame's valid pixels' colour in [0, 1]."""
    photo_rgb: NDArray[np.float64]
    """(th, tw, 3) the photo's colour, area-resized."""
    structure: NDArray[np.float64]
    """(th, tw) the photo's band-passed energy per pixel."""
    k_dst: CameraIntrinsics
    tw: int
    th: int
    k_src: CameraIntrinsics
    """The frame's intrinsics at its image size."""
    rays: NDArray[np.float64]
    """(th * tw, 3) the photo's pixel rays in its camera frame (comparison resolution)."""
    free_space: FreeSpaceSource | None = None
    """The frame's depth for the free-space test; None: no test."""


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
    highpass_sigma_px: float | None,
    free_space: bool = True,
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
    rgb = frame_rgb[ii, jj].astype(np.float64) / 255.0
    photo_small = np.stack(
        [_area_resize(c, tw, th) for c in _channels(photo_rgb, colour=True)], axis=-1
    )
    k_dst = k_photo.scaled(tw, th)
    vv, uu = np.mgrid[0:th, 0:tw]
    rays = np.stack(
        [
            (uu.ravel() + 0.5 - k_dst.cx) / k_dst.fx,
            (vv.ravel() + 0.5 - k_dst.cy) / k_dst.fy,
            np.ones(th * tw),
        ],
        axis=1,
    )
    return _Prepared(
        src_pose=src_pose,
        cam=cam,
        values=src[ii, jj],
        targets=targets,
        rgb=rgb,
        photo_rgb=photo_small,
        structure=_photo_structure(targets, highpass_sigma_px),
        k_dst=k_dst,
        tw=tw,
        th=th,
        k_src=k_src,
        rays=rays,
        free_space=(FreeSpaceSource(np.where(ok, z, 0.0), k_src, src_pose) if free_space else None),
    )


def _score(
    prep: _Prepared,
    dst_pose: NDArray[np.float64],
    *,
    blur_sigma_px: float,
    highpass_sigma_px: float | None,
    cells: int,
    cell_min_energy: float,
) -> ViewAgreement:
    """Re-render the prepared frame into the photo camera at ``dst_pose`` and correlate."""
    tw, th, k_dst = prep.tw, prep.th, prep.k_dst
    dst_from_src = np.linalg.inv(dst_pose) @ prep.src_pose
    in_view = _structure_in_view(prep, dst_from_src[:3, :3])
    p = prep.cam @ dst_from_src[:3, :3].T + dst_from_src[:3, 3]
    src = np.flatnonzero(p[:, 2] > 1e-3)
    p = p[src]
    u = k_dst.fx * p[:, 0] / p[:, 2] + k_dst.cx
    v = k_dst.fy * p[:, 1] / p[:, 2] + k_dst.cy
    ui, vi = np.floor(u).astype(np.intp), np.floor(v).astype(np.intp)
    inside = (ui >= 0) & (ui < tw) & (vi >= 0) & (vi < th)
    if not inside.any():
        return ViewAgreement(0.0, 0.0, structure_in_view=in_view)
    lin = vi[inside] * tw + ui[inside]
    depth_dst, src = p[inside, 2], src[inside]
    # z-buffer: the nearest point per pixel wins.
    order = np.lexsort((depth_dst, lin))
    lin, src = lin[order], src[order]
    first = np.ones(lin.size, bool)
    first[1:] = lin[1:] != lin[:-1]
    lin, winners = lin[first], src[first]
    if prep.free_space is not None:
        hidden = unobserved_rays(
            prep.rays[lin], depth_dst[order][first], dst_pose, [prep.free_space]
        )
        lin, winners = lin[~hidden], winners[~hidden]
        if lin.size == 0:
            return ViewAgreement(0.0, 0.0, structure_in_view=in_view)
    mask: NDArray[np.float64] = np.zeros(tw * th)
    mask[lin] = 1.0
    mask = mask.reshape(th, tw)
    coverage = float(mask.mean())
    structure = _structure_share(prep.structure, mask, coverage)
    sel = mask > 0
    if sel.sum() < 16:
        return ViewAgreement(0.0, coverage, structure_coverage=structure, structure_in_view=in_view)
    wsum = _blur(mask, blur_sigma_px)
    # Grid cells the frame covers at least half of.
    cell = _cell_index((th, tw), cells)
    n_cells = cells * cells
    covered = np.bincount(cell[sel], minlength=n_cells).astype(np.float64)
    usable = covered >= 0.5 * np.bincount(cell.ravel(), minlength=n_cells)
    wide = _blur(mask, highpass_sigma_px) if highpass_sigma_px is not None else None
    scores = []
    cell_ncc: list[NDArray[np.float64]] = []
    cell_energy: list[NDArray[np.float64]] = []
    for c, photo_blurred in enumerate(prep.targets):
        img: NDArray[np.float64] = np.zeros(tw * th)
        img[lin] = prep.values[winners, c]
        img = img.reshape(th, tw)
        # Normalised convolution: blur the masked image and the mask, divide.
        rendered = _blur(img * mask, blur_sigma_px) / np.maximum(wsum, 1e-9)
        photo = photo_blurred
        if highpass_sigma_px is not None and wide is not None:
            rendered = rendered - _blur(rendered * mask, highpass_sigma_px) / np.maximum(wide, 1e-9)
            photo = photo - _blur(photo * mask, highpass_sigma_px) / np.maximum(wide, 1e-9)
        a = rendered[sel] - rendered[sel].mean()
        b = photo[sel] - photo[sel].mean()
        denom = float(np.sqrt((a * a).sum() * (b * b).sum()))
        scores.append(float((a * b).sum() / denom) if denom > 1e-12 else 0.0)
        cn, ce = _cell_nccs(rendered, photo, sel, cell, covered, usable)
        cell_ncc.append(cn)
        cell_energy.append(ce)
    ncc = float(np.mean(scores))
    worst = ncc
    if cell_ncc[0].size:
        per_cell = np.mean(cell_ncc, axis=0)
        energy = np.mean(cell_energy, axis=0)
        structured = energy >= cell_min_energy * energy.max()
        worst = float(per_cell[structured].min()) if energy.max() > 0 else ncc
    rendered_rgb = np.zeros((tw * th, 3))
    rendered_rgb[lin] = prep.rgb[winners]
    chroma, chroma_corr = _cell_chroma_distances(
        rendered_rgb.reshape(th, tw, 3), prep.photo_rgb, sel, cell, covered, usable
    )
    return ViewAgreement(
        ncc,
        coverage,
        worst,
        float(chroma.mean()) if chroma.size else 0.0,
        chroma_corr,
        structure,
        in_view,
    )


def _structure_in_view(prep: _Prepared, dst_from_src_rot: NDArray[np.float64]) -> float:
    """Share of the photo's structure on pixels whose ray, turned into the frame's
    camera (rotation only), falls inside the frame's image."""
    d = prep.rays @ dst_from_src_rot  # photo rays in the frame camera's axes
    k = prep.k_src
    z = d[:, 2]
    ok = z > 1e-6
    zs = np.where(ok, z, 1.0)
    u = k.fx * d[:, 0] / zs + k.cx
    v = k.fy * d[:, 1] / zs + k.cy
    inside = ok & (u >= 0) & (u <= k.width) & (v >= 0) & (v <= k.height)
    energy = prep.structure.ravel()
    total = float(energy.sum())
    if total <= 1e-12:
        return float(inside.mean())
    return float(energy[inside].sum() / total)


def _structure_share(
    energy: NDArray[np.float64], mask: NDArray[np.float64], coverage: float
) -> float:
    """Share of the photo's band-passed ``energy`` (th, tw) on the covered ``mask``."""
    total = float(energy.sum())
    if total <= 1e-12:
        return coverage
    return float(min(1.0, (energy * mask).sum() / total))


def _photo_structure(
    targets: list[NDArray[np.float64]], highpass_sigma_px: float | None
) -> NDArray[np.float64]:
    """(th, tw) the photo's band-passed energy per pixel, averaged over its channels."""
    energy = np.zeros(targets[0].shape)
    for photo in targets:
        detail = (
            photo - _blur(photo, highpass_sigma_px) if highpass_sigma_px else photo - photo.mean()
        )
        energy += detail * detail
    return energy / len(targets)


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
    accept: Callable[[ViewAgreement], bool] | None = None,
    width: int = 64,
    blur_sigma_px: float = 1.0,
    depth_range_m: tuple[float, float] = (0.05, 20.0),
    colour: bool = False,
    highpass_sigma_px: float | None = 4.0,
    cells: int = 4,
    cell_min_energy: float = 0.5,
    free_space: bool = True,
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
        accept: Stop at the first hypothesis (covering ``min_coverage``) for which it
            returns True, and return that one even when another scored a higher NCC
            (a check of several scores: ``lambda a: a.ncc >= 0.65 and
            a.worst_cell_ncc >= 0.2``); with ``good_ncc``, both must hold.
        width, blur_sigma_px, depth_range_m, colour, highpass_sigma_px, cells,
            cell_min_energy, free_space: As :func:`view_agreement`.

    Returns:
        The best agreement, its hypothesis and the number evaluated.

    Raises:
        ConfigError: Negative ``search_m`` or ``search_deg``; as :func:`view_agreement`.
    """
    if not (search_m >= 0 and search_deg >= 0):
        raise ConfigError(
            f"best_view_agreement: search_m and search_deg must be >= 0, got {search_m}, {search_deg}"
        )
    _check_cells(cells, cell_min_energy)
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
        highpass_sigma_px=highpass_sigma_px,
        free_space=free_space,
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
            prepared,
            pose,
            blur_sigma_px=blur_sigma_px,
            highpass_sigma_px=highpass_sigma_px,
            cells=cells,
            cell_min_energy=cell_min_energy,
        )
        n += 1
        if first is None:
            first = agreement
        if agreement.coverage < min_coverage:
            continue
        good = (good_ncc is not None or accept is not None) and (
            (good_ncc is None or agreement.ncc >= good_ncc)
            and (accept is None or accept(agreement))
        )
        if good:
            best = (agreement, pose)
            break
        if best is None or agreement.ncc > best[0].ncc:
            best = (agreement, pose)
    if best is None:
        assert first is not None
        return LocalAgreement(first, base, n)
    return LocalAgreement(best[0], best[1], n)
