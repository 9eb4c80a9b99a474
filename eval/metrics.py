"""Pure metric functions of the evaluation (no models, no files): numpy in, numbers out.

Classification: confusion matrix (scikit-learn), per-class precision / recall / F1, accuracy.
Seeds: mean ± std of repeated runs. Camera motion (docs/interface.md §3 `action.camera_motion`):
angular-speed error ‖ω̂ - ω‖ (rad/s), direction error = angle between unit vectors (rad), scale error
|ŝ - s|. Planner: flow end-point error and keypoint-map errors. Viewpoint: screen-position error in
pixels and relative camera-position error in metres. Segmentation of mixed clips: frame accuracy and
boundary error (frames).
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
def segments_from_labels(labels: Sequence[int]) -> list[tuple[int, int, int]]:
    """Runs of equal labels as (start, end exclusive, label)."""
    labels = np.asarray(labels)
    if len(labels) == 0:
        return []
    cut = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [len(labels)]])
    return [(int(s), int(e), int(labels[s])) for s, e in zip(starts, ends)]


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
