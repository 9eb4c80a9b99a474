"""Scoring a flight against its demo (issue #7; thesis §4.4.3, Figs. 4.18-4.21).

At the same relative progress (flown frame i of N ↔ demo frame round(i/(N-1) (M-1))): on-screen position
error of the skeleton centre (px; a centre behind the camera or off the frame counts as lost and scores
the half diagonal), on-screen size error (|Δ box height| / H), upper-body orientation error (deg), image
motion end-point errors (DIS flow cells, KLT bg_motion px). Of the flown path alone: minimum
camera-subject distance, safety-sphere violations (frames inside `limits.safety_distance` of
configs/dataset/synthetic.yaml, 2 m), RMS jerk (m/s³, third differences at the render rate), hover
fraction and decision time. Without feedback: the learned predictor's one-step errors along the
expert's flight (`open_loop_errors`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mimicam.datasets.labels import camera_motion_labels
from mimicam.eval.flight.sim import FlightRecord
from mimicam.models.style_extractor import SNIPPET_LENGTH

METRIC_KEYS = ("position_error_px", "size_error", "orientation_error_deg", "flow_epe", "bg_epe_px",
               "lost_fraction", "centre_offset_px", "min_distance_m", "safety_violations", "jerk_rms", "hover_fraction", "step_ms")
# what the report's generic flight section lists first (metrics.json "summary": policy -> these)
SUMMARY_KEYS = METRIC_KEYS[:-1]
OPEN_LOOP_KEYS = ("open_loop_omega", "open_loop_direction", "open_loop_scale")


def progress_index(n_flown: int, n_demo: int) -> np.ndarray:
    """Demo index (n_flown,) at the same relative progress as each flown frame."""
    u = np.linspace(0.0, 1.0, n_flown) if n_flown > 1 else np.zeros(1)
    return np.rint(u * (n_demo - 1)).astype(int)


def screen_errors(flown: FlightRecord, demo: FlightRecord, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Per flown frame: position error px, size error, orientation error deg, lost flag (time-normalised)."""
    W, H = size
    half_diag = 0.5 * float(np.hypot(W, H))
    fx, dx = np.asarray(flown.screen_xy, float), np.asarray(demo.screen_xy, float)  # (N, 2), (M, 2)
    j = progress_index(len(fx), len(dx))

    def lost(xy):
        return ~np.isfinite(xy).all(1) | (xy[:, 0] < 0) | (xy[:, 0] >= W) | (xy[:, 1] < 0) | (xy[:, 1] >= H)

    lf, ld = lost(fx), lost(dx)[j]
    pos = np.linalg.norm(np.nan_to_num(fx) - np.nan_to_num(dx[j]), axis=1)
    pos = np.where(lf | ld, half_diag, np.minimum(pos, half_diag))
    size_err = np.abs(np.asarray(flown.box_h) - np.asarray(demo.box_h)[j]) / H
    d_ori = np.asarray(flown.orientation) - np.asarray(demo.orientation)[j]
    ori = np.degrees(np.abs(np.angle(np.exp(1j * d_ori))))
    # how far from the image centre the flown subject is (not a demo comparison; 'on screen' check)
    centre = np.where(lf, half_diag, np.minimum(np.linalg.norm(np.nan_to_num(fx) - [W / 2, H / 2], axis=1), half_diag))
    return {"position_error_px": pos, "size_error": size_err, "orientation_error_deg": ori, "lost": lf,
            "centre_offset_px": centre}


