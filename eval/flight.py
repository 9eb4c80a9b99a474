"""Closed-loop simulated field test (issue #7; thesis §4.4.3, Figs. 4.18-4.21): `mimicam-eval task=flight`.

For every demo (one synthetic clip per style, plus mixed-style clips) a NEW scene is made (another
seed: other world, subject, clothes and motion). A simulated drone (eval/flight_sim.py) starts where
the style's scripted camera would start in that scene and films it at the render rate (12 Hz); every
`render_fps / dataset_fps` frames (4 Hz) the rendered frame goes through the GT perception and the
builder's motion features, and a policy decides the next min-snap segment and gimbal rates:

- `proposed` / `duan`: the exported TorchScript style extractor + motion predictor (loaded with
  torch.jit.load by the onboard `OneShotPolicy`), given the demo's fg/bg snippets once;
- `follow`: active-track baseline (subject centred, fixed distance and height);
- `best-view`: the thesis' chapter-3 skeleton-PCA viewpoint heuristic;
- `expert`: the scripted style trajectory of the new scene replayed (how close the right style
  gets; not a policy, a yardstick).

Scoring against the demo at the same relative progress (flown frame i of N ↔ demo frame round(i/(N-1)
(M-1))): on-screen position error of the skeleton centre (px; a centre behind the camera or off the
frame counts as lost and scores the half diagonal), on-screen size error (|Δ box height| / H),
upper-body orientation error (deg), background motion end-point errors (DIS flow cells, KLT bg_motion
px), minimum camera-subject distance, safety-sphere (2 m) violations (frames inside), RMS jerk of the
flown path (m/s³, third differences at the render rate), hover fraction and decision time.

Outputs under `<run>/flight/`: metrics.json, table.md, `<demo>.mp4` (demo | each policy), plots.
The 3D paths of subject, demo camera (aligned to the new subject's start) and flown cameras go to the
run's rerun recording.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from mimicam.datasets.geometry import STYLE_NAMES, intrinsics, project, skeleton_centre
from mimicam.datasets.labels import camera_motion_labels
from mimicam.datasets.pipeline import json_default
from mimicam.datasets.synthetic.errors import TrajectoryError
from mimicam.datasets.synthetic.motion import SubjectMotion, procedural_motion
from mimicam.datasets.synthetic.render import random_look, render_frame
from mimicam.datasets.synthetic.styles import CameraTrajectory, Limits, make_trajectory, subject_ref
from mimicam.datasets.synthetic.world import make_world
from mimicam.eval.flight_sim import (
    BestViewBaseline,
    FeatureTracker,
    FlightError,
    FlightRecord,
    FollowBaseline,
    FrameGimbal,
    GtPerception,
    SimDrone,
)
from mimicam.export.runtime.camera_motion import yaw_pitch
from mimicam.export.runtime.policy import Command, Observation, OneShotPolicy

MOVING = ("follow", "super-dolly")
LEARNED = ("proposed", "duan")
BASELINES = ("follow", "best-view")
ALL_POLICIES = LEARNED + BASELINES + ("expert",)
SAFETY_RADIUS = 2.0
METRIC_KEYS = ("position_error_px", "size_error", "orientation_error_deg", "flow_epe", "bg_epe_px",
               "lost_fraction", "centre_offset_px", "min_distance_m", "safety_violations", "jerk_rms", "hover_fraction", "step_ms")
# what the report's generic flight section lists first (metrics.json "summary": policy -> these)
SUMMARY_KEYS = METRIC_KEYS[:-1]


# ------------------------------------------------------------------------------------------ scenes
@dataclass
class Scene:
    """A world, a subject moving on its own, and the style's scripted camera in it."""

    name: str
    styles: list[str]
    seed: int
    world: Any
    motion: SubjectMotion
    look: Any
    K: np.ndarray
    size: tuple[int, int]
    fps: float
    expert: CameraTrajectory

    @property
    def n_frames(self) -> int:
        return len(self.motion.times)


