"""Attention capture and RobustVGGT's cross-view scores (paper Eq. 7 inputs; internal).

Nothing here imports torch at module import: functions receive the module.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import NDArray

from anyimagenav.errors import BackendError

__all__ = [
    "QKCapture",
    "capture_output",
    "reference_attention_scores",
    "reference_feature_scores",
]


class QKCapture:
    """Capture the normalised queries and keys of one attention layer.

    Registers forward hooks on ``attn.q_norm`` and ``attn.k_norm`` (an
    ``nn.Identity`` when the layer has no QK-norm, which still fires hooks).
    Their outputs are ``(B, heads, tokens, head_dim)`` in VGGT, Pi3 and
    Depth-Anything-3. This is RobustVGGT's recipe: fused SDPA never
    materialises the attention weights, so they are recomputed from q and k
    (before RoPE, as RobustVGGT does).
    """

    def __init__(self, attn: Any) -> None:
        for name in ("q_norm", "k_norm"):
            if not hasattr(attn, name):
                raise BackendError(
                    f"attention layer {type(attn).__name__} has no '{name}' submodule to hook"
                )
        self._attn = attn
        self.q: Any = None
        self.k: Any = None
        self._handles: list[Any] = []

    def __enter__(self) -> QKCapture:
        def store(slot: str) -> Callable[[Any, Any, Any], None]:
            def hook(_module: Any, _inputs: Any, output: Any) -> None:
                setattr(self, slot, output.detach())

            return hook

        self._handles = [
            self._attn.q_norm.register_forward_hook(store("q")),
            self._attn.k_norm.register_forward_hook(store("k")),
        ]
        return self

    def __exit__(self, *exc: object) -> None:
        for h in self._handles:
            h.remove()
        self._handles = []


@contextmanager
def capture_output(module: Any) -> Iterator[dict[str, Any]]:
    """Context manager: ``box["output"]`` holds ``module``'s last forward output."""
    box: dict[str, Any] = {}

    def hook(_module: Any, _inputs: Any, output: Any) -> None:
        box["output"] = output

    handle = module.register_forward_hook(hook)
    try:
        yield box
    finally:
        handle.remove()


def reference_attention_scores(
    torch: Any,
    q: Any,
    k: Any,
    *,
    n_views: int,
    tokens_per_view: int,
    patch_start: int,
    batch_index: int = 0,
) -> NDArray[np.float64]:
    """Raw attention of each view's patches from the reference view's patch queries.

    RobustVGGT (paper Eq. 7 input): the reference view 0's patch queries
    attend over every token of every view (softmax over all keys, scaled by
    ``1/sqrt(d)``); the probabilities are averaged over heads and queries; a
    view's score is the mean attention mass on its patch tokens. (RobustVGGT
    then min-max normalises bilinearly upsampled maps over all views, a
    positive affine map that Eq. 8's min-max normalisation removes.)
    Computed head by head to bound memory.

    Args:
        torch: The torch module.
        q: (B, heads, T, d) queries of the layer, T = n_views * tokens_per_view.
        k: (B, heads, T, d) keys.
        n_views: Number of views in the sequence.
        tokens_per_view: Tokens per view (special tokens + patches).
        patch_start: Index of the first patch token within a view.
        batch_index: Which batch element to score.

    Returns:
        (n_views,) float64 scores (view 0's is its self-attention).
    """
    if q is None or k is None:
        raise BackendError("attention hooks captured nothing (did the layer run?)")
    if q.ndim != 4 or k.shape != q.shape:
        raise BackendError(f"unexpected q/k shapes {tuple(q.shape)} / {tuple(k.shape)}")
    total = n_views * tokens_per_view
    if q.shape[2] != total:
        raise BackendError(
            f"attention layer saw {q.shape[2]} tokens, expected {n_views} views x "
            f"{tokens_per_view} tokens = {total}"
        )
    qb = q[batch_index].float()
    kb = k[batch_index].float()
    q_ref = qb[:, patch_start:tokens_per_view]  # (heads, P, d)
    scale = 1.0 / math.sqrt(float(qb.shape[-1]))
    mass = torch.zeros(total, dtype=torch.float64)
    for h in range(qb.shape[0]):
        probs = torch.softmax((q_ref[h] @ kb[h].T) * scale, dim=-1)  # (P, T)
        mass += probs.mean(dim=0).double().cpu()
    mass /= qb.shape[0]
    per_view = mass.view(n_views, tokens_per_view)[:, patch_start:]
    return np.asarray(per_view.mean(dim=1).numpy(), dtype=np.float64)


def reference_feature_scores(torch: Any, tokens: Any) -> NDArray[np.float64]:
    """Mean cosine similarity between each view's patch tokens and the reference's.

    RobustVGGT's feature score: ``mean_{i,j} cos(f_k^i, f_ref^j)`` over all
    patch pairs, computed exactly as ``<mean_i f^_k^i, mean_j f^_ref^j>`` with
    ``f^`` the L2-normalised tokens (no P x P matrix).

    Args:
        torch: The torch module.
        tokens: (N, P, C) patch tokens of the final (global) layer.
    """
    t = torch.nn.functional.normalize(tokens.float(), p=2, dim=-1).mean(dim=1)  # (N, C)
    scores = (t @ t[0]).double().cpu().numpy()
    return np.asarray(scores, dtype=np.float64)
