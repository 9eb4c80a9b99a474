"""Scoring a flight against its demo (issue #7; thesis §4.4.3, Figs. 4.18-4.21).

At the same relative progress (flown frame i of N ↔ demo frame round(i/(N-1) (M-1))): on-screen position
error of the skeleton centre (px; a centre behind the camera or off the frame counts as lost and scores
the half diagonal), on-screen size error (|Δ box height| / H), upper-body orientation error (deg), image
motion end-point errors (DIS flow cells, KLT bg_motion px). Of the flown path alone: minimum
camera-subject distance, safety-sphere violations (frames inside `limits.safety_distance` of
configs/dataset/synthetic.yaml, 2 m), RMS jerk (m/s³, third differences at the render rate), hover
fraction and decision time. Without feedback: the learned predictor's one-step errors along the
expert's flight (`open_loop_errors`).

The imitation score (issue #17, `imitation`): `style_success`, whether the flown camera path relative to
the subject passes the geometric test of the demo's style (datasets/synthetic/style_tests.py, the
definitions the renderer makes the styles with; a mixed demo per segment); the subject-frame path error
(`path_error`: DTW-aligned azimuth change, elevation, distance ratio and on-screen size of flown vs demo
camera); `lost_vs_demo` (lost fraction minus the demo's own); and, given a style extractor, the learned
judge (`judge_clip`: its class of the flown clip, and its agreement with the geometric verdict).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mimicam.datasets.labels import camera_motion_labels
from mimicam.datasets.synthetic.style_tests import (
    SubjectFramePath,
    segment_frames,
    style_passes,
    subject_frame_path,
)
from mimicam.eval.flight.sim import FlightRecord
from mimicam.eval.metrics import bootstrap_compare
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
    worst demo) and safety violations (frames, all demos); the open-loop errors' means where every demo has them.
    Where every demo has the imitation score: the means of IMITATION_KEYS and PATH_KEYS, `style_success_single`
    (single-style demos) and `style_success_mixed` (share of the mixed demos' segments that pass); the
    learned judge's JUDGE_KEYS likewise."""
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
            if all("style_segments" in r for r in rows):
                summary[p] |= {k: float(np.mean([r[k] for r in rows])) for k in IMITATION_KEYS + PATH_KEYS}
                single = [r["style_success"] for r in rows if len(r["style_segments"]) == 1]
                mixed = [s["passed"] for r in rows if len(r["style_segments"]) > 1 for s in r["style_segments"]]
                if single:
                    summary[p]["style_success_single"] = float(np.mean(single))
                if mixed:
                    summary[p]["style_success_mixed"] = float(np.mean(mixed))
            for k in JUDGE_KEYS:
                if all(k in r for r in rows):
                    summary[p][k] = float(np.mean([r[k] for r in rows]))
    return summary


#: (learned policy, baseline) pairs compared with paired intervals over demos, where both flew
COMPARED = (("proposed", "follow"), ("proposed", "best-view"), ("dagger", "follow"), ("dagger", "best-view"),
            ("dagger", "proposed"), ("duan", "proposed"), ("literal", "proposed"), ("proposed", "constant"),
            ("dagger", "constant"))


def compare_policies(scored: dict[str, dict[str, dict[str, Any]]], pairs=COMPARED,
                     keys: Sequence[str] = ("style_success", "path_error")) -> list[dict[str, Any]]:
    """Paired 95 % bootstrap over demos (eval/metrics.bootstrap_compare) of `a` minus `b` for each (a, b)
    in `pairs` that both flew every demo with the imitation score: [{"policy_a", "policy_b", "key", and the
    comparison: "a" / "b" their means, "diff", "ci", "verdict", ...}]."""
    out = []
    for a, b in pairs:
        rows = [(per[a], per[b]) for per in scored.values()
                if all(p in per and "skipped" not in per[p] for p in (a, b))]
        if not rows or len(rows) != len(scored) or not all(k in r for pair in rows for r in pair for k in keys):
            continue
        for k in keys:
            cmp = bootstrap_compare([ra[k] for ra, _ in rows], [rb[k] for _, rb in rows], n_boot=2000)
            out.append(cmp | {"policy_a": a, "policy_b": b, "key": k})
    return out


def style_success_by_style(scored: dict[str, dict[str, dict[str, Any]]], policies: Sequence[str]
                           ) -> dict[str, dict[str, float]]:
    """Per policy: the share of passing demos per demo style (single-style demos), `mixed` (share of the
    mixed demos' segments that pass), `all` (mean style_success over the demos) and `n` per style."""
    out: dict[str, dict[str, Any]] = {}
    for p in policies:
        by: dict[str, list[float]] = {}
        for per in scored.values():
            r = per.get(p)
            if r is None or "skipped" in r or "style_segments" not in r:
                continue
            segs = r["style_segments"]
            key = segs[0]["style"] if len(segs) == 1 else "mixed"
            by.setdefault(key, []).extend([float(s["passed"]) for s in segs])
            by.setdefault("all", []).append(float(r["style_success"]))
        if by:
            out[p] = {k: float(np.mean(v)) for k, v in by.items()} | {"n": {k: len(v) for k, v in by.items()}}
    return out