def make_scene(styles: Sequence[str], seed: int, seconds: float, width: int, height: int, fps: float = 12.0,
               hfov_deg: float = 70.0, avoid_motion: str | None = None, speed_max: float | None = None,
               name: str = "") -> Scene:
    """A random scene for `styles` (a moving subject for follow / super-dolly); `avoid_motion` (a
    procedural kind) is not used, so the flight's subject moves differently from the demo's;
    `speed_max` (m/s) caps the subject's speed (the onboard planner flies at most 1.5 m/s)."""
    for s in styles:
        if s not in STYLE_NAMES:
            raise FlightError(f"unknown style {s!r}; known: {', '.join(STYLE_NAMES)}")
    rng = np.random.default_rng([int(seed), 7])
    T = max(round(seconds * fps) + 1, 8)
    times = np.arange(T) / fps
    height_m = float(rng.uniform(1.6, 1.9))
    look = random_look(rng, height_m)
    pool = ["walk", "run"] if any(s in MOVING for s in styles) else ["walk", "stand_turn", "gesture", "jump"]
    pool = [k for k in pool if k != avoid_motion] or pool
    limits = Limits()
    err = None
    for _ in range(8):
        kind = str(rng.choice(pool))
        speed = None if speed_max is None or kind not in ("walk", "run") else float(rng.uniform(0.5, 1.0) * speed_max)
        motion = procedural_motion(rng, times, height_m, kind, speed=speed)
        try:
            traj = make_trajectory(rng, subject_ref(motion), list(styles), limits, 1.5, tries=6)
            break
        except TrajectoryError as e:
            err = e
    else:
        raise FlightError(f"scene {name or styles} seed {seed}: no camera trajectory ({err})")
    extent = float(np.ptp(motion.root[:, :2], axis=0).max())
    world = make_world(rng, keep_out=[(motion.root[:, :2], 1.0), (traj.positions[:, :2], 1.8)],
                       area=max(40.0, extent + 25.0), centre=motion.root[:, :2].mean(0))
    K = intrinsics(width, height, hfov_deg)
    return Scene(name or "+".join(styles), list(styles), int(seed), world, motion, look, K, (int(width), int(height)),
                 float(fps), traj)


# ------------------------------------------------------------------------------------------ flying
def _window(hist: deque, n: int = 8) -> np.ndarray:
    """Latest n entries stacked (n, ...), the first repeated in front while fewer exist (edge padding)."""
    items = list(hist)
    return np.stack([items[0]] * (n - len(items)) + items)


class LearnedPolicy:
    """OneShotPolicy with the demo's style feature; for mixed demos the feature of the demo segment
    at the same relative progress (segments from `segments` = [(start, end)] in demo sampled frames)."""

    def __init__(self, policy: OneShotPolicy, fg: np.ndarray, bg: np.ndarray,
                 segments: list[tuple[int, int]] | None = None):
        self.policy = policy
        self.fg, self.bg = fg, bg  # (D, 6), (D, 128) demo features per sampled frame
        D = len(fg)
        self.segments = segments or [(0, D)]
        self.features = [policy.set_demo(*demo_snippets(fg[a:b], bg[a:b])) for a, b in self.segments]
        self._current = -1
        self.status = {"segments": len(self.segments)}

    def set_progress(self, u: float) -> None:
        D = len(self.fg)
        i = min(int(u * D), D - 1)
        k = next((j for j, (a, b) in enumerate(self.segments) if a <= i < b), len(self.segments) - 1)
        if k != self._current:
            import torch

            self.policy.style = torch.as_tensor(self.features[k], dtype=torch.float32)[None]
            self._current = k

    def step(self, obs: Observation, extras: dict | None = None) -> Command:
        return self.policy.step(obs)


def demo_snippets(fg: np.ndarray, bg: np.ndarray, length: int = 8, stride: int = 4):
    """Snippets (S, 8, 6), (S, 8, 128) of per-frame features; a part shorter than 8 frames is edge-padded."""
    D = len(fg)
    if D < length:
        pad = length - D
        fg = np.concatenate([fg, np.repeat(fg[-1:], pad, 0)])
        bg = np.concatenate([bg, np.repeat(bg[-1:], pad, 0)])
        D = length
    starts = range(0, D - length + 1, stride)
    return (np.stack([fg[s:s + length] for s in starts]).astype(np.float32),
            np.stack([bg[s:s + length] for s in starts]).astype(np.float32))


