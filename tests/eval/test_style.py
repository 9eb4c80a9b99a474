"""Mixed-clip segmentation with an oracle classifier (known answer), snippet-to-frame spreading."""

import numpy as np
import pytest
import torch

from mimicam.datasets.windows import Episode
from mimicam.eval import style as S


class OracleStyle(torch.nn.Module):
    """Reads the style from the mean background u-motion (the test clips use u = 0.03 (style - 2))."""

    def predict(self, batch):
        bg, mask = batch["bg_snippets"], batch["snippet_mask"].float()          # (B, S, 8, 128), (B, S)
        u = (bg[..., :64].mean((2, 3)) * mask).sum(1) / mask.sum(1)             # (B,)
        style = torch.clamp(torch.round(u / 0.03 + 2), 0, 4).long()
        prob = torch.nn.functional.one_hot(style, 5).float()
        return {"probabilities": prob, "style": style, "attention_fg": mask, "attention_bg": mask}


def _episode(clip_maker, styles, seed=0):
    data = clip_maker(np.asarray(styles), np.random.default_rng(seed))
    data["style"] = data["style"].reshape(-1)
    return Episode(0, "mixed", "test", [], data)


def test_snippet_to_frames_nearest_centre():
    # snippets start at 0, 4, 8 (centres 3.5, 7.5, 11.5) over 16 frames
    frames = S.snippet_to_frames(np.array([0, 1, 2]), 16)
    assert frames.tolist() == [0] * 6 + [1] * 4 + [2] * 6


@pytest.mark.parametrize("method", S.SEGMENTATION_METHODS)
def test_oracle_segmentation_finds_the_boundary(clip_maker, method):
    ep = _episode(clip_maker, [3] * 24 + [4] * 24)
    res = S.segment_clip(OracleStyle(), ep, half_window=2, smooth=3, min_len=2, method=method)
    scores = S.M.segmentation_scores(res["frame_labels"], ep.data["style"])
    assert [seg[2] for seg in res["segments"]] == [3, 4]
    assert scores["boundary_error"] <= 4.0            # one snippet stride
    assert scores["frame_accuracy"] >= 0.9


def test_change_points_of_a_piecewise_constant_sequence():
    rng = np.random.default_rng(0)
    x = np.concatenate([np.tile([1, 0, 0], (5, 1)), np.tile([0, 1, 0], (4, 1)), np.tile([0, 0, 1], (3, 1))])
    assert S.change_points(x + rng.normal(0, 0.05, x.shape)) == [0, 5, 9]
    assert S.change_points(rng.normal(0, 0.05, (12, 3))) == [0]               # noise alone: no change
    assert S.change_points(x, max_segments=2) == [0, 5]                       # the best single split
    assert S.change_points(x, min_len=5) == [0, 5]                            # parts of >= 5 rows: 5 + 7


def test_unknown_segmentation_method_is_refused(clip_maker):
    with pytest.raises(ValueError, match="method"):
        S.segment_clip(OracleStyle(), _episode(clip_maker, [0] * 16), method="hmm")


def test_oracle_classifies_single_clips_perfectly(clip_maker):
    eps = [Episode(i, f"c{i}", "test", [], _episode(clip_maker, [s] * 20, i).data) for i, s in enumerate(range(5))]
    out = S.classify_clips(OracleStyle(), eps)
    assert out["y_pred"].tolist() == out["y_true"].tolist() == [0, 1, 2, 3, 4]
    seg = S.evaluate_segmentation(OracleStyle(), eps + [_episode(clip_maker, [2] * 24 + [0] * 24)])
    assert seg["n_clips"] == 1 and seg["segment_classification"]["accuracy"] == pytest.approx(1.0)


def test_merge_short_runs():
    lab = np.array([1, 1, 1, 2, 1, 1, 3, 3, 3])
    assert S._merge_short_runs(lab, 2).tolist() == [1, 1, 1, 1, 1, 1, 3, 3, 3]
