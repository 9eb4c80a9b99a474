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


def test_matched_index_takes_the_first_match_on_the_path():
    """The one matching rule (the one MotionData runs): a content snippet met by several style snippets
    takes the first of them along the path, not the median or the last."""
    path = [(0, 0), (1, 1), (1, 2), (1, 3), (2, 4), (3, 4), (4, 5), (4, 6)]
    assert matched_index(path, 5).tolist() == [0, 1, 4, 4, 5]
    # first along the path, even for an (unusual) path listed out of order
    assert matched_index([(0, 2), (0, 1), (1, 3)], 2).tolist() == [2, 3]
    with pytest.raises(MatchingError, match="does not cover indices \\[1\\]"):
        matched_index([(0, 0), (2, 1)], 3)


def test_matched_index_on_a_real_warping_path():
    a = smooth_sequence(6, 4)
    b = a[[0, 1, 1, 1, 2, 3, 4, 5, 5]]          # b holds 3 copies of a[1] and 2 of a[5]
    path = match_snippets_dtw(a, b)
    assert matched_index(path, len(a)).tolist() == [0, 1, 4, 5, 6, 7]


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