def fly(scene: Scene, policy=None, stride: int = 3, perception: dict | None = None, keep_frames: bool = True,
        progress: bool = False, desc: str = "") -> FlightRecord:
    """Fly `policy` in `scene` (None: replay the scripted expert trajectory) and record the flight."""
    W, H = scene.size
    N = scene.n_frames
    dt_frame = 1.0 / scene.fps
    dt_dec = stride * dt_frame
    per = GtPerception(W, H, seed=scene.seed, **(perception or {}))
    feats = FeatureTracker(W, H)
    rec = FlightRecord()
    kp3 = scene.motion.keypoints3d  # (N, 13, 3)
    R0 = scene.expert.R_c2w[0]
    drone = SimDrone(scene.expert.positions[0], *yaw_pitch(R0))
    gimbal = FrameGimbal(scene.K)
    fg_hist: deque = deque(maxlen=8)
    bg_hist: deque = deque(maxlen=8)
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    cmd: Command | None = None
    t_traj = 0.0
    for k in tqdm(range(N), desc=desc or f"flight {scene.name}", disable=not progress, leave=False):
        if policy is None:
            p, R = scene.expert.positions[k].copy(), scene.expert.R_c2w[k].copy()
        else:
            p, R = drone.p.copy(), drone.R_c2w
        img, gt = render_frame(scene.world, scene.motion.body[k], scene.K, R, p, scene.look, (W, H))
        c = skeleton_centre(kp3[k])  # (3,)
        uv, depth = project(c[None], scene.K, R, p)
        rec.screen_xy.append(uv[0] if depth[0] > 1e-3 else np.full(2, np.nan))
        rec.box_h.append(float(gt.bbox_xywh[3]))
        rec.orientation.append(float(per_orientation(kp3[k], R)))
        rec.positions.append(p)
        rec.R_c2w.append(R)
        rec.subject_centre.append(c)
        if keep_frames:
            rec.frames.append(img)
        if k % stride == 0:
            o = per(gt.keypoints2d, gt.visible, gt.bbox_xywh, kp3[k], R)
            f = feats(img, o["bbox_xywh"], float(o["orientation"]))
            rec.flow.append(f["flow"])
            rec.bg_motion.append(f["bg_motion"])
            rec.sampled.append(k)
            fg_hist.append(f["fg"])
            bg_hist.append(f["bg_motion"].reshape(128))
            rec.fg.append(f["fg"])
            poses.append((p, R))
            if policy is not None:
                motion = None
                if len(poses) >= 2:  # the camera motion actually flown over the last interval
                    Rs = np.stack([q[1] for q in poses[-2:]])
                    ts = np.stack([q[0] for q in poses[-2:]])
                    h_px = np.full(2, float(o["bbox_xywh"][3]))
                    motion = camera_motion_labels(Rs, ts, np.array([0.0, dt_dec]), h_px, H)[-1]
                obs = Observation(_window(fg_hist), _window(bg_hist), p, R,
                                  bbox_xywh=o["bbox_xywh"] if o["detected"] else None,
                                  velocity=drone.v.copy(), motion=motion)
                if hasattr(policy, "set_progress"):
                    policy.set_progress(k / max(N - 1, 1))
                cmd = policy.step(obs, {"keypoints3d": o["keypoints3d"] if (o["detected"] or o["filled"]) else None})
                rec.status.append(cmd.status)
                rec.step_ms.append(float(cmd.timings_ms.get("total", np.nan)))
                t_traj = 0.0
                drone.yaw_offset = 0.0
                gimbal.new_segment(cmd, drone.pitch, dt_dec)
        if policy is not None and k < N - 1:
            x, y, w, h = gt.bbox_xywh  # the subject's box in this frame (the gimbal runs at the frame rate)
            uv = np.array([x + w / 2, y + h / 2]) if w > 0 and h > 0 else np.full(2, np.nan)
            g = gimbal.step(uv, cmd.trajectory, t_traj + dt_frame, drone.pitch, dt_frame)
            drone.advance(cmd.trajectory, t_traj, dt_frame, g)
            t_traj += dt_frame
    return rec


def per_orientation(keypoints3d: np.ndarray, R_c2w: np.ndarray) -> float:
    from mimicam.datasets.geometry import upper_body_orientation

    return float(upper_body_orientation(keypoints3d, R_c2w))


# ----------------------------------------------------------------------------------------- scoring
def _align(n_flown: int, n_demo: int) -> np.ndarray:
    """Demo index (n_flown,) at the same relative progress as each flown frame."""
    u = np.linspace(0.0, 1.0, n_flown) if n_flown > 1 else np.zeros(1)
    return np.rint(u * (n_demo - 1)).astype(int)


