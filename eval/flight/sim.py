"""The simulated world a flight runs in (issue #7), around the policy being flown:

- `SimDrone`: a point-mass drone (velocity / acceleration limits: the synthetic dataset's drone limits;
  yaw-rate limit, minimum height) carrying a 2-axis gimbal (yaw, pitch within +15° / -45°). It tracks
  the min-snap segment the policy planned with a PD law on position and velocity (feed-forward
  acceleration), at `substeps` physics steps per rendered frame; the camera heading follows the planned
  yaw plus the PD gimbal's yaw-rate correction, the pitch follows the gimbal's pitch rate.
- `FrameGimbal`: the runtime's PD gimbal law run at the render rate.
- `GtPerception`: the builder's GT perception backend (datasets/perception.py `perceive_gt`) applied to
  one live frame: GT keypoints with Gaussian pixel noise and per-keypoint dropout, the box from the
  render's silhouette, the upper-body orientation from the 3D skeleton; misses are filled from the
  previous detection as the builder does.
- `FeatureTracker`: the builder's motion features (datasets/maps.py) on a live pair of sampled
  frames: DIS flow cells, the KLT grid motion field `bg_motion`, the `fg` box + orientation feature.
- `FlightRecord`: what one flight produced (eval/flight/fly.py fills it, eval/flight/score.py reads it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from mimicam.datasets.geometry import NUM_KEYPOINTS, upper_body_orientation
from mimicam.datasets.maps import (
    dense_flow,
    flow_cells,
    foreground_feature,
    grid_motion_field,
    klt_tracks,
    make_dis,
)
from mimicam.export.runtime.camera_motion import level_rotation
from mimicam.export.runtime.gimbal import GimbalCommand, PDGimbal
from mimicam.export.runtime.minsnap import Trajectory
from mimicam.export.runtime.policy import Command


class FlightError(Exception):
    """A flight that cannot be set up (bad model files, bad sizes)."""


# ------------------------------------------------------------------------------------------ drone
@dataclass
class DroneLimits:
    """Physical limits of the simulated drone (the planner's are tighter: 1.5 m/s, 2.5 m/s²). Speed and
    acceleration are the synthetic dataset's drone limits (`from_limits`, configs/dataset/synthetic.yaml
    `limits`); `min_height` is the simulated ground clamp, not the dataset's check on scripted paths."""

    v_max: float  # m/s
    a_max: float  # m/s²
    yaw_rate_max: float = float(np.deg2rad(120.0))  # rad/s
    pitch_min: float = float(np.deg2rad(-45.0))  # gimbal range
    pitch_max: float = float(np.deg2rad(15.0))
    min_height: float = 0.3  # m above the ground

    @classmethod
    def from_limits(cls, limits, **kw) -> DroneLimits:
        """From the scripted camera's `datasets.synthetic.styles.Limits` (v_max, a_max)."""
        return cls(float(limits.v_max), float(limits.a_max), **kw)


class SimDrone:
    """Point mass + heading + gimbal pitch; `advance` flies one rendered frame of a planned segment."""

    def __init__(self, position: np.ndarray, yaw: float, pitch: float, limits: DroneLimits,
                 kp: float = 9.0, kd: float = 6.0, k_yaw: float = 4.0, substeps: int = 4):
        self.limits = limits
        self.p = np.asarray(position, float).copy()  # (3,)
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        self.yaw_offset = 0.0
        self.yaw = float(yaw)
        self.pitch = float(np.clip(pitch, self.limits.pitch_min, self.limits.pitch_max))
        self.kp, self.kd, self.k_yaw, self.substeps = float(kp), float(kd), float(k_yaw), int(substeps)

    @property
    def R_c2w(self) -> np.ndarray:
        return level_rotation(self.yaw, self.pitch)

    def advance(self, traj: Trajectory, t0: float, dt: float, gimbal: GimbalCommand | None = None) -> None:
        """Fly from local time t0 to t0 + dt of `traj`, the gimbal's (yaw, pitch) rates held over dt.
        The heading tracks the planned yaw plus `yaw_offset`, the gimbal's yaw correction accumulated
        since the segment began (set `yaw_offset = 0` when a new segment starts)."""
        lim = self.limits
        h = dt / self.substeps
        yaw_rate_cmd = 0.0 if gimbal is None or not np.isfinite(gimbal.yaw_rate) else float(gimbal.yaw_rate)
        pitch_rate = 0.0 if gimbal is None or not np.isfinite(gimbal.pitch_rate) else float(gimbal.pitch_rate)
        for i in range(self.substeps):
            t = t0 + (i + 1) * h
            ref = np.concatenate([traj.evaluate(t, 0), traj.evaluate(t, 1), traj.evaluate(t, 2)])  # (3, 4)
            a = ref[2, :3] + self.kp * (ref[0, :3] - self.p) + self.kd * (ref[1, :3] - self.v)
            n = float(np.linalg.norm(a))
            if n > lim.a_max:
                a *= lim.a_max / n
            if not np.all(np.isfinite(a)):  # a broken plan: brake
                a = -self.v / max(h, 1e-6)
                a *= min(1.0, lim.a_max / max(float(np.linalg.norm(a)), 1e-9))
            self.a = a
            self.v = self.v + a * h
            s = float(np.linalg.norm(self.v))
            if s > lim.v_max:
                self.v *= lim.v_max / s
            self.p = self.p + self.v * h
            if self.p[2] < lim.min_height:
                self.p[2] = lim.min_height
                self.v[2] = max(self.v[2], 0.0)
            self.yaw_offset += yaw_rate_cmd * h
            err = float(np.angle(np.exp(1j * (ref[0, 3] + self.yaw_offset - self.yaw))))
            rate = ref[1, 3] + yaw_rate_cmd + self.k_yaw * err if np.isfinite(err) else 0.0
            self.yaw += float(np.clip(rate, -lim.yaw_rate_max, lim.yaw_rate_max)) * h
            self.pitch = float(np.clip(self.pitch + pitch_rate * h, lim.pitch_min, lim.pitch_max))