def image_motion_errors(flown: FlightRecord, demo: FlightRecord, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """End-point errors of the image motion the camera caused, per sampled frame after the first: DIS flow
    cells (`flow_epe`, cells / interval) and the KLT grid motion field (`bg_epe_px`, px / interval)."""
    W, H = size
    ff, df = np.asarray(flown.flow)[1:], np.asarray(demo.flow)[1:]  # (D-1, 2, 20, 40)
    fb, db = np.asarray(flown.bg_motion)[1:], np.asarray(demo.bg_motion)[1:]  # (D-1, 2, 8, 8)
    if len(ff) == 0 or len(df) == 0:
        return {"flow_epe": np.zeros(0), "bg_epe_px": np.zeros(0)}
    j = progress_index(len(ff), len(df))
    flow = np.linalg.norm(ff - df[j], axis=1).mean((1, 2))
    scale = np.array([W, H], float)[None, :, None, None]
    bg = np.linalg.norm((fb - db[j]) * scale, axis=1).mean((1, 2))
    return {"flow_epe": flow, "bg_epe_px": bg}


def path_metrics(rec: FlightRecord, fps: float, radius: float | None = None) -> dict[str, float]:
    """Minimum distance to the subject, frames inside the safety sphere of `radius` m (default: the
    synthetic dataset's `limits.safety_distance`), RMS jerk of the flown path, hover fraction, step time."""
    if radius is None:
        from mimicam.eval.flight.scene import scene_spec

        radius = scene_spec().limits.safety_distance
    p = np.asarray(rec.positions, float)  # (N, 3)
    d = np.linalg.norm(p - np.asarray(rec.subject_centre, float), axis=1)
    jerk = np.diff(p, n=3, axis=0) * fps**3 if len(p) >= 4 else np.zeros((0, 3))
    jn = np.linalg.norm(jerk, axis=1)
    hover = [s.startswith("hover") for s in rec.status]
    return {"min_distance_m": float(d.min()), "safety_violations": int((d < radius).sum()),
            "jerk_rms": float(np.sqrt(np.mean(jn**2))) if len(jn) else 0.0,
            "jerk_max": float(jn.max()) if len(jn) else 0.0,
            "hover_fraction": float(np.mean(hover)) if hover else 0.0,
            "step_ms": float(np.nanmean(rec.step_ms)) if rec.step_ms else 0.0}


def score(flown: FlightRecord, demo: FlightRecord, size: tuple[int, int], fps: float,
          radius: float | None = None) -> dict[str, Any]:
    """All metrics of one flight against its demo (means over time, plus the series for plots)."""
    s = screen_errors(flown, demo, size)
    m = image_motion_errors(flown, demo, size)
    out: dict[str, Any] = {k: float(np.mean(v)) if len(v) else 0.0 for k, v in s.items() if k != "lost"}
    out["lost_fraction"] = float(np.mean(s["lost"]))
    out |= {k: float(np.mean(v)) if len(v) else 0.0 for k, v in m.items()}
    out |= path_metrics(flown, fps, radius)
    kinds = [x if not x.startswith("hover") else ":".join(x.split(":")[:2]) for x in flown.status]
    out["statuses"] = {k: kinds.count(k) for k in sorted(set(kinds))}
    out["series"] = {"position_error_px": s["position_error_px"].round(2).tolist(),
                     "flow_epe": m["flow_epe"].round(4).tolist()}
    return out


def open_loop_errors(learned, expert: FlightRecord, fps: float, height: int, stride: int = 3) -> dict[str, float]:
    """One-step (ω, v, s) errors of the learned predictor (a fly.LearnedPolicy) along the scripted
    expert's flight of the same scene, i.e. without feedback (what thesis Table 4.8 measures), to set
    beside the closed-loop numbers: window -7..0 of fg / bg, the expert's labels at -1 and 0 in, its
    label at +1 as the target."""
    from mimicam.eval.metrics import camera_motion_errors

    L = SNIPPET_LENGTH
    D = len(expert.sampled)
    if D < L + 1:
        return {}
    R = np.stack([expert.R_c2w[k] for k in expert.sampled])  # (D, 3, 3)
    t = np.stack([expert.positions[k] for k in expert.sampled])  # (D, 3)
    fg = np.asarray(expert.fg, np.float32)  # (D, 6)
    bg = np.asarray(expert.bg_motion, np.float32).reshape(D, 128)
    labels = camera_motion_labels(R, t, np.arange(D) * stride / fps, fg[:, 3] * height, height)  # (D, 7)
    pred, true = [], []
    for i in range(L - 1, D - 1):
        learned.set_progress(i / (D - 1))
        pred.append(learned.policy.predict_motion(fg[i - L + 1:i + 1], bg[i - L + 1:i + 1], labels[i], labels[i - 1]))
        true.append(labels[i + 1])
    e = camera_motion_errors(np.asarray(pred), np.asarray(true))
    return {f"open_loop_{k}": float(np.mean(v)) for k, v in e.items()}


def summarise(scored: dict[str, dict[str, dict[str, Any]]], policies: Sequence[str]) -> dict[str, dict[str, float]]:
    """Per policy over the demos it flew: the mean of each SUMMARY_KEYS metric, except min distance (the
    worst demo) and safety violations (frames, all demos); the open-loop errors' means where every demo has them."""
    summary = {}
    for p in policies:
        rows = [per[p] for per in scored.values() if p in per and "skipped" not in per[p]]
        if rows:
            summary[p] = {k: float(np.mean([r[k] for r in rows])) for k in SUMMARY_KEYS}
            summary[p]["min_distance_m"] = float(min(r["min_distance_m"] for r in rows))  # worst demo
            summary[p]["safety_violations"] = int(sum(r["safety_violations"] for r in rows))  # all demos
            for k in OPEN_LOOP_KEYS:
                if all(k in r for r in rows):
                    summary[p][k] = float(np.mean([r[k] for r in rows]))
    return summary