def screen_errors(flown: FlightRecord, demo: FlightRecord, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Per flown frame: position error px, size error, orientation error deg, lost flag (time-normalised)."""
    W, H = size
    half_diag = 0.5 * float(np.hypot(W, H))
    fx, dx = np.asarray(flown.screen_xy, float), np.asarray(demo.screen_xy, float)  # (N, 2), (M, 2)
    j = _align(len(fx), len(dx))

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


def motion_errors(flown: FlightRecord, demo: FlightRecord, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Per sampled frame after the first: DIS flow EPE (cells / interval), KLT bg_motion EPE (px / interval)."""
    W, H = size
    ff, df = np.asarray(flown.flow)[1:], np.asarray(demo.flow)[1:]  # (D-1, 2, 20, 40)
    fb, db = np.asarray(flown.bg_motion)[1:], np.asarray(demo.bg_motion)[1:]  # (D-1, 2, 8, 8)
    if len(ff) == 0 or len(df) == 0:
        return {"flow_epe": np.zeros(0), "bg_epe_px": np.zeros(0)}
    j = _align(len(ff), len(df))
    flow = np.linalg.norm(ff - df[j], axis=1).mean((1, 2))
    scale = np.array([W, H], float)[None, :, None, None]
    bg = np.linalg.norm((fb - db[j]) * scale, axis=1).mean((1, 2))
    return {"flow_epe": flow, "bg_epe_px": bg}


def path_metrics(rec: FlightRecord, fps: float, radius: float = SAFETY_RADIUS) -> dict[str, float]:
    """Minimum distance to the subject, frames inside the safety sphere, RMS jerk of the flown path."""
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


def score(flown: FlightRecord, demo: FlightRecord, size: tuple[int, int], fps: float) -> dict[str, Any]:
    """All metrics of one flight against its demo (means over time, plus the series for plots)."""
    s = screen_errors(flown, demo, size)
    m = motion_errors(flown, demo, size)
    out: dict[str, Any] = {k: float(np.mean(v)) if len(v) else 0.0 for k, v in s.items() if k != "lost"}
    out["lost_fraction"] = float(np.mean(s["lost"]))
    out |= {k: float(np.mean(v)) if len(v) else 0.0 for k, v in m.items()}
    out |= path_metrics(flown, fps)
    kinds = [x if not x.startswith("hover") else ":".join(x.split(":")[:2]) for x in flown.status]
    out["statuses"] = {k: kinds.count(k) for k in sorted(set(kinds))}
    out["series"] = {"position_error_px": s["position_error_px"].round(2).tolist(),
                     "flow_epe": m["flow_epe"].round(4).tolist()}
    return out


def open_loop_errors(learned: LearnedPolicy, expert: FlightRecord, fps: float, height: int,
                     stride: int = 3) -> dict[str, float]:
    """One-step (ω, v, s) errors of the learned predictor along the scripted expert's flight of the same
    scene, i.e. without feedback (what thesis Table 4.8 measures), to set beside the closed-loop numbers:
    window -7..0 of fg / bg, the expert's labels at -1 and 0 in, its label at +1 as the target."""
    from mimicam.eval.metrics import camera_motion_errors

    D = len(expert.sampled)
    if D < 9:
        return {}
    R = np.stack([expert.R_c2w[k] for k in expert.sampled])  # (D, 3, 3)
    t = np.stack([expert.positions[k] for k in expert.sampled])  # (D, 3)
    fg = np.asarray(expert.fg, np.float32)  # (D, 6)
    bg = np.asarray(expert.bg_motion, np.float32).reshape(D, 128)
    labels = camera_motion_labels(R, t, np.arange(D) * stride / fps, fg[:, 3] * height, height)  # (D, 7)
    pred, true = [], []
    for i in range(7, D - 1):
        learned.set_progress(i / (D - 1))
        pred.append(learned.policy.predict_motion(fg[i - 7:i + 1], bg[i - 7:i + 1], labels[i], labels[i - 1]))
        true.append(labels[i + 1])
    e = camera_motion_errors(np.asarray(pred), np.asarray(true))
    return {f"open_loop_{k}": float(np.mean(v)) for k, v in e.items()}


# ----------------------------------------------------------------------------------------- outputs
def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = img.copy()
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_side_by_side(path: Path, demo: FlightRecord, flights: dict[str, FlightRecord], fps: float) -> Path:
    """mp4v video: demo | each flown policy, at the flight's frames (demo time-normalised)."""
    names = list(flights)
    N = min(len(f.frames) for f in flights.values())
    j = _align(N, len(demo.frames))
    H, W = demo.frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (W * (1 + len(names)), H))
    if not vw.isOpened():
        raise FlightError(f"{path}: OpenCV cannot open an mp4v video writer")
    for i in range(N):
        row = [_label(demo.frames[j[i]], "demo")] + [_label(flights[n].frames[i], n) for n in names]
        vw.write(np.concatenate(row, axis=1))
    vw.release()
    return path


def _aligned_demo_path(demo: Scene, scene: Scene) -> np.ndarray:
    """Demo camera path moved onto the new subject: same offset from the subject's start, rotated by
    the difference of the subjects' initial headings. (M, 3)"""
    rd, rs = subject_ref(demo.motion), subject_ref(scene.motion)
    a = rs.heading[0] - rd.heading[0]
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    return (demo.expert.positions - rd.smooth[0]) @ Rz.T + rs.smooth[0]


