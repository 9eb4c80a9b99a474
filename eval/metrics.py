"""Pure metric functions of the evaluation (no models, no files): numpy in, numbers out.

Classification: confusion matrix (scikit-learn), per-class precision / recall / F1, accuracy.
Seeds: mean ± std of repeated runs. Camera motion (docs/interface.md §3 `action.camera_motion`):
angular-speed error ‖ω̂ - ω‖ (rad/s), direction error = angle between unit vectors (rad), scale error
|ŝ - s|. Planner: flow end-point error and keypoint-map errors. Viewpoint: screen-position error in
pixels and relative camera-position error in metres. Segmentation of mixed clips: frame accuracy and
boundary error (frames). Comparisons: `bootstrap_compare`, the one place where an interval (bootstrap over
clips, paired when both are scored on the same samples) and the verdict "lower" / "higher" / "not
separable" are computed; `per_clip_means` makes the per-clip records it reads; `training_budget` reads a
checkpoint's steps / epochs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from mimicam.datasets.geometry import STYLE_NAMES

N_STYLES = len(STYLE_NAMES)


# -- classification -------------------------------------------------------------------------------
def confusion(y_true: Sequence[int], y_pred: Sequence[int], n_classes: int = N_STYLES) -> np.ndarray:
    """Confusion matrix (n_classes, n_classes) of counts: rows = true class, columns = predicted."""
    from sklearn.metrics import confusion_matrix

    return confusion_matrix(np.asarray(y_true, np.int64), np.asarray(y_pred, np.int64),
                            labels=list(range(n_classes)))


def normalize_rows(cm: np.ndarray) -> np.ndarray:
    """Row-normalised confusion matrix (each true class sums to 1; empty rows stay 0)."""
    cm = np.asarray(cm, np.float64)
    s = cm.sum(axis=1, keepdims=True)
    return np.divide(cm, s, out=np.zeros_like(cm), where=s > 0)


def classification_scores(y_true: Sequence[int], y_pred: Sequence[int], n_classes: int = N_STYLES,
                          names: Sequence[str] = STYLE_NAMES) -> dict[str, Any]:
    """Accuracy, macro F1 and per-class precision / recall / F1 / support (classes absent from both
    the labels and the predictions get 0, with support 0)."""
    from sklearn.metrics import precision_recall_fscore_support

    y_true, y_pred = np.asarray(y_true, np.int64), np.asarray(y_pred, np.int64)
    if len(y_true) != len(y_pred):
        raise ValueError(f"{len(y_true)} labels but {len(y_pred)} predictions")
    if len(y_true) == 0:
        raise ValueError("no samples to score")
    p, r, f, s = precision_recall_fscore_support(y_true, y_pred, labels=list(range(n_classes)),
                                                 zero_division=0)
    present = s > 0
    return {
        "accuracy": float((y_true == y_pred).mean()),
        "macro_f1": float(f[present].mean()) if present.any() else 0.0,
        "n": len(y_true),
        "per_class": {names[c]: {"precision": float(p[c]), "recall": float(r[c]), "f1": float(f[c]),
                                 "support": int(s[c])} for c in range(n_classes)},
    }


# -- seeds ----------------------------------------------------------------------------------------
def mean_std(values: Iterable[float]) -> dict[str, float]:
    """Mean and sample standard deviation (ddof = 1; 0 for a single value) of finite values."""
    v = np.asarray([float(x) for x in values], np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"mean": float("nan"), "std": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0, "n": len(v)}


def aggregate_seeds(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean ± std over runs of every numeric leaf shared by all runs (nested dicts are followed)."""
    if not runs:
        return {}
    out: dict[str, Any] = {}
    for k, v0 in runs[0].items():
        vals = [r.get(k) for r in runs]
        if isinstance(v0, dict) and all(isinstance(v, dict) for v in vals):
            out[k] = aggregate_seeds(vals)
        elif all(isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) for v in vals):
            out[k] = mean_std(vals)
    return out


def fmt_mean_std(ms: dict[str, float] | None, digits: int = 3) -> str:
    """'0.123 ± 0.004' ('0.123' for a single run, 'n/a' for none)."""
    if not ms or ms.get("n", 0) == 0 or not np.isfinite(ms.get("mean", np.nan)):
        return "n/a"
    if ms.get("n", 0) == 1:  # one seed: no spread to report
        return f"{ms['mean']:.{digits}f}"
    return f"{ms['mean']:.{digits}f} ± {ms['std']:.{digits}f}"


