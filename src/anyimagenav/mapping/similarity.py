"""Dense relevance between the current view and the goal image (paper Eq. 1), and
view-level scores for the proximity gate.

Two per-pixel forms (DESIGN.md section 3):

- ``"positional"``: Eq. 1 literally, the cosine between the features at the
  *same* patch ``(i, j)`` of ``I_t`` and ``I_g`` (both grids must match).
- ``"best_match"``: each current patch's best cosine over *all* goal patches,
  which does not assume the goal was taken from the current viewpoint. This
  is the default for the BEV projection.

Normalisation (:func:`normalise_relevance`) is explicit, and so is what the
gate threshold ``theta`` means under it:

- ``"none"``: raw cosines in [-1, 1]. ``S_rel = max S`` is a cosine; the
  paper's ``theta = 0.0014`` is meaningless here (it always fires).
- ``"sum1"``: negatives clipped to 0, then divided by the sum, so the map is
  a distribution over the ``N = h * w`` patches with mean ``1/N``
  (1/1369 = 0.00073 for a 37 x 37 DINOv2 grid); ``theta = 0.0014`` then means
  "the best patch holds about twice the uniform share".
- ``"softmax_sum1"``: ``softmax(S / temperature)`` over patches, also summing
  to 1, with the same reading of ``theta``.

Measured on synthetic apartments (DESIGN.md): every peak form is a weak
near/far signal; the view-level :func:`mutual_nn_fraction` is the best gate
score, with a per-goal quantile threshold (:class:`~anyimagenav.mapping.RelevanceGate`).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from anyimagenav.backends.base import FeatureMap
from anyimagenav.errors import ConfigError, ShapeError

__all__ = [
    "Normalisation",
    "RelevanceForm",
    "best_match_and_mutual_nn",
    "best_match_relevance",
    "dense_relevance",
    "mutual_nn_fraction",
    "normalise_relevance",
    "positional_relevance",
]

RelevanceForm = Literal["positional", "best_match"]
Normalisation = Literal["none", "sum1", "softmax_sum1"]


def _unit_features(name: str, fmap: FeatureMap | NDArray[np.floating]) -> NDArray[np.float32]:
    feats = fmap.features if isinstance(fmap, FeatureMap) else fmap
    if not isinstance(feats, np.ndarray) or feats.ndim != 3 or min(feats.shape) == 0:
        raise ShapeError(
            name, "a FeatureMap or a non-empty (h, w, d) array", getattr(feats, "shape", feats)
        )
    f = np.asarray(feats, dtype=np.float32)
    if not np.all(np.isfinite(f)):
        raise ShapeError(name, "finite feature values", "NaN or inf")
    norm = np.linalg.norm(f, axis=2, keepdims=True)
    # A zero descriptor has no direction: its cosine with anything is defined as 0.
    return np.asarray(np.where(norm > 1e-12, f / np.maximum(norm, 1e-12), 0.0), dtype=np.float32)


def positional_relevance(
    current: FeatureMap | NDArray[np.floating], goal: FeatureMap | NDArray[np.floating]
) -> NDArray[np.float64]:
    """Eq. 1 literally: cosine of the features at the same patch.

    Args:
        current: Features of ``I_t``, (h, w, d).
        goal: Features of ``I_g``, the same (h, w, d).

    Returns:
        (h, w) float64 cosines in [-1, 1].

    Raises:
        ShapeError: The grids or descriptor sizes differ.
    """
    a = _unit_features("current", current)
    b = _unit_features("goal", goal)
    if a.shape != b.shape:
        raise ShapeError("goal", f"features of shape {a.shape} (same as current)", b.shape)
    return np.asarray(np.clip(np.einsum("ijd,ijd->ij", a, b, dtype=np.float64), -1.0, 1.0))


def best_match_relevance(
    current: FeatureMap | NDArray[np.floating], goal: FeatureMap | NDArray[np.floating]
) -> NDArray[np.float64]:
    """Each current patch's best cosine over all goal patches.

    Args:
        current: Features of ``I_t``, (h, w, d).
        goal: Features of ``I_g``, (h', w', d) (any grid size).

    Returns:
        (h, w) float64 cosines in [-1, 1].
    """
    a = _unit_features("current", current)
    b = _unit_features("goal", goal)
    if a.shape[2] != b.shape[2]:
        raise ShapeError("goal", f"descriptor size {a.shape[2]} (same as current)", b.shape[2])
    sims = a.reshape(-1, a.shape[2]) @ b.reshape(-1, b.shape[2]).T
    out = np.clip(sims.max(axis=1).astype(np.float64), -1.0, 1.0)
    return np.asarray(out.reshape(a.shape[:2]), dtype=np.float64)


def mutual_nn_fraction(
    current: FeatureMap | NDArray[np.floating], goal: FeatureMap | NDArray[np.floating]
) -> float:
    """Fraction of mutual-nearest-neighbour patch pairs between the two views.

    A pair (p, q) is mutual when q is p's most similar goal patch and p is q's
    most similar current patch. The count is divided by ``min(N_current,
    N_goal)``, so the score lies in [0, 1]. This view-level score was the best
    near/far separator measured (ROC AUC 0.87, DESIGN.md section 3).
    """
    a = _unit_features("current", current)
    b = _unit_features("goal", goal)
    if a.shape[2] != b.shape[2]:
        raise ShapeError("goal", f"descriptor size {a.shape[2]} (same as current)", b.shape[2])
    sims = a.reshape(-1, a.shape[2]) @ b.reshape(-1, b.shape[2]).T
    fwd = sims.argmax(axis=1)
    back = sims.argmax(axis=0)
    mutual = int((back[fwd] == np.arange(sims.shape[0])).sum())
    return float(mutual / min(sims.shape))


def best_match_and_mutual_nn(
    current: FeatureMap | NDArray[np.floating], goal: FeatureMap | NDArray[np.floating]
) -> tuple[NDArray[np.float64], float]:
    """:func:`best_match_relevance` and :func:`mutual_nn_fraction` from one similarity matrix.

    The (N_current x N_goal) cosine matrix dominates both costs; this computes it once.
    """
    a = _unit_features("current", current)
    b = _unit_features("goal", goal)
    if a.shape[2] != b.shape[2]:
        raise ShapeError("goal", f"descriptor size {a.shape[2]} (same as current)", b.shape[2])
    sims = a.reshape(-1, a.shape[2]) @ b.reshape(-1, b.shape[2]).T
    fwd = sims.argmax(axis=1)
    best = np.clip(sims[np.arange(sims.shape[0]), fwd].astype(np.float64), -1.0, 1.0)
    mutual = int((sims.argmax(axis=0)[fwd] == np.arange(sims.shape[0])).sum())
    return np.asarray(best.reshape(a.shape[:2]), dtype=np.float64), float(mutual / min(sims.shape))


def normalise_relevance(
    relevance: NDArray[np.floating], normalisation: Normalisation, temperature: float = 0.05
) -> NDArray[np.float64]:
    """Apply the named normalisation over all pixels (see the module docstring).

    ``"sum1"`` of an all-non-positive map is all zeros (no pixel is relevant).

    Raises:
        ConfigError: Unknown normalisation or a non-positive temperature.
    """
    s = np.asarray(relevance, dtype=np.float64)
    if normalisation == "none":
        return np.array(s, dtype=np.float64)
    if normalisation == "sum1":
        pos = np.maximum(s, 0.0)
        total = float(pos.sum())
        return pos / total if total > 0 else np.zeros_like(pos)
    if normalisation == "softmax_sum1":
        if not (math.isfinite(temperature) and temperature > 0):
            raise ConfigError(f"temperature must be finite and > 0, got {temperature}")
        z = (s - s.max()) / temperature
        e = np.exp(z)
        return np.asarray(e / e.sum())
    raise ConfigError(
        f"normalisation must be 'none', 'sum1' or 'softmax_sum1', got {normalisation!r}"
    )


def dense_relevance(
    current: FeatureMap | NDArray[np.floating],
    goal: FeatureMap | NDArray[np.floating],
    form: RelevanceForm = "best_match",
    normalisation: Normalisation = "none",
    temperature: float = 0.05,
) -> NDArray[np.float64]:
    """The per-pixel relevance image ``S_t`` (Eq. 1) in the chosen form and normalisation."""
    if form == "positional":
        s = positional_relevance(current, goal)
    elif form == "best_match":
        s = best_match_relevance(current, goal)
    else:
        raise ConfigError(f"form must be 'positional' or 'best_match', got {form!r}")
    return normalise_relevance(s, normalisation, temperature)