def table_markdown(results: dict[str, dict[str, dict[str, Any]]], policies: Sequence[str],
                   summary: dict[str, dict[str, float]] | None = None) -> str:
    """Markdown: the mean over demos per policy (when `summary` is given), then one row per (demo, policy)."""
    cols = [("pos px", "position_error_px", 1), ("size", "size_error", 3), ("orient °", "orientation_error_deg", 1),
            ("flow EPE", "flow_epe", 3), ("bg EPE px", "bg_epe_px", 2), ("lost", "lost_fraction", 2), ("centre px", "centre_offset_px", 1),
            ("min dist m", "min_distance_m", 2), ("in 2 m", "safety_violations", 0), ("jerk rms", "jerk_rms", 1),
            ("hover", "hover_fraction", 2), ("ms/step", "step_ms", 2)]
    lines = []
    if summary:
        lines += [f"Mean over the {len(results)} demos (min distance: the worst demo; in 2 m: frames, all demos):", "",
                  "| policy | " + " | ".join(c[0] for c in cols[:-1]) + " |",
                  "| --- | " + " | ".join("---" for _ in cols[:-1]) + " |"]
        lines += [f"| {p} | " + " | ".join(f"{summary[p][k]:.{d}f}" for _, k, d in cols[:-1]) + " |"
                  for p in policies if p in summary]
        ol = [p for p in policies if p in summary and "open_loop_omega" in summary[p]]
        if ol:
            lines += ["", "Learned predictors without feedback, one step along the expert's flight of the same "
                      "scenes (mean over demos): " + "; ".join(
                          f"{p}: ω {summary[p]['open_loop_omega']:.3f} rad/s, direction "
                          f"{summary[p]['open_loop_direction']:.3f} rad, scale {summary[p]['open_loop_scale']:.3f}"
                          for p in ol)]
        lines += ["", "Per demo (each flown in a new scene):", ""]
    lines += ["| demo | policy | " + " | ".join(c[0] for c in cols) + " |",
              "| --- | --- | " + " | ".join("---" for _ in cols) + " |"]
    for demo, per in results.items():
        for pol in policies:
            r = per.get(pol)
            if r is None:
                continue
            if "skipped" in r:
                lines.append(f"| {demo} | {pol} | " + " | ".join("—" for _ in cols) + " |")
                continue
            lines.append(f"| {demo} | {pol} | " + " | ".join(f"{r[k]:.{d}f}" for _, k, d in cols) + " |")
    return "\n".join(lines)


def _plots(out_dir: Path, results: dict, policies: Sequence[str], log=None) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mimicam.eval.plots import grouped_bars

    plots = {}
    for key, ylabel in (("position_error_px", "on-screen position error (px)"), ("flow_epe", "flow EPE (cells)")):
        vals = {p: {d: (per[p][key], 0.0) for d, per in results.items() if p in per and "skipped" not in per[p]}
                for p in policies}
        vals = {p: v for p, v in vals.items() if v}
        if not vals:
            continue
        fig = grouped_bars(vals, ylabel, f"closed-loop flight vs demo: {key}")
        path = out_dir / f"{key}_bars.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        if log is not None:
            log.log_plot(f"flight/{key}_bars", fig, save_png=False)
        plt.close(fig)
        plots[f"{key}_bars"] = str(path.relative_to(out_dir.parent))
    # position error over progress (thesis Fig. 4.21 top), one panel per demo
    demos = list(results)
    fig, axes = plt.subplots(1, len(demos), figsize=(3.2 * len(demos), 2.8), squeeze=False)
    for ax, d in zip(axes[0], demos):
        for p in policies:
            r = results[d].get(p)
            if r is None or "skipped" in r:
                continue
            ys = np.asarray(r["series"]["position_error_px"])
            ax.plot(np.linspace(0, 1, len(ys)), ys, label=p, lw=1)
        ax.set_title(d, fontsize=8)
        ax.set_xlabel("progress", fontsize=7)
    axes[0][0].set_ylabel("position error (px)", fontsize=7)
    axes[0][-1].legend(fontsize=6)
    fig.tight_layout()
    path = out_dir / "position_error_over_time.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    plots["position_error_over_time"] = str(path.relative_to(out_dir.parent))
    return plots


# ---------------------------------------------------------------------------------------- models
def export_if_needed(path: str | None, out_dir: Path, name: str) -> str | None:
    """An exported `.pt` as is; a checkpoint (or training root: its `best`, else `last`) exported with the
    parity check into out_dir."""
    if path is None:
        return None
    p = Path(path)
    if p.suffix == ".pt":
        if not p.is_file():
            raise FlightError(f"exported model {p} not found")
        return str(p)
    from mimicam.export.main import export_checkpoint
    from mimicam.export.torchscript import TorchScriptExporter

    which = "best" if (p / "best").is_file() else "last"  # a training root: its best-validation checkpoint
    return str(export_checkpoint(p, TorchScriptExporter(), out=out_dir, name=name, which=which))


