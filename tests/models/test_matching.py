import numpy as np
import pytest
import torch

from mimicam.models.matching import MatchingError, match_snippets_dtw, match_videos, matched_index


def smooth_sequence(n, d, seed=0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(size=(n, d)), axis=0)  # distinct consecutive rows


def test_warping_path_recovers_a_time_warp():
    a = smooth_sequence(20, 8)
    rng = np.random.default_rng(1)
    repeats = rng.integers(1, 4, size=20)  # every snippet of a repeated 1-3 times
    warp = np.repeat(np.arange(20), repeats)  # b[j] = a[warp[j]]
    b = a[warp]
    path = match_snippets_dtw(a, b)
    assert path[0] == (0, 0) and path[-1] == (19, len(b) - 1)
    assert set(path) == {(int(warp[j]), j) for j in range(len(b))}
    # the other way round: for each b snippet the matched a snippet is warp[j]
    back = matched_index([(j, i) for i, j in path], len(b))
    assert np.array_equal(back, warp)


def test_match_videos_on_tensors_and_errors():
    fg, bg = torch.randn(6, 64), torch.randn(6, 128)
    path = match_videos(fg, bg, fg, bg)
    assert path == [(i, i) for i in range(6)]
    with pytest.raises(MatchingError, match="widths differ"):
        match_snippets_dtw(np.zeros((3, 4)), np.zeros((3, 5)))
    with pytest.raises(MatchingError, match="non-empty"):
        match_snippets_dtw(np.zeros((0, 4)), np.zeros((3, 4)))
    with pytest.raises(MatchingError, match="NaN"):
        match_snippets_dtw(np.full((2, 4), np.nan), np.zeros((3, 4)))