# ------------------------------------------------------------------------- imitation score (issue #17)
#: what the table and the report's summary add per policy (metrics.json summary.<policy>.<key>)
IMITATION_KEYS = ("style_success", "path_error", "lost_vs_demo")
PATH_KEYS = ("path_error", "path_azimuth_deg", "path_elevation_deg", "path_distance_ratio", "path_size")
JUDGE_KEYS = ("judge_success", "judge_agreement")
#: the subject-frame path error's units: a difference of one unit in every component costs 1
#: (azimuth change 90°, elevation 30°, distance a factor 2, on-screen height a quarter of the frame)
PATH_SCALES = {"azimuth_deg": 90.0, "elevation_deg": 30.0, "log_distance": float(np.log(2.0)), "size": 0.25}
#: Sakoe-Chiba band of the path DTW, as a share of the longer path: the alignment may shift progress,
#: not map a clip's start onto its end
PATH_DTW_BAND = 0.25


def subject_path(rec: FlightRecord, scene) -> SubjectFramePath:
    """The flown (or demo) camera path of `rec` relative to the subject of `scene` (datasets/synthetic/
    style_tests.py `SubjectFramePath`: the renderer's smoothed subject centre and heading)."""
    from mimicam.datasets.synthetic.styles import subject_ref

    n = len(rec.positions)
    return subject_frame_path(scene.motion.times[:n], np.asarray(rec.positions, float), np.asarray(rec.R_c2w, float),
                              _take_ref(subject_ref(scene.motion), n))


def _take_ref(ref, n: int):
    from dataclasses import replace

    return replace(ref, times=ref.times[:n], centre=ref.centre[:n], smooth=ref.smooth[:n], heading=ref.heading[:n],
                   speed=ref.speed[:n])


def judged_segments(segments: Sequence[dict], n_labelled: int, n_flown: int) -> list[tuple[str, np.ndarray]]:
    """(style, flown frame indices) per labelled segment ({"style", "start", "end", "transition"} of a
    clip of n_labelled frames, as `styles.CameraTrajectory.segments`), the frames mapped onto a flight of
    n_flown frames at the same relative progress; `style_tests.segment_frames` picks the frames."""
    out = []
    for k, seg in enumerate(segments):
        idx = segment_frames(list(segments), k)
        if n_labelled != n_flown:
            idx = np.unique(np.rint(idx * (n_flown - 1) / max(n_labelled - 1, 1)).astype(int))
        out.append((str(seg["style"]), idx[(idx >= 0) & (idx < n_flown)]))
    return out


def style_success(path: SubjectFramePath, segments: Sequence[tuple[str, np.ndarray]]) -> dict[str, Any]:
    """The geometric verdict (style_tests.style_passes) of a flown path: a single-style clip on all its
    frames, a mixed one per segment (amounts scaled by the segment's share). `style_success` = the share
    of segments that pass; `style_segments`: each segment's style, frames, verdict and failed criteria."""
    n = len(path)
    rows = []
    for style, idx in segments:
        if len(segments) == 1:
            ok, det = style_passes(style, path)
        else:
            ok, det = style_passes(style, path, idx, n)
        rows.append({"style": style, "start": int(idx[0]) if len(idx) else 0, "end": int(idx[-1]) + 1 if len(idx) else 0,
                     "passed": bool(ok), "failed": {k: [d["value"], d["op"], d["threshold"]] for k, d in det.items()
                                                    if not d["ok"]}})
    return {"style_success": float(np.mean([r["passed"] for r in rows])) if rows else 0.0, "style_segments": rows}


def path_features(path: SubjectFramePath, box_h: Sequence[float], height: int) -> np.ndarray:
    """Per frame (T, 4): azimuth change since the first frame (deg, about the subject from its direction
    of travel, as the orbit test), elevation (deg), log distance (m), on-screen box height / H."""
    P = path.travel_positions()
    az = np.degrees(np.unwrap(np.arctan2(P[:, 1], P[:, 0])))
    el = np.degrees(path.elevation())
    d = np.log(np.maximum(path.distance(), 1e-3))
    size = np.asarray(box_h, float)[:len(P)] / float(height)
    return np.stack([az - az[0], el, d, size], 1)