def resolve_models(style_ckpt, motion_ckpt, duan_ckpt, *, ckpt_root, run_dir: Path, dataset: dict | None, size,
                   train_missing: bool, export_dir: Path) -> dict[str, tuple[str, str] | str]:
    """{"proposed": (style.pt, motion.pt) | reason skipped, "duan": ...}: given paths first, then
    checkpoints found under ckpt_root / the run folder, trained when `train_missing`."""
    from mimicam.eval.motion import motion_checkpoint
    from mimicam.eval.runs import EvalError
    from mimicam.eval.style import style_checkpoints

    if style_ckpt is None:
        try:
            style_ckpt = style_checkpoints(["fg_bg_att"], [0], ckpt_root=ckpt_root, run_dir=run_dir,
                                           dataset=dataset or {}, size=size,
                                           train_missing=train_missing and bool(dataset))["fg_bg_att"][0]
        except (EvalError, KeyError) as e:
            return {m: f"no style extractor ({e})" for m in LEARNED}
    out: dict[str, Any] = {}
    style_pt = None
    for method, given in (("proposed", motion_ckpt), ("duan", duan_ckpt)):
        if given is None and Path(str(style_ckpt)).suffix != ".pt":
            try:
                given = motion_checkpoint(method, 0, str(style_ckpt), ckpt_root=ckpt_root, run_dir=run_dir,
                                          dataset=dataset or {}, size=size,
                                          train_missing=train_missing and bool(dataset))
            except (EvalError, KeyError) as e:
                out[method] = f"no {method} motion predictor ({e})"
                continue
        if given is None:
            out[method] = f"no {method} motion predictor given"
            continue
        style_pt = style_pt or export_if_needed(str(style_ckpt), export_dir, "style_extractor")
        out[method] = (style_pt, export_if_needed(str(given), export_dir, f"motion_{method}"))
    out["_style_ckpt"] = str(style_ckpt)
    return out


# ------------------------------------------------------------------------------------------- task
def make_policy(name: str, scene: Scene, demo_rec: FlightRecord, models: dict, dt: float, demo_segments,
                follow: dict, best_view: dict):
    if name == "expert":
        return None
    if name == "follow":
        return FollowBaseline(scene.K, scene.size, dt, scene.motion.height, **follow)
    if name == "best-view":
        return BestViewBaseline(scene.K, scene.size, dt, scene.motion.height, **best_view)
    style_pt, motion_pt = models[name]
    pol = OneShotPolicy(style_pt, motion_pt, scene.K, scene.size, dt=dt, subject_height=scene.motion.height)
    fg = np.asarray(demo_rec.fg, np.float32)  # (D, 6)
    bg = np.asarray(demo_rec.bg_motion, np.float32).reshape(len(fg), 128)
    return LearnedPolicy(pol, fg, bg, demo_segments)


def demo_segments_gt(scene: Scene, stride: int) -> list[tuple[int, int]]:
    """GT style segments of a demo in sampled frames [(start, end)]."""
    n = (scene.n_frames + stride - 1) // stride
    segs = []
    for s in scene.expert.segments:
        a, b = (s["start"] + stride - 1) // stride, min((s["end"] + stride - 1) // stride, n)
        if b > a:
            segs.append((a, b))
    return segs or [(0, n)]


def segment_demo(style_ckpt: str, demo_rec: FlightRecord, styles: Sequence[str]) -> dict[str, Any]:
    """Segments of a mixed demo from the style extractor checkpoint (eval/style.py `segment_clip`):
    {"segments": [(start, end)] in sampled frames, "labels": [style names]}."""
    from mimicam.datasets.windows import Episode
    from mimicam.eval.style import segment_clip
    from mimicam.train import checkpoint as ck

    model = ck.load_model(style_ckpt)
    fg = np.asarray(demo_rec.fg, np.float32)
    data = {"observation.fg": fg, "observation.bg_motion": np.asarray(demo_rec.bg_motion, np.float32),
            "style": np.full(len(fg), -1, np.int64)}
    seg = segment_clip(model, Episode(0, "demo", "test", list(styles), data))
    return {"segments": [(int(a), int(b)) for a, b, _ in seg["segments"]],
            "labels": [STYLE_NAMES[int(c)] for _, _, c in seg["segments"]]}