class FrameGimbal:
    """The runtime's PD gimbal (export/runtime/gimbal.py, same gains) run at the render rate: it keeps
    the subject where the plan puts it at that moment (the projection of the predicted subject position
    from the planned pose), so it corrects only what the planned yaw / pitch leave."""

    def __init__(self, K: np.ndarray, gimbal: PDGimbal | None = None):
        self.K = np.asarray(K, float)
        g = gimbal or PDGimbal()
        self.pd = PDGimbal(g.kp, g.kd, g.pitch_min, g.pitch_max, g.max_rate)
        self.pitch0 = 0.0
        self.pitch1 = 0.0
        self.subject = np.full(3, np.nan)

    def new_segment(self, cmd: Command, pitch: float, dt: float) -> None:
        """Targets of the decision: the predicted subject and the planned pitch at the segment's end."""
        self.subject = np.asarray(cmd.subject_next, float)
        self.pitch0 = float(pitch)
        wp = cmd.waypoint
        self.pitch1 = float(pitch) if wp is None or cmd.trajectory.is_hover or not np.isfinite(wp.pitch) \
            else float(np.clip(wp.pitch, self.pd.pitch_min, self.pd.pitch_max))
        self.duration = float(dt)

    def desired_uv(self, traj: Trajectory, t: float) -> np.ndarray:
        pose = traj.evaluate(t, 0)[0]  # (4,)
        pitch = self.pitch0 + (self.pitch1 - self.pitch0) * min(max(t / self.duration, 0.0), 1.0)
        R = level_rotation(float(pose[3]), pitch)
        xc = R.T @ (self.subject - pose[:3])
        return (self.K @ (xc / xc[2]))[:2] if np.all(np.isfinite(xc)) and xc[2] > 1e-6 else np.full(2, np.nan)

    def step(self, subject_uv: np.ndarray, traj: Trajectory, t_next: float, pitch: float, dt: float) -> GimbalCommand:
        """Rates for the next frame interval from the subject's pixel now and where the plan wants it."""
        self.pd.pitch = float(pitch)
        desired = self.desired_uv(traj, t_next)
        return self.pd.step(subject_uv, desired, self.K, dt)


