"""Metrics on hand-made cases with known answers."""

import math

import numpy as np
import pytest

from mimicam.datasets.windows import label_runs
from mimicam.eval import metrics as M


def test_perfect_classifier_gives_identity_and_accuracy_one():
    y = [0, 1, 2, 3, 4, 0, 1, 2, 3, 4]
    cm = M.confusion(y, y)
    np.testing.assert_array_equal(M.normalize_rows(cm), np.eye(5))
    s = M.classification_scores(y, y)
    assert s["accuracy"] == 1.0 and s["macro_f1"] == 1.0
    assert all(c["f1"] == 1.0 and c["support"] == 2 for c in s["per_class"].values())


def test_known_confusions_give_known_scores():
    # class 0: 2 right, 1 called 1 ; class 1: 1 right ; class 2: absent
    y_true, y_pred = [0, 0, 0, 1], [0, 0, 1, 1]
    cm = M.confusion(y_true, y_pred)
    assert cm[0, 0] == 2 and cm[0, 1] == 1 and cm[1, 1] == 1 and cm.sum() == 4
    s = M.classification_scores(y_true, y_pred)
    assert s["accuracy"] == pytest.approx(0.75)
    assert s["per_class"]["fly-by"]["precision"] == pytest.approx(1.0)
    assert s["per_class"]["fly-by"]["recall"] == pytest.approx(2 / 3)
    assert s["per_class"]["fly-through"]["precision"] == pytest.approx(0.5)
    assert s["per_class"]["fly-through"]["f1"] == pytest.approx(2 / 3)
    assert s["per_class"]["follow"]["support"] == 0
    # macro F1 over the present classes only: (0.8 + 2/3) / 2
    assert s["macro_f1"] == pytest.approx((0.8 + 2 / 3) / 2)


def test_mean_std_and_aggregate():
    ms = M.mean_std([1.0, 2.0, 3.0])
    assert ms == {"mean": 2.0, "std": pytest.approx(1.0), "n": 3}
    assert M.mean_std([5.0])["std"] == 0.0
    agg = M.aggregate_seeds([{"a": 1.0, "b": {"c": 2.0}, "s": "x"}, {"a": 3.0, "b": {"c": 4.0}, "s": "y"}])
    assert agg["a"]["mean"] == 2.0 and agg["a"]["std"] == pytest.approx(math.sqrt(2))
    assert agg["b"]["c"]["mean"] == 3.0 and "s" not in agg
    assert M.fmt_mean_std(ms, 2) == "2.00 ± 1.00"
    assert M.fmt_mean_std(M.mean_std([0.5]), 2) == "0.50" and M.fmt_mean_std(M.mean_std([])) == "n/a"


def test_motion_errors_known_numbers():
    pred = np.array([[0.1, 0.0, 0.0, 1, 0, 0, 0.30], [0.0, 0.0, 0.0, 0, 0, 2, 0.5]])
    true = np.array([[0.0, 0.0, 0.0, 0, 1, 0, 0.25], [0.0, 0.3, 0.4, 0, 0, -1, 0.5]])
    e = M.camera_motion_errors(pred, true)
    np.testing.assert_allclose(e["omega"], [0.1, 0.5])
    np.testing.assert_allclose(e["direction"], [math.pi / 2, math.pi])   # orthogonal, opposite
    np.testing.assert_allclose(e["scale"], [0.05, 0.0], atol=1e-12)
    assert M.direction_error(np.array([[1.0, 1e-9, 0]]), np.array([[1.0, 0, 0]]))[0] < 1e-8


def test_flow_epe_of_constant_offset():
    true = np.random.default_rng(0).normal(size=(2, 3, 2, 20, 40))    # (B, N, 2, H, W)
    pred = true.copy()
    pred[:, :, 0] += 3.0
    pred[:, :, 1] -= 4.0
    np.testing.assert_allclose(M.flow_epe(pred, true), np.full((2, 3), 5.0))