def run(*, run_dir: str | Path, log=None, dataset: dict | None = None, size=None, ckpt_root: str | None = None,
        styles: Sequence[str] = STYLE_NAMES, mixed: Sequence[Sequence[str]] = (("follow", "orbiting"),),
        policies: Sequence[str] = ALL_POLICIES, style_ckpt: str | None = None, motion_ckpt: str | None = None,
        duan_ckpt: str | None = None, train_missing: bool = False, seconds: float = 12.0, mixed_seconds: float = 4.0,
        width: int = 640, height: int = 480, fps: float = 12.0, dataset_fps: float = 4.0, seed: int = 0,
        perception: dict | None = None, follow: dict | None = None, best_view: dict | None = None,
        subject_speed_max: float | None = 1.4, video: bool = True, progress: bool = True) -> dict[str, Any]:
    """Task `flight`: fly every demo with every policy; writes `<run>/flight/` and returns the metrics."""
    run_dir = Path(run_dir)
    out_dir = run_dir / "flight"
    out_dir.mkdir(parents=True, exist_ok=True)
    stride = round(fps / dataset_fps)
    if stride < 1 or abs(stride * dataset_fps - fps) > 1e-6:
        raise FlightError(f"render fps {fps} must be a multiple of the dataset fps {dataset_fps}")
    dt = stride / fps
    unknown = [p for p in policies if p not in ALL_POLICIES]
    if unknown:
        raise FlightError(f"unknown policies {unknown}; known: {', '.join(ALL_POLICIES)}")
    models = {}
    if any(p in LEARNED for p in policies):
        models = resolve_models(style_ckpt, motion_ckpt, duan_ckpt, ckpt_root=ckpt_root, run_dir=run_dir,
                                dataset=dataset, size=size, train_missing=train_missing, export_dir=out_dir / "export")
    demos = [[s] for s in styles] + [list(m) for m in mixed]
    results: dict[str, dict[str, Any]] = {}
    for i, demo_styles in enumerate(tqdm(demos, desc="flight demos", disable=not progress)):
        name = "+".join(demo_styles)
        secs = seconds if len(demo_styles) == 1 else max(seconds, mixed_seconds)
        demo_scene = make_scene(demo_styles, seed * 1000 + 2 * i, secs, width, height, fps, name=f"demo {name}")
        scene = make_scene(demo_styles, seed * 1000 + 2 * i + 1, secs, width, height, fps,
                           avoid_motion=demo_scene.motion.kind.split("/")[0], speed_max=subject_speed_max, name=name)
        demo_rec = fly(demo_scene, None, stride, perception)
        segs, seg_source = demo_segments_gt(demo_scene, stride), "single style"
        if len(demo_styles) > 1:
            seg_source = "gt"
            eager = models.get("_style_ckpt")
            if eager and Path(eager).suffix != ".pt":  # the eval's segmentation needs the eager extractor
                found = segment_demo(eager, demo_rec, demo_styles)
                segs, seg_source = found["segments"], f"eval.style.segment_clip: {'+'.join(found['labels'])}"
        per: dict[str, Any] = {"_scene": {"demo_motion": demo_scene.motion.kind, "flight_motion": scene.motion.kind,
                                          "demo_seed": demo_scene.seed, "flight_seed": scene.seed,
                                          "segments": seg_source,
                                          "n_frames": scene.n_frames,
                                          "flight_subject_speed": float(subject_ref(scene.motion).speed.mean())}}
        flights = {}
        for pol_name in policies:
            if pol_name in LEARNED and not isinstance(models.get(pol_name), tuple):
                per[pol_name] = {"skipped": str(models.get(pol_name, "not requested"))}
                continue
            pol = make_policy(pol_name, scene, demo_rec, models, dt, segs, follow or {}, best_view or {})
            rec = fly(scene, pol, stride, perception, keep_frames=video, desc=f"{name} {pol_name}")
            flights[pol_name] = rec
            per[pol_name] = score(rec, demo_rec, scene.size, fps)
        if "expert" in flights:  # the learned predictors without feedback, on the expert's flight
            for pol_name in (p for p in LEARNED if p in flights):
                pol = make_policy(pol_name, scene, demo_rec, models, dt, segs, {}, {})
                per[pol_name] |= open_loop_errors(pol, flights["expert"], fps, height, stride)
        results[name] = per
        if video and flights:
            write_side_by_side(out_dir / f"{name}.mp4", demo_rec, flights, fps)
        if log is not None:
            log.log_trajectory(f"flight/{name}/subject", np.asarray(scene.motion.centre()), color=(255, 200, 0))
            log.log_trajectory(f"flight/{name}/demo_camera", _aligned_demo_path(demo_scene, scene), color=(0, 120, 255))
            for pol_name, rec in flights.items():
                log.log_trajectory(f"flight/{name}/{pol_name}_camera", np.asarray(rec.positions),
                                   color=(0, 200, 0) if pol_name in LEARNED else (200, 0, 200))
    scored = {d: {p: r for p, r in per.items() if not p.startswith("_")} for d, per in results.items()}
    summary = {}
    for p in policies:
        rows = [per[p] for per in scored.values() if p in per and "skipped" not in per[p]]
        if rows:
            summary[p] = {k: float(np.mean([r[k] for r in rows])) for k in SUMMARY_KEYS}
            summary[p]["min_distance_m"] = float(min(r["min_distance_m"] for r in rows))  # worst demo
            summary[p]["safety_violations"] = int(sum(r["safety_violations"] for r in rows))  # all demos
            for k in ("open_loop_omega", "open_loop_direction", "open_loop_scale"):
                if all(k in r for r in rows):
                    summary[p][k] = float(np.mean([r[k] for r in rows]))
    plots = _plots(out_dir, scored, policies, log)
    table = table_markdown(scored, policies, summary)
    (out_dir / "table.md").write_text(table + "\n")
    metrics = {"summary": summary, "demos": results, "plots": plots,
               "config": {"seconds": seconds, "size": [width, height], "fps": fps, "dataset_fps": dataset_fps,
                          "policies": list(policies),
                          "models": {k: v if isinstance(v, str) else list(v) for k, v in models.items()}},
               "table_md": table}  # eval/report.py puts this markdown in the report (also flight/table.md)
    tmp = out_dir / "metrics.json.tmp"
    tmp.write_text(json.dumps(metrics, indent=1, default=json_default))
    tmp.replace(out_dir / "metrics.json")
    return metrics


