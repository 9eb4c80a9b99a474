"""Camera-motion labels, shot features and the label-accuracy report (docs/interface.md §3).

The one implementation of these labels: the build (stage 4) and the closed-loop flight evaluator
both import it.

- `camera_motion_labels`: the 7-dim camera-motion label of one-shot imitation filming (thesis
  §4.4.2): angular velocity ω (3, rad/s, camera frame of the frame), unit linear-velocity direction
  (3, camera frame), subject on-screen height / image height (1). All scale-free, so SfM poses of an
  arbitrary scale give the same labels as metric ones.
- `shot_features`: the 5-dim raw shot (thesis Eq. 4.2): centred normalised screen position of the 2D
  skeleton centre and the camera position T_s in the subject-oriented frame (Eq. 4.1).
- `label_accuracy_report`: SfM labels against GT labels per clip and per style.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mimicam.datasets.geometry import STYLE_NAMES, camera_in_subject_frame, rotation_log

REST_EPS = 1e-3          # speed (pose units / s) below which the camera counts as at rest
HEAD, HIP = 0, 2
L_FOOT, R_FOOT = 11, 12

# thresholds of issue #4 for SfM labels against GT labels
OMEGA_TOL = 0.02         # rad/s, median angular-velocity error
OMEGA_REL_TOL = 0.05     # median ω error / median GT |ω| (issue #14: "0.02 rad/s or 5 % of |ω|"), reported
DIRECTION_TOL_DEG = 5.0  # degrees, median velocity-direction error
MIN_CLIPS_PER_STYLE = 5


def angular_velocity(R_c2w: np.ndarray, timestamps: np.ndarray) -> np.ndarray:
    """ω (T, 3) rad/s in the camera frame of each frame, from central differences of rotations.

    The relative rotation R_a^T R_b has the same axis in the frames of a and b, so the mean of the
    backward step (t-1 → t) and the forward step (t → t+1) is the central estimate in frame t. The
    first and last frames use their one step.
    """
    R = np.asarray(R_c2w, float)
    ts = np.asarray(timestamps, float)
    T = len(R)
    if T < 2:
        return np.zeros((T, 3))
    step = rotation_log(np.einsum("tji,tjk->tik", R[:-1], R[1:]))  # (T-1, 3) log(R_t^T R_{t+1})
    dt = np.diff(ts)
    if np.any(dt <= 0):
        raise ValueError("timestamps must be strictly increasing")
    rate = step / dt[:, None]  # (T-1, 3)
    w = np.empty((T, 3))
    w[0], w[-1] = rate[0], rate[-1]
    # weight by step duration so uneven sampling gives the central difference
    w[1:-1] = (rate[:-1] * dt[:-1, None] + rate[1:] * dt[1:, None]) / (dt[:-1] + dt[1:])[:, None]
    return w


def velocity_direction(R_c2w: np.ndarray, t_c2w: np.ndarray, timestamps: np.ndarray,
                       rest_eps: float = REST_EPS) -> tuple[np.ndarray, np.ndarray]:
    """Unit linear-velocity direction (T, 3) in the camera frame and the speed (T,) (units/s).

    Central differences of the camera centres (forward/backward at the ends). At rest
    (speed < rest_eps) the previous frame's direction is reused, or (0, 0, 1) (forward) at the start.
    """
    R = np.asarray(R_c2w, float)
    c = np.asarray(t_c2w, float)
    ts = np.asarray(timestamps, float)
    T = len(c)
    v = np.zeros((T, 3))
    if T >= 2:
        v[0] = (c[1] - c[0]) / (ts[1] - ts[0])
        v[-1] = (c[-1] - c[-2]) / (ts[-1] - ts[-2])
        if T > 2:
            v[1:-1] = (c[2:] - c[:-2]) / (ts[2:] - ts[:-2])[:, None]
    v_cam = np.einsum("tji,tj->ti", R, v)  # (T, 3) R^T v
    speed = np.linalg.norm(v_cam, axis=1)
    out = np.zeros((T, 3))
    prev = np.array([0.0, 0.0, 1.0])
    for i in range(T):
        if speed[i] >= rest_eps:
            prev = v_cam[i] / speed[i]
        out[i] = prev
    return out, speed


def camera_motion_labels(R_c2w: np.ndarray, t_c2w: np.ndarray, timestamps: np.ndarray,
                         subject_height_px: np.ndarray, image_height: float,
                         rest_eps: float = REST_EPS) -> np.ndarray:
    """The 7-dim camera-motion label (T, 7): ω (3), unit velocity direction (3), height / H (1)."""
    w = angular_velocity(R_c2w, timestamps)                                # (T, 3)
    d, _ = velocity_direction(R_c2w, t_c2w, timestamps, rest_eps)        # (T, 3)
    h = np.asarray(subject_height_px, float).reshape(-1, 1) / float(image_height)  # (T, 1)
    if len(h) != len(w):
        raise ValueError(f"subject_height_px has {len(h)} frames, poses have {len(w)}")
    return np.concatenate([w, d, h], axis=1)


def screen_position(keypoints2d: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Centred normalised screen position (T, 2) of the 2D skeleton centre (thesis Eq. 4.3)."""
    W, H = float(size[0]), float(size[1])
    centre = np.asarray(keypoints2d, float).mean(axis=-2)  # (T, 2)
    return np.stack([(centre[..., 0] - W / 2) / (W / 2), (centre[..., 1] - H / 2) / (H / 2)], -1)