def test_keypoint_map_errors():
    true = np.zeros((1, 13, 20, 40))
    true[0, 0, 5, 10] = 1.0                                         # only keypoint 0 present
    pred = np.zeros_like(true)
    pred[0, 0, 8, 14] = 1.0                                         # 3 rows, 4 columns off
    assert M.keypoint_peak_error(pred, true)[0] == pytest.approx(5.0)
    assert M.keypoint_map_mse(pred, true)[0] == pytest.approx(2 / (13 * 20 * 40))
    assert np.isnan(M.keypoint_peak_error(pred, np.zeros_like(true))[0])


def test_viewpoint_errors_in_pixels_and_metres():
    pred = np.array([[0.1, 0.0, 1.0, 2.0, 3.0]])
    true = np.array([[0.0, 0.1, 1.0, 2.0, 0.0]])
    # 0.1 of the half width (320) = 32 px, 0.1 of the half height (240) = 24 px -> 40 px
    assert M.screen_position_error_px(pred, true, 640, 480)[0] == pytest.approx(40.0)
    assert M.camera_position_error_m(pred[:, 2:], true[:, 2:])[0] == pytest.approx(3.0)


def test_segmentation_scores_on_hand_made_labels():
    true = [3] * 10 + [4] * 10                          # one boundary at 10
    pred = [3] * 12 + [4] * 8                           # boundary at 12: 2 frames late
    s = M.segmentation_scores(pred, true)
    assert s["frame_accuracy"] == pytest.approx(18 / 20)
    assert s["boundary_error"] == pytest.approx(2.0)
    assert s["n_true_segments"] == 2 and s["n_pred_segments"] == 2
    assert label_runs(true) == [(0, 10, 3), (10, 20, 4)]  # the runs the scores compare
    s = M.segmentation_scores([3] * 20, true)           # boundary missed: the clip length
    assert s["boundary_error"] == 20.0 and s["frame_accuracy"] == 0.5
    with pytest.raises(ValueError, match="differ in length"):
        M.segmentation_scores([1, 2], [1])


# -- bootstrap intervals and verdicts ----------------------------------------------------------------
def test_identical_inputs_are_not_separable_with_a_zero_width_interval():
    x = np.random.default_rng(1).normal(size=30)
    clips = np.repeat(np.arange(10), 3)
    r = M.bootstrap_compare(x, x.copy(), clips)
    assert r["verdict"] == "not separable" and r["ci"] == [0.0, 0.0] and r["diff"] == 0.0
    assert r["paired"] and r["n_clips"] == 10 and r["n_boot"] == 1000