# ------------------------------------------------------------------- a small training set from the sim
def clip_features(scene: Scene, stride: int = 3, perception: dict | None = None) -> dict[str, np.ndarray]:
    """The scripted style flown in `scene` at the dataset rate through the flight's perception and motion
    features, with the GT camera-motion labels (interface §3): the per-frame LeRobot columns (D, ...)."""
    rec = fly(scene, None, stride, perception, keep_frames=False)
    D = len(rec.sampled)
    R = np.stack([rec.R_c2w[k] for k in rec.sampled])  # (D, 3, 3)
    t = np.stack([rec.positions[k] for k in rec.sampled])  # (D, 3)
    ts = np.arange(D) * stride / scene.fps
    fg = np.asarray(rec.fg, np.float32)  # (D, 6)
    motion = camera_motion_labels(R, t, ts, fg[:, 3] * scene.size[1], scene.size[1]).astype(np.float32)
    style = scene.expert.style[rec.sampled].astype(np.int64).reshape(D, 1)
    return {"observation.fg": fg, "observation.bg_motion": np.asarray(rec.bg_motion, np.float32),
            "action.camera_motion": motion, "action.camera_motion_gt": motion, "style": style,
            "frame_valid": np.ones((D, 1), bool)}


def write_training_set(root: str | Path, n_per_style: int = 6, seconds: float = 8.0, width: int = 320,
                       height: int = 240, fps: float = 12.0, stride: int = 3, n_mixed: int = 2, seed: int = 100,
                       repo_id: str = "mimicam/flightsim", progress: bool = True) -> Path:
    """A small LeRobot dataset (style + motion features only) of scripted-style clips rendered by the
    flight simulator's scenes: `n_per_style` clips per style (the last two of each style in val when
    n_per_style >= 4, the rest train), plus `n_mixed` mixed test clips. For training tiny policies to fly when no built dataset is at hand."""
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    feats = {k: {"dtype": "float32", "shape": s, "names": None} for k, s in
             (("observation.fg", (6,)), ("observation.bg_motion", (2, 8, 8)), ("action.camera_motion", (7,)),
              ("action.camera_motion_gt", (7,)))}
    feats |= {"style": {"dtype": "int64", "shape": (1,), "names": None},
              "frame_valid": {"dtype": "bool", "shape": (1,), "names": None}}
    ds = LeRobotDataset.create(repo_id, fps=fps / stride, root=root, features=feats, use_videos=False)
    plan = []
    for s in STYLE_NAMES:
        for k in range(n_per_style):
            # the motion pairs need two clips of a style per split: the last two of each style validate
            split = "val" if k >= n_per_style - 2 and n_per_style >= 4 else "train"
            plan.append(([s], split))
    mixes = [["follow", "orbiting"], ["super-dolly", "orbiting"], ["fly-through", "follow"]]
    plan += [(mixes[k % len(mixes)], "test") for k in range(n_mixed)]
    extra = []
    for i, (styles, split) in enumerate(tqdm(plan, desc="flight training clips", disable=not progress)):
        scene = make_scene(styles, seed * 10_000 + i, max(seconds, 4.0 if len(styles) > 1 else 0.0), width, height, fps)
        data = clip_features(scene, stride)
        for f in range(len(data["style"])):
            ds.add_frame({k: v[f] for k, v in data.items()} | {"task": "+".join(styles)})
        ds.save_episode()
        sids = data["style"][:, 0]
        cut = [0] + [j for j in range(1, len(sids)) if sids[j] != sids[j - 1]] + [len(sids)]
        segs = [{"style": STYLE_NAMES[int(sids[a])], "style_id": int(sids[a]), "start": a, "end": b}
                for a, b in pairwise(cut)]
        extra.append({"episode_index": i, "clip_id": f"sim_{i:04d}", "source": "flight-sim", "split": split,
                      "styles": styles, "segments": segs, "fps": fps / stride})
    if hasattr(ds, "finalize"):
        ds.finalize()
    (root / "meta" / "episodes_extra.jsonl").write_text("".join(json.dumps(e) + "\n" for e in extra))
    return root