def path_error(flown: np.ndarray, demo: np.ndarray) -> dict[str, float]:
    """DTW-aligned subject-frame path error of flown vs demo `path_features` (N, 4), (M, 4): the warping
    path of multi-dimensional DTW on the features in PATH_SCALES units (band PATH_DTW_BAND), then along it
    the mean |Δ azimuth change| (deg), |Δ elevation| (deg), distance ratio (mean of max(d_f/d_d, d_d/d_f)),
    |Δ size| (share of H), and `path_error` = the mean over the four of their differences in PATH_SCALES
    units. The flown path is also compared mirrored (azimuth change negated: an orbit the other way
    round, a pass on the other side) and the better of the two kept."""
    from mimicam.models.matching import match_snippets_dtw

    scale = np.array([PATH_SCALES["azimuth_deg"], PATH_SCALES["elevation_deg"], PATH_SCALES["log_distance"],
                      PATH_SCALES["size"]])
    band = max(2, int(np.ceil(PATH_DTW_BAND * max(len(flown), len(demo)))) + abs(len(flown) - len(demo)))
    best = None
    for sign in (1.0, -1.0):
        f = flown * np.array([sign, 1.0, 1.0, 1.0])
        wp = np.asarray(match_snippets_dtw(f / scale, demo / scale, window=band))  # (L, 2)
        diff = np.abs(f[wp[:, 0]] - demo[wp[:, 1]])  # (L, 4)
        cost = float(np.mean(diff / scale))
        if best is None or cost < best[0]:
            best = (cost, diff)
    cost, diff = best
    return {"path_error": cost, "path_azimuth_deg": float(diff[:, 0].mean()), "path_elevation_deg": float(diff[:, 1].mean()),
            "path_distance_ratio": float(np.exp(diff[:, 2]).mean()), "path_size": float(diff[:, 3].mean())}


def lost_mask(rec: FlightRecord, size: tuple[int, int]) -> np.ndarray:
    """Frames (N,) whose skeleton centre is behind the camera or off the frame (as `screen_errors`)."""
    W, H = size
    xy = np.asarray(rec.screen_xy, float)
    return ~np.isfinite(xy).all(1) | (xy[:, 0] < 0) | (xy[:, 0] >= W) | (xy[:, 1] < 0) | (xy[:, 1] >= H)


def imitation(flown: FlightRecord, demo: FlightRecord, scene, demo_scene, segments: Sequence[tuple[str, np.ndarray]],
              size: tuple[int, int]) -> dict[str, Any]:
    """The imitation score of one flight (issue #17): `style_success` (+ `style_segments`), the path
    error (PATH_KEYS) of the flown vs the demo camera path in the subject frame, and `lost_vs_demo` =
    the flight's lost fraction minus the demo's own (`demo_lost_fraction`). `segments`: (style, flown
    frames) to judge (`judged_segments`)."""
    fp, dp = subject_path(flown, scene), subject_path(demo, demo_scene)
    out = style_success(fp, segments)
    out |= path_error(path_features(fp, flown.box_h, size[1]), path_features(dp, demo.box_h, size[1]))
    lost_f, lost_d = float(np.mean(lost_mask(flown, size))), float(np.mean(lost_mask(demo, size)))
    out["demo_lost_fraction"] = lost_d
    out["lost_vs_demo"] = lost_f - lost_d
    return out


# --------------------------------------------------------------------------------- the learned judge
def load_judge(path: str | None):
    """The style extractor that judges flown clips: an exported `.pt` (torch.jit.load) or a checkpoint
    folder / root (eager); None stays None (no learned judge)."""
    if path is None:
        return None
    import torch

    if str(path).endswith(".pt"):
        return torch.jit.load(str(path), map_location="cpu").eval()
    from mimicam.core import checkpoint as ck

    return ck.load_model(path).eval()


def judge_clip(extractor, rec: FlightRecord, segments: Sequence[tuple[str, np.ndarray]]) -> list[str]:
    """The style extractor's class of each segment of a flown clip (its fg / bg_motion features at the
    sampled frames inside the segment's frames, cut into snippets as the policy's demo): style names."""
    import torch

    from mimicam.datasets.geometry import STYLE_CLASSES
    from mimicam.eval.flight.fly import demo_snippets

    sampled = np.asarray(rec.sampled)
    fg = np.asarray(rec.fg, np.float32)  # (D, 6)
    bg = np.asarray(rec.bg_motion, np.float32).reshape(len(fg), -1)  # (D, 128)
    out = []
    for _, idx in segments:
        keep = np.isin(sampled, idx) if len(segments) > 1 else np.ones(len(sampled), bool)
        if not keep.any():
            keep = np.ones(len(sampled), bool)
        f, b = demo_snippets(fg[keep], bg[keep])
        with torch.no_grad():
            logits = extractor(torch.from_numpy(f)[None], torch.from_numpy(b)[None], torch.ones(1, len(f), dtype=torch.bool))
        out.append(STYLE_CLASSES[int(torch.as_tensor(logits).reshape(-1).argmax())])  # `other`: a six-way judge
    return out


def judge_scores(judged: Sequence[str], style_rows: Sequence[dict]) -> dict[str, Any]:
    """`judge_styles` (the extractor's class per segment), `judge_success` (share of segments it calls
    the demo's style) and `judge_agreement` (share where that verdict equals the geometric one)."""
    hit = [j == r["style"] for j, r in zip(judged, style_rows)]
    agree = [h == r["passed"] for h, r in zip(hit, style_rows)]
    return {"judge_styles": list(judged), "judge_success": float(np.mean(hit)) if hit else 0.0,
            "judge_agreement": float(np.mean(agree)) if agree else 0.0}