def test_a_constant_shift_far_above_the_noise_is_lower_or_higher():
    rng = np.random.default_rng(2)
    b = rng.normal(1.0, 0.01, size=40)
    lo = M.bootstrap_compare(b - 0.5, b, np.arange(40) // 4)
    assert lo["verdict"] == "lower" and lo["ci"][1] < 0 and lo["diff"] == pytest.approx(-0.5)
    hi = M.bootstrap_compare(b + 0.5, b, b_clips=np.arange(40) // 4, clips=np.arange(40) // 4)   # unpaired
    assert hi["verdict"] == "higher" and hi["ci"][0] > 0 and not hi["paired"]
    assert lo["rel"] == pytest.approx(-0.5 / b.mean())


def test_seeded_interval_computed_by_hand():
    # 4 clips of 2, 1, 3, 2 samples (clip ids out of order), paired; then the unpaired case
    a = np.array([1.0, 2.0, 0.5, 3.0, 2.5, 2.0, 4.0, 1.0])
    b = np.array([0.5, 1.5, 1.0, 2.0, 2.0, 2.5, 1.0, 1.5])
    clips = np.array(["c", "c", "a", "d", "d", "d", "b", "b"])
    r = M.bootstrap_compare(a, b, clips, n_boot=200, seed=7, level=0.9)
    uc = np.unique(clips)                                              # sorted: a b c d
    sa = np.array([a[clips == c].sum() for c in uc])
    sb = np.array([b[clips == c].sum() for c in uc])
    n = np.array([(clips == c).sum() for c in uc], np.float64)
    idx = np.random.default_rng(7).integers(0, 4, (200, 4))
    d = sa[idx].sum(1) / n[idx].sum(1) - sb[idx].sum(1) / n[idx].sum(1)
    np.testing.assert_allclose(r["ci"], np.quantile(d, [0.05, 0.95]))
    assert r["diff"] == pytest.approx(a.mean() - b.mean())
    assert r["verdict"] == ("lower" if r["ci"][1] < 0 else "higher" if r["ci"][0] > 0 else "not separable")
    # per-clip means with weights = counts give the same interval as the samples
    pc = M.per_clip_means(clips, {"a": a, "b": b})
    assert pc["clip_ids"] == ["c", "a", "d", "b"] and pc["n"] == [2, 1, 3, 2]
    r2 = M.bootstrap_compare(pc["a"], pc["b"], pc["clip_ids"], weights=pc["n"], n_boot=200, seed=7, level=0.9)
    np.testing.assert_allclose(r2["ci"], r["ci"])
    # unpaired: a's clips drawn first, then b's from the same generator
    ru = M.bootstrap_compare(a, b[:3], clips, b_clips=["x", "x", "y"], n_boot=200, seed=7)
    g = np.random.default_rng(7)
    ia, ib = g.integers(0, 4, (200, 4)), g.integers(0, 2, (200, 2))
    sbu, nbu = np.array([2.0, 1.0]), np.array([2.0, 1.0])
    du = sa[ia].sum(1) / n[ia].sum(1) - sbu[ib].sum(1) / nbu[ib].sum(1)
    np.testing.assert_allclose(ru["ci"], np.quantile(du, [0.025, 0.975]))
    assert ru["n_clips"] == [4, 2] and ru["b"] == pytest.approx(1.0)


def test_nan_samples_are_dropped_and_budgets_are_read():
    a = [1.0, float("nan"), 3.0, None]
    b = [0.0, 5.0, 1.0, 2.0]
    r = M.bootstrap_compare(a, b)                                      # NaN / None in a: dropped from both
    assert r["a"] == 2.0 and r["b"] == 0.5 and r["n_clips"] == 2
    pc = M.per_clip_means(["u", "u", "v"], {"x": [[1.0, np.nan], [3.0, 2.0], [np.nan, np.nan]]})
    assert pc["x"] == [[2.0, 2.0], [None, None]] and pc["n_x"] == [[2, 1], [0, 0]]
    meta = {"step": 76, "config": {"train": {"epochs": None, "max_steps": 500}, "size": {"epochs": 3, "max_steps": 2}}}
    assert M.training_budget(meta) == {"steps": 76, "epochs": 3, "max_steps": 500}
    assert M.budgets_differ({"random": {"steps": 76, "epochs": 3}, "professional": {"steps": 621, "epochs": 3}}) \
        == "budgets differ: 76 vs 621 steps (random vs professional)"
    assert M.budgets_differ({"a": {"steps": 5, "epochs": 1}, "b": {"steps": 5, "epochs": 1}}) is None
    capped = {**meta, "step": 500}  # stopped by max_steps, not by its epochs
    assert M.training_budget(capped) == {"steps": 500, "epochs": None, "max_steps": 500}
    assert M.budgets_differ({"a": {"steps": 500, "epochs": None}, "b": {"steps": 500, "epochs": 3}}) is None
    assert "500 vs 621 steps" in M.budgets_differ({"a": {"steps": 500, "epochs": None}, "b": {"steps": 621, "epochs": 3}})


def test_assign_clips_follows_the_order_of_the_clips():
    c1, c2, c3 = np.arange(6.0).reshape(3, 2), np.arange(6.0, 12).reshape(3, 2), np.arange(12.0, 14).reshape(1, 2)
    rows = np.array([c1[2], c1[0], c3[0], c3[0]])                     # c2 has no samples
    assert M.assign_clips(rows, [("p", c1), ("q", c2), ("r", c3)]) == ["p", "p", "r", "r"]
    with pytest.raises(ValueError, match="in order"):
        M.assign_clips(np.array([c3[0], c1[0]]), [("p", c1), ("q", c2), ("r", c3)])