def place_camera_frame_pose(keypoints2d: np.ndarray, keypoints3d_cam: np.ndarray, K: np.ndarray,
                            height_prior: float = 1.8) -> np.ndarray:
    """Put a root-relative camera-axes 3D pose (T, 13, 3) in the camera frame (metres), thesis §4.2.3.

    The pose is scaled so that head-to-feet is `height_prior`; the distance comes from the ratio of
    that 3D extent (projected onto the image plane axes) to its 2D extent times the focal length;
    the lateral position from the ray through the 2D skeleton centre.
    """
    kp2 = np.asarray(keypoints2d, float)
    P = np.asarray(keypoints3d_cam, float)
    feet3 = 0.5 * (P[:, L_FOOT] + P[:, R_FOOT])
    h3 = np.linalg.norm(P[:, HEAD] - feet3, axis=-1)  # (T,)
    P = P * (height_prior / np.maximum(h3, 1e-6))[:, None, None]
    ext3 = P[:, HEAD] - 0.5 * (P[:, L_FOOT] + P[:, R_FOOT])  # (T, 3)
    ext3_img = np.linalg.norm(ext3[:, :2], axis=-1)  # extent across the optical axis (m)
    ext2 = np.linalg.norm(kp2[:, HEAD] - 0.5 * (kp2[:, L_FOOT] + kp2[:, R_FOOT]), axis=-1)  # (T,) px
    f = 0.5 * (K[0, 0] + K[1, 1])
    depth = f * np.maximum(ext3_img, 0.2 * height_prior) / np.maximum(ext2, 1.0)  # (T,)
    c2 = kp2.mean(axis=1)  # (T, 2)
    ray = np.stack([(c2[:, 0] - K[0, 2]) / K[0, 0], (c2[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(c2))], -1)
    centre = ray * depth[:, None]  # (T, 3) skeleton centre in the camera frame
    return centre[:, None, :] + (P - P.mean(axis=1, keepdims=True))


def shot_features(keypoints2d: np.ndarray, keypoints3d: np.ndarray, keypoints3d_frame: str,
                  R_c2w: np.ndarray, t_c2w: np.ndarray, K: np.ndarray, size: tuple[int, int],
                  height_prior: float = 1.8, fps: float | None = None) -> np.ndarray:
    """The raw 5-dim shot (T, 5): (x̂_v, ŷ_v) and the camera position T_s in the subject frame, whose
    heading is smoothed over time when `fps` is given (`geometry.smoothed_subject_frame`; the builder
    gives it: docs/interface.md), else each frame's own.

    `keypoints3d_frame` "world": GT world keypoints, T_s = camera_in_subject_frame(kp3, t_c2w) directly.
    "camera": a root-relative pose in camera axes (mediapipe); it is placed in the camera frame with
    the height prior (`place_camera_frame_pose`) and rotated by R_c2w, which must have world z up
    (for real clips the SfM frame is gravity-aligned first, see `sfm.gravity_align`); the SfM
    translation is not needed.
    """
    screen = screen_position(keypoints2d, size)  # (T, 2)
    R = np.asarray(R_c2w, float)
    if str(keypoints3d_frame) == "world":
        Ts = camera_in_subject_frame(np.asarray(keypoints3d, float), np.asarray(t_c2w, float), fps)
    elif str(keypoints3d_frame) == "camera":
        Xc = place_camera_frame_pose(keypoints2d, keypoints3d, K, height_prior)  # (T, 13, 3)
        Xw = np.einsum("tij,tkj->tki", R, Xc)  # rotate into the gravity-aligned frame, camera at 0
        Ts = camera_in_subject_frame(Xw, np.zeros((len(Xw), 3)), fps)
    else:
        raise ValueError(f"keypoints3d_frame must be 'world' or 'camera', got {keypoints3d_frame!r}")
    return np.concatenate([screen, Ts], axis=1)


# -------------------------------------------------------------------------------- accuracy report

def label_errors(motion: np.ndarray, motion_gt: np.ndarray, mask: np.ndarray | None = None):
    """Per-frame |ω - ω_gt| (rad/s) and angle between velocity directions (deg) on valid frames."""
    m = np.asarray(motion, float)
    g = np.asarray(motion_gt, float)
    ok = np.all(np.isfinite(m), 1) & np.all(np.isfinite(g), 1)
    if mask is not None:
        ok &= np.asarray(mask, bool)
    w_err = np.linalg.norm(m[ok, :3] - g[ok, :3], axis=1)
    cos = np.clip(np.einsum("ti,ti->t", m[ok, 3:6], g[ok, 3:6]), -1.0, 1.0)
    return w_err, np.degrees(np.arccos(cos))


def relative_error(err: np.ndarray, ref_norm: np.ndarray) -> float:
    """Median error over median reference magnitude (NaN when the reference is ~0: a camera that does
    not turn has no relative ω error). Robust to the frames where |ω_gt| passes through zero."""
    ref = float(np.median(ref_norm)) if len(ref_norm) else 0.0
    return float(np.median(err)) / ref if ref > 1e-6 and len(err) else math.nan


def _why(row: dict[str, Any]) -> str:
    reasons = []
    if row.get("pose_source") == "rotation_only":
        reasons.append("rotation-only poses (SfM failed or no baseline): the camera's translation is "
                       "ignored, ω is biased by about its lateral speed over the scene depth")
    if row.get("registered_ratio", 1.0) < 0.9:
        reasons.append(f"SfM registered only {row['registered_ratio']:.0%} of the frames")
    if row.get("interpolated", 0) > 0:
        reasons.append(f"{row['interpolated']} interpolated frames")
    if row["omega_err"] > OMEGA_TOL and row.get("gt_omega_median", 0.0) > 0.5:
        reasons.append(f"fast rotation (GT median |ω| {row['gt_omega_median']:.2f} rad/s)")
    if row["dir_err_deg"] > DIRECTION_TOL_DEG and row.get("gt_speed_min", 1.0) < 0.3:
        reasons.append(f"camera nearly at rest in places (GT min speed {row['gt_speed_min']:.2f} m/s): "
                       "the direction is ill-conditioned")
    if row.get("reproj_error", 0.0) > 1.0:
        reasons.append(f"high reprojection error {row['reproj_error']:.2f} px")
    return "; ".join(reasons) or "no obvious cause (check texture and parallax of the clip)"


def label_accuracy_report(clips: list[dict[str, Any]]) -> dict[str, Any]:
    """SfM-derived labels against GT-derived labels.

    `clips`: dicts with clip_id, style (name; mixed clips "a+b"), camera_motion (T, 7),
    camera_motion_gt (T, 7), valid (T,) and optionally registered_ratio, interpolated, reproj_error,
    gt_speed (T,), pose_source ("sfm" default, "rotation_only", ...), direction_valid (T,) (frames
    whose direction label is measured; the rotation-only path has none). Returns {"clips": [...],
    "styles": {...}, "beyond": [...], "thresholds": {...}}: per clip the median ω error (rad/s), the
    same relative to the median GT |ω| (`relative_error`) and the median direction error (deg, over
    the direction-valid frames; NaN when there are none, and the clip is then judged on ω alone);
    per style the medians over all frames of its clips, the number of clips, and whether every
    threshold holds (a style without any measured direction does not pass).
    """
    rows, per_style = [], {}
    for c in clips:
        w_err, _ = label_errors(c["camera_motion"], c["camera_motion_gt"], c.get("valid"))
        if len(w_err) == 0:
            continue
        dmask = np.asarray(c["valid"] if c.get("valid") is not None else np.ones(len(c["camera_motion"])), bool)
        if c.get("direction_valid") is not None:
            dmask = dmask & np.asarray(c["direction_valid"], bool)
        _, d_err = label_errors(c["camera_motion"], c["camera_motion_gt"], dmask)
        m = np.asarray(c["camera_motion"], float)
        g = np.asarray(c["camera_motion_gt"], float)
        ok = np.all(np.isfinite(g), 1)
        fr = ok & np.all(np.isfinite(m), 1)  # the frames of w_err
        if c.get("valid") is not None:
            fr &= np.asarray(c["valid"], bool)
        g_norm = np.linalg.norm(g[fr, :3], axis=1)
        row = {
            "clip_id": c["clip_id"], "style": c["style"], "frames": len(w_err),
            "omega_err": float(np.median(w_err)),
            "dir_err_deg": float(np.median(d_err)) if len(d_err) else math.nan,
            "omega_err_p90": float(np.percentile(w_err, 90)),
            "dir_err_p90": float(np.percentile(d_err, 90)) if len(d_err) else math.nan,
            "gt_omega_median": float(np.median(np.linalg.norm(g[ok, :3], axis=1))),
            "omega_err_rel": relative_error(w_err, g_norm),
            "pose_source": str(c.get("pose_source", "sfm")), "direction_frames": len(d_err),
        }
        for k in ("registered_ratio", "interpolated", "reproj_error"):
            if k in c:
                row[k] = float(c[k])
        if "gt_speed" in c:
            sp = np.asarray(c["gt_speed"], float)
            row["gt_speed_min"] = float(np.nanmin(sp)) if np.isfinite(sp).any() else math.nan
        row["within"] = bool(row["omega_err"] <= OMEGA_TOL
                             and (not len(d_err) or row["dir_err_deg"] <= DIRECTION_TOL_DEG))
        rows.append(row)
        s = per_style.setdefault(c["style"], {"w": [], "d": [], "g": [], "clips": 0, "within": 0})
        s["w"].append(w_err)
        s["d"].append(d_err)
        s["g"].append(g_norm)
        s["clips"] += 1
        s["within"] += int(row["within"])
    styles = {}
    for name, s in per_style.items():
        w = np.concatenate(s["w"])
        d = np.concatenate(s["d"])
        styles[name] = {"clips": s["clips"], "clips_within": s["within"], "frames": len(w),
                        "omega_err": float(np.median(w)),
                        "dir_err_deg": float(np.median(d)) if len(d) else math.nan,
                        "omega_err_rel": relative_error(w, np.concatenate(s["g"]))}
        styles[name]["pass"] = bool(styles[name]["omega_err"] <= OMEGA_TOL
                                    and styles[name]["dir_err_deg"] <= DIRECTION_TOL_DEG
                                    and s["clips"] >= MIN_CLIPS_PER_STYLE)
    beyond = [{"clip_id": r["clip_id"], "style": r["style"], "omega_err": r["omega_err"],
               "omega_err_rel": r["omega_err_rel"], "dir_err_deg": r["dir_err_deg"],
               "pose_source": r["pose_source"], "why": _why(r)} for r in rows if not r["within"]]
    pose_sources: dict[str, int] = {}
    for r in rows:
        pose_sources[r["pose_source"]] = pose_sources.get(r["pose_source"], 0) + 1
    return {"clips": rows, "styles": styles, "beyond": beyond, "pose_sources": pose_sources,
            "thresholds": {"omega_err": OMEGA_TOL, "dir_err_deg": DIRECTION_TOL_DEG,
                           "min_clips_per_style": MIN_CLIPS_PER_STYLE, "omega_err_rel": OMEGA_REL_TOL}}


def _f(x: float, fmt: str) -> str:
    return "–" if x is None or not math.isfinite(x) else format(x, fmt)


def report_markdown(report: dict[str, Any]) -> str:
    """The label-accuracy report as a markdown table (per style, then clips beyond the thresholds)."""
    th = report["thresholds"]
    lines = ["# Camera-motion label accuracy (SfM vs GT)", "",
             (f"Thresholds: median ω error ≤ {th['omega_err']} rad/s, median direction error ≤ "
             f"{th['dir_err_deg']}°, ≥ {th['min_clips_per_style']} clips per style. Relative ω error: median "
             f"‖ω − ω_gt‖ / median ‖ω_gt‖ (reported; {th.get('omega_err_rel', OMEGA_REL_TOL):.0%} is the "
             "issue #14 target)."), ""]
    if report.get("pose_sources"):
        lines += ["Pose paths: " + ", ".join(f"{k} {v}" for k, v in sorted(report["pose_sources"].items()))
                  + " (rotation_only: no direction label, directions over the other clips)", ""]
    lines += ["| style | clips | within | frames | median ω err (rad/s) | median dir err (°) | pass "
              "| median ω err rel |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    order = [s for s in STYLE_NAMES if s in report["styles"]] + sorted(
        s for s in report["styles"] if s not in STYLE_NAMES)
    for name in order:
        s = report["styles"][name]
        lines.append(f"| {name} | {s['clips']} | {s['clips_within']} | {s['frames']} | {s['omega_err']:.4f} | "
                     f"{_f(s['dir_err_deg'], '.2f')} | {'yes' if s['pass'] else 'no'} | "
                     f"{_f(s.get('omega_err_rel', math.nan), '.1%')} |")
    lines += ["", "| clip | style | frames | ω err | dir err (°) | ω err rel | pose |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in report["clips"]:
        lines.append(f"| {r['clip_id']} | {r['style']} | {r['frames']} | {r['omega_err']:.4f} | "
                     f"{_f(r['dir_err_deg'], '.2f')} | {_f(r.get('omega_err_rel', math.nan), '.1%')} | "
                     f"{r.get('pose_source', 'sfm')} |")
    if report["beyond"]:
        lines += ["", "Clips beyond the thresholds:", ""]
        lines += [f"- {b['clip_id']} ({b['style']}, {b.get('pose_source', 'sfm')}): ω {b['omega_err']:.4f} rad/s "
                  f"({_f(b.get('omega_err_rel', math.nan), '.1%')}), direction {_f(b['dir_err_deg'], '.2f')}°: "
                  f"{b['why']}" for b in report["beyond"]]
    return "\n".join(lines) + "\n"
