"""DTW matching of snippet-embedding sequences (thesis §4.4, Fig. 4.14), with dtaidistance.

A video is a sequence of snippet embeddings, each the concatenation [fg_embed; bg_embed] (64 + 128).
The warping path of multi-dimensional DTW pairs content snippets with style snippets of the same
"development progress"; the motion predictor's meta-learning term uses these pairs, each content
snippet taking the style snippet it meets first on the path (`matched_index`, the one matching rule).
"""

from __future__ import annotations

import numpy as np
from dtaidistance import dtw_ndim


class MatchingError(ValueError):
    """Embedding sequences that cannot be matched (wrong rank, mismatched widths, empty, NaN)."""


def _as_sequence(x, name: str) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
    if a.ndim != 2 or a.shape[0] == 0:
        raise MatchingError(f"{name}: expected a non-empty (S, D) embedding sequence, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise MatchingError(f"{name}: embeddings contain NaN or inf")
    return a


def match_snippets_dtw(emb_a, emb_b, window: int | None = None) -> list[tuple[int, int]]:
    """Warping path [(i, j), ...] between emb_a (Sa, D) and emb_b (Sb, D), from (0, 0) to (Sa-1, Sb-1).

    Euclidean multi-dimensional DTW (``dtaidistance.dtw_ndim.warping_path``); `window` is an optional
    Sakoe-Chiba band width in snippets. Accepts numpy arrays or torch tensors.
    """
    a, b = _as_sequence(emb_a, "emb_a"), _as_sequence(emb_b, "emb_b")
    if a.shape[1] != b.shape[1]:
        raise MatchingError(f"embedding widths differ: emb_a has D={a.shape[1]}, emb_b has D={b.shape[1]}")
    kwargs = {} if window is None else {"window": int(window)}
    path = dtw_ndim.warping_path(a, b, **kwargs)
    return [(int(i), int(j)) for i, j in path]


def matched_index(path: list[tuple[int, int]], n_a: int) -> np.ndarray:
    """The one content → style matching rule: for every index i < n_a of sequence a, the index of b
    that i meets FIRST along the warping path (the lowest one for a monotone DTW path).

    This is the rule the motion-predictor pairs (`mimicam.datasets.windows.MotionData`) are built with;
    every snippet of a must be on the path.
    """
    out = np.full(n_a, -1, dtype=np.int64)
    for i, j in path:
        if 0 <= i < n_a and out[i] < 0:
            out[i] = j
    if (out < 0).any():
        raise MatchingError(f"warping path does not cover indices {np.flatnonzero(out < 0).tolist()} of a")
    return out


def match_videos(fg_a, bg_a, fg_b, bg_b, window: int | None = None) -> list[tuple[int, int]]:
    """Warping path between two videos given their snippet embeddings fg (S, 64) and bg (S, 128)."""
    cat = lambda f, g: np.concatenate([_as_sequence(f, "fg"), _as_sequence(g, "bg")], axis=1)
    return match_snippets_dtw(cat(fg_a, bg_a), cat(fg_b, bg_b), window=window)