# -- camera motion (7 = ω (3), unit direction (3), scale (1)) -------------------------------------
def angular_speed_error(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """‖ω̂ - ω‖ per sample (rad/s): (N, 3), (N, 3) -> (N,)."""
    return np.linalg.norm(np.asarray(pred, np.float64) - np.asarray(true, np.float64), axis=-1)


def direction_error(pred: np.ndarray, true: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Angle (rad, in [0, π]) between direction vectors, normalised first: (N, 3), (N, 3) -> (N,)."""
    a, b = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), eps)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), eps)
    # atan2 of |a×b| and a·b is accurate near 0 and π, unlike acos
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1))


def scale_error(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """|ŝ - s| per sample (fraction of the image height): (N,) or (N, 1) -> (N,)."""
    return np.abs(np.asarray(pred, np.float64) - np.asarray(true, np.float64)).reshape(len(np.asarray(pred)), -1)[:, 0]


def camera_motion_errors(pred: np.ndarray, true: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample ω, direction and scale errors of 7-dim camera motions (N, 7)."""
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    if pred.shape != true.shape or pred.shape[-1] != 7:
        raise ValueError(f"expected two (N, 7) camera-motion arrays, got {pred.shape} and {true.shape}")
    return {"omega": angular_speed_error(pred[:, :3], true[:, :3]),     # (N,)
            "direction": direction_error(pred[:, 3:6], true[:, 3:6]),   # (N,)
            "scale": scale_error(pred[:, 6], true[:, 6])}               # (N,)


# -- planner maps ---------------------------------------------------------------------------------
def flow_epe(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """End-point error of flow maps (..., 2, H, W): mean over cells of ‖f̂ - f‖ -> (...)."""
    d = np.asarray(pred, np.float64) - np.asarray(true, np.float64)
    return np.sqrt((d ** 2).sum(axis=-3)).mean(axis=(-2, -1))


def keypoint_map_mse(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Mean squared error of keypoint maps (..., 13, H, W) -> (...)."""
    d = np.asarray(pred, np.float64) - np.asarray(true, np.float64)
    return (d ** 2).mean(axis=(-3, -2, -1))


def keypoint_peak_error(pred: np.ndarray, true: np.ndarray, min_peak: float = 0.5) -> np.ndarray:
    """Distance (cells) between the argmax of predicted and true keypoint maps (..., K, H, W), averaged
    over the keypoints whose true peak is at least `min_peak` (present keypoints) -> (...); NaN where
    no keypoint is present."""
    pred, true = np.asarray(pred), np.asarray(true)
    H, W = true.shape[-2:]
    fp = pred.reshape(*pred.shape[:-2], H * W).argmax(-1)
    ft = true.reshape(*true.shape[:-2], H * W).argmax(-1)
    dist = np.hypot(fp // W - ft // W, fp % W - ft % W).astype(np.float64)  # (..., K)
    present = true.max(axis=(-2, -1)) >= min_peak                          # (..., K)
    n = present.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (dist * present).sum(-1) / np.maximum(n, 1), np.nan)


# -- viewpoint (shot = x̂, ŷ, T_s (3, metres)) ----------------------------------------------------
def screen_position_error_px(pred: np.ndarray, true: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixel distance between centred normalised screen positions (N, 2): x̂ = (u - W/2)/(W/2)."""
    d = np.asarray(pred, np.float64)[..., :2] - np.asarray(true, np.float64)[..., :2]
    return np.hypot(d[..., 0] * width / 2.0, d[..., 1] * height / 2.0)


def camera_position_error_m(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) between camera positions in the subject frame (N, 3)."""
    return np.linalg.norm(np.asarray(pred, np.float64) - np.asarray(true, np.float64), axis=-1)


# -- segmentation of mixed clips ------------------------------------------------------------------
def boundaries(labels: Sequence[int]) -> np.ndarray:
    """Frame indices where the label changes (first frame of each new segment)."""
    labels = np.asarray(labels)
    return np.flatnonzero(labels[1:] != labels[:-1]) + 1


def segmentation_scores(pred: Sequence[int], true: Sequence[int]) -> dict[str, float]:
    """Frame accuracy, boundary error and segment counts of per-frame labels (T,).

    Boundary error: mean distance (frames) from each true boundary to the nearest predicted one; 0
    when the truth has no boundary, the clip length when the prediction has none. Over-segmentation
    shows in `n_pred_segments`."""
    pred, true = np.asarray(pred), np.asarray(true)
    if pred.shape != true.shape:
        raise ValueError(f"per-frame labels differ in length: {pred.shape} vs {true.shape}")
    bp, bt = boundaries(pred), boundaries(true)
    if len(bt) == 0:
        b_err = 0.0
    elif len(bp) == 0:
        b_err = float(len(true))
    else:
        b_err = float(np.mean([np.abs(bp - b).min() for b in bt]))
    return {"frame_accuracy": float((pred == true).mean()), "boundary_error": b_err,
            "n_true_segments": int(len(bt) + 1), "n_pred_segments": int(len(bp) + 1)}


# -- intervals and verdicts ------------------------------------------------------------------------
VERDICTS = ("lower", "higher", "not separable")


def _clip_sums(values, clips, weights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sorted unique clip ids, Σ w·x per clip, Σ w per clip) of the finite values."""
    x = np.asarray([np.nan if v is None else v for v in values], np.float64).reshape(-1)
    c = np.arange(len(x)) if clips is None else np.asarray(clips)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, np.float64).reshape(-1)
    if not len(x) == len(c) == len(w):
        raise ValueError(f"{len(x)} values, {len(c)} clip ids and {len(w)} weights")
    keep = np.isfinite(x) & (w > 0)
    uc, inv = np.unique(c[keep], return_inverse=True)
    return (uc, np.bincount(inv, weights=w[keep] * x[keep], minlength=len(uc)),
            np.bincount(inv, weights=w[keep], minlength=len(uc)))


def bootstrap_compare(a: Sequence[float], b: Sequence[float], clips: Sequence | None = None, *,
                      weights: Sequence[float] | None = None, b_clips: Sequence | None = None,
                      b_weights: Sequence[float] | None = None, n_boot: int = 1000, seed: int = 0,
                      level: float = 0.95) -> dict[str, Any]:
    """Mean of `a` minus mean of `b` with a percentile bootstrap interval over clips, and the verdict.

    Each value stands for `weights` samples (a per-clip mean over n pairs has weight n; default 1) of the
    clip `clips` (default: every value its own clip); a mean is Σ w·x / Σ w over the finite values.
    Paired (`b_clips` None): `b` is scored on the same samples as `a` (same clips and weights; a value
    that is NaN in either is dropped from both). Clips are the sorted unique ids; each of `n_boot`
    resamples draws as many clips with replacement, `np.random.default_rng(seed).integers(0, C, (n_boot,
    C))`, and takes the difference of the two means over the drawn clips' values. Unpaired (`b_clips`
    given): `a`'s clips are drawn first, then `b`'s from the same generator, `integers(0, C_b, (n_boot,
    C_b))`. Interval: `np.quantile` of the differences at (1 ∓ level) / 2.

    Verdict of `a` against `b`: "lower" when the whole interval is below 0, "higher" when above, else
    "not separable" (the interval contains 0). Returns {"a", "b", "diff", "rel" (diff / |b|), "ci" [lo,
    hi], "verdict", "paired", "n_clips", "n_boot", "level"}."""
    a_arr = np.asarray([np.nan if v is None else v for v in a], np.float64).reshape(-1)
    b_arr = np.asarray([np.nan if v is None else v for v in b], np.float64).reshape(-1)
    paired = b_clips is None
    if paired:
        if len(a_arr) != len(b_arr):
            raise ValueError(f"paired comparison of {len(a_arr)} and {len(b_arr)} values")
        both = np.isfinite(a_arr) & np.isfinite(b_arr)
        a_arr, b_arr = np.where(both, a_arr, np.nan), np.where(both, b_arr, np.nan)
        b_clips, b_weights = clips, weights
    ua, sa, wa = _clip_sums(a_arr, clips, weights)
    ub, sb, wb = _clip_sums(b_arr, b_clips, b_weights)
    out: dict[str, Any] = {"paired": paired, "n_boot": int(n_boot), "level": float(level),
                           "n_clips": int(len(ua)) if paired else [int(len(ua)), int(len(ub))]}
    if len(ua) == 0 or len(ub) == 0:
        return out | {"a": float("nan"), "b": float("nan"), "diff": float("nan"), "rel": float("nan"),
                      "ci": [float("nan"), float("nan")], "verdict": "not separable"}
    rng = np.random.default_rng(seed)
    ia = rng.integers(0, len(ua), (int(n_boot), len(ua)))
    ib = ia if paired else rng.integers(0, len(ub), (int(n_boot), len(ub)))
    diffs = sa[ia].sum(1) / wa[ia].sum(1) - sb[ib].sum(1) / wb[ib].sum(1)    # (n_boot,)
    lo, hi = (float(q) for q in np.quantile(diffs, [(1 - level) / 2, (1 + level) / 2]))
    ma, mb = float(sa.sum() / wa.sum()), float(sb.sum() / wb.sum())
    verdict = "lower" if hi < 0 else "higher" if lo > 0 else "not separable"
    return out | {"a": ma, "b": mb, "diff": ma - mb, "rel": (ma - mb) / abs(mb) if mb != 0 else float("nan"),
                  "ci": [lo, hi], "verdict": verdict}


def assign_clips(rows: np.ndarray, clips: Sequence[tuple[Any, np.ndarray]]) -> list[Any]:
    """Clip id of each sample, for samples cut from the clips in order (each clip's samples contiguous,
    clips without samples skipped): row i (d,) belongs to the first clip at or after the previous
    sample's whose rows (T, d) contain it exactly (float32 bytes)."""
    rows = np.ascontiguousarray(np.asarray(rows, np.float32))
    keys = [{np.ascontiguousarray(np.asarray(r, np.float32)).tobytes() for r in np.asarray(arr).reshape(len(arr), -1)}
            for _, arr in clips]
    out, k = [], 0
    for r in rows.reshape(len(rows), -1):
        b = r.tobytes()
        while k < len(clips) and b not in keys[k]:
            k += 1
        if k == len(clips):
            raise ValueError(f"sample {len(out)} is in none of the remaining clips: not cut from them in order")
        out.append(clips[k][0])
    return out


def _none_for_nan(x: np.ndarray) -> Any:
    """Nested lists of floats, None where not finite (JSON has no NaN)."""
    obj = np.asarray(x, np.float64).astype(object)
    obj[~np.isfinite(np.asarray(x, np.float64))] = None
    return obj.tolist()


def per_clip_means(clip_ids: Sequence[Any], values: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per-clip record of per-sample values (N,) or (N, S): {"clip_ids" (in order of first appearance),
    "n" (samples per clip), <name>: mean per clip over its finite samples (None where it has none), and
    "n_<name>" (finite samples per clip) where NaNs leave fewer than n}. Weighted by those counts, the
    per-clip means give back the pooled sample mean (`bootstrap_compare(..., weights=n)`)."""
    ids = list(dict.fromkeys(clip_ids))
    index = {c: j for j, c in enumerate(ids)}
    cid = np.asarray([index[c] for c in clip_ids], np.int64)
    n = np.bincount(cid, minlength=len(ids))
    out: dict[str, Any] = {"clip_ids": [str(c) for c in ids], "n": n.astype(int).tolist()}
    for name, v in values.items():
        v = np.asarray(v, np.float64)
        if len(v) != len(cid):
            raise ValueError(f"{name}: {len(v)} values for {len(cid)} clip ids")
        flat = v.reshape(len(v), -1)
        ok = np.isfinite(flat)
        sums, cnt = np.zeros((len(ids), flat.shape[1])), np.zeros((len(ids), flat.shape[1]))
        np.add.at(sums, cid, np.where(ok, flat, 0.0))
        np.add.at(cnt, cid, ok)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(cnt > 0, sums / np.maximum(cnt, 1), np.nan)
        shape = (len(ids),) + v.shape[1:]
        out[name] = _none_for_nan(mean.reshape(shape))
        if (cnt != n[:, None]).any():
            out[f"n_{name}"] = cnt.astype(int).reshape(shape).tolist()
    return out


def training_budget(meta: dict[str, Any]) -> dict[str, Any]:
    """Training budget of a checkpoint from its config.json: {"steps" (trained), "epochs", "max_steps"
    (configured: the resolved `train.*`, else `size.*`; None where unset; epochs None for a run that
    stopped at max_steps)}."""
    cfg = meta.get("config") or {}
    train, size = cfg.get("train") or {}, cfg.get("size") or {}
    pick = lambda k: train.get(k) if train.get(k) is not None else size.get(k)
    steps = None if meta.get("step") is None else int(meta["step"])
    max_steps = None if pick("max_steps") is None else int(pick("max_steps"))
    # a run that stopped at max_steps did not run its configured epochs: its budget is the steps alone
    epochs = None if pick("epochs") is None or (max_steps is not None and steps == max_steps) else int(pick("epochs"))
    return {"steps": steps, "epochs": epochs, "max_steps": max_steps}


def budgets_differ(budgets: dict[str, dict[str, Any] | None]) -> str | None:
    """'budgets differ: 76 vs 621 steps' (and/or epochs) when the named runs' budgets differ, else None."""
    known = {k: b for k, b in budgets.items() if b}
    parts = []
    for key, unit in (("steps", "steps"), ("epochs", "epochs")):
        vals = [b.get(key) for b in known.values()]
        if key == "epochs" and None in vals:  # a run budgeted by steps: its steps are what compares
            continue
        if len(set(vals)) > 1:
            parts.append(" vs ".join("?" if v is None else str(v) for v in vals) + f" {unit}")
    return ("budgets differ: " + ", ".join(parts) + " (" + " vs ".join(known) + ")") if parts else None