# ------------------------------------------------------------------------------------- perception
class GtPerception:
    """GT perception of one live frame (the builder's `gt` backend, per frame, with filling)."""

    def __init__(self, width: int, height: int, noise_px: float = 1.0, dropout: float = 0.05,
                 miss_prob: float = 0.0, seed: int = 0):
        self.W, self.H = int(width), int(height)
        self.noise_px, self.dropout, self.miss_prob = float(noise_px), float(dropout), float(miss_prob)
        self.rng = np.random.default_rng([int(seed), 4242])
        self.last: dict[str, np.ndarray] | None = None

    def __call__(self, keypoints2d: np.ndarray, visible: np.ndarray, bbox_xywh: np.ndarray,
                 keypoints3d: np.ndarray, R_c2w: np.ndarray) -> dict[str, np.ndarray]:
        """keypoints2d (13, 2), visible (13,), bbox (4,) from the render; keypoints3d (13, 3) world.
        Returns detected, keypoints2d, confidence, bbox_xywh, keypoints3d, orientation, filled."""
        W, H = self.W, self.H
        noise = self.rng.normal(0.0, 1.0, (NUM_KEYPOINTS, 2))
        drop = self.rng.random(NUM_KEYPOINTS) < self.dropout
        miss = self.rng.random() < self.miss_prob
        kp = np.asarray(keypoints2d, float)
        inside = (kp[:, 0] >= 0) & (kp[:, 0] < W) & (kp[:, 1] >= 0) & (kp[:, 1] < H)
        present = np.asarray(visible, bool) & inside & ~drop  # (13,)
        box = np.asarray(bbox_xywh, float)
        detected = (not miss) and bool(present.any()) and box[2] > 0 and box[3] > 0
        ori = float(upper_body_orientation(np.asarray(keypoints3d, float), np.asarray(R_c2w, float)))
        cur = {"keypoints2d": kp + self.noise_px * noise, "confidence": present.astype(np.float32),
               "bbox_xywh": box.copy(), "keypoints3d": np.asarray(keypoints3d, float).copy(),
               "orientation": np.float64(ori)}
        if detected:
            if self.last is not None:  # a keypoint missed in a detected frame keeps its last position
                cur["keypoints2d"][~present] = self.last["keypoints2d"][~present]
            self.last = cur
            return {**cur, "detected": True, "filled": False}
        if self.last is None:
            return {**cur, "confidence": np.zeros(NUM_KEYPOINTS, np.float32), "detected": False, "filled": False}
        return {**self.last, "confidence": np.zeros(NUM_KEYPOINTS, np.float32), "detected": False, "filled": True}


class FeatureTracker:
    """Motion features of consecutive sampled frames (interface §3 'Motion'; zero at the first frame)."""

    def __init__(self, width: int, height: int, dis_preset: str = "fast", max_corners: int = 400,
                 min_distance: int = 8, fb_max_px: float = 1.0):
        self.W, self.H = int(width), int(height)
        self.dis = make_dis(dis_preset)
        self.max_corners, self.min_distance, self.fb_max_px = int(max_corners), int(min_distance), float(fb_max_px)
        self.prev_gray: np.ndarray | None = None

    def __call__(self, image_bgr: np.ndarray, bbox_xywh: np.ndarray, orientation: float) -> dict[str, np.ndarray]:
        gray = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
        flow = np.zeros((2, 20, 40), np.float32)
        bg = np.zeros((2, 8, 8), np.float32)
        n_tracks = 0
        if self.prev_gray is not None:
            flow = flow_cells(dense_flow(self.dis, self.prev_gray, gray))  # (2, 20, 40)
            p0, p1 = klt_tracks(self.prev_gray, gray, self.max_corners, min_distance=self.min_distance,
                                fb_max_px=self.fb_max_px)
            bg = grid_motion_field(p0, p1, self.W, self.H)  # (2, 8, 8)
            n_tracks = len(p0)
        self.prev_gray = gray
        fg = foreground_feature(np.asarray(bbox_xywh, float), np.float64(orientation), self.W, self.H)  # (6,)
        return {"flow": flow, "bg_motion": bg, "fg": fg, "n_tracks": n_tracks}


@dataclass
class FlightRecord:
    """Everything one flight produced, per rendered frame (N) and per decision (D)."""

    frames: list = field(default_factory=list)  # N BGR images
    positions: list = field(default_factory=list)  # N (3,)
    R_c2w: list = field(default_factory=list)  # N (3, 3)
    subject_centre: list = field(default_factory=list)  # N (3,)
    screen_xy: list = field(default_factory=list)  # N (2,) pixels of the skeleton centre (NaN if behind)
    box_h: list = field(default_factory=list)  # N pixels (0 when not visible)
    orientation: list = field(default_factory=list)  # N rad
    flow: list = field(default_factory=list)  # D (2, 20, 40) at sampled frames
    bg_motion: list = field(default_factory=list)  # D (2, 8, 8)
    fg: list = field(default_factory=list)  # D (6,) fg feature (perceived)
    sampled: list = field(default_factory=list)  # D frame indices
    status: list = field(default_factory=list)  # D policy status strings
    step_ms: list = field(default_factory=list)  # D decision times
    motion_in: list = field(default_factory=list)  # D (7,) a_t the learned predictor was given (NaN: none)
