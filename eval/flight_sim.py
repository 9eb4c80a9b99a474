"""Pieces of the closed-loop simulated field test (issue #7), used by `eval/flight.py`:

- `SimDrone`: a point-mass drone (physical velocity / acceleration limits, yaw-rate limit, minimum
  height) carrying a 2-axis gimbal (yaw, pitch within +15° / -45°). It tracks the min-snap segment the
  policy planned with a PD law on position and velocity (feed-forward acceleration), at `substeps`
  physics steps per rendered frame; the camera heading follows the planned yaw plus the PD gimbal's
  yaw-rate correction, the pitch follows the gimbal's pitch rate.
- `GtPerception`: the builder's GT perception backend (datasets/perception.py `perceive_gt`) applied to
  one live frame: GT keypoints with Gaussian pixel noise and per-keypoint dropout, the box from the
  render's silhouette, the upper-body orientation from the 3D skeleton; misses are filled from the
  previous detection as the builder does.
- `FeatureTracker`: the builder's motion features (datasets/motion.py) on a live pair of sampled
  frames: DIS flow cells, the KLT grid motion field `bg_motion`, the `fg` box + orientation feature.
- Baselines flown in the same scenes: `FollowBaseline` ("active track": the subject centred at a fixed
  distance and height) and `BestViewBaseline` (thesis chapter 3: skeleton PCA, best view along the
  eigenvector of the smallest eigenvalue, skipped when λ2/λ3 < 1.5, radius r = r0 (1 + k v)). Both use
  the same subject localisation, Kalman filter, min-snap planner and PD gimbal as the learned policy,
  so only the decision differs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from mimicam.datasets.geometry import NUM_KEYPOINTS, upper_body_orientation
from mimicam.datasets.motion import (
    dense_flow,
    flow_cells,
    foreground_feature,
    grid_motion_field,
    klt_tracks,
    make_dis,
)
from mimicam.export.runtime.camera_motion import Waypoint, level_rotation, track_subject, yaw_pitch
from mimicam.export.runtime.gimbal import GimbalCommand, PDGimbal
from mimicam.export.runtime.kalman import ConstantVelocityKalman
from mimicam.export.runtime.minsnap import MinSnapPlanner, Trajectory, hover
from mimicam.export.runtime.policy import Command, Observation, OneShotPolicy


class FlightError(Exception):
    """A flight that cannot be set up (bad model files, bad sizes)."""


# ------------------------------------------------------------------------------------------ drone
@dataclass
class DroneLimits:
    """Physical limits of the simulated drone (the planner's are tighter: 1.5 m/s, 2.5 m/s²)."""

    v_max: float = 8.0  # m/s
    a_max: float = 4.0  # m/s²
    yaw_rate_max: float = float(np.deg2rad(120.0))  # rad/s
    pitch_min: float = float(np.deg2rad(-45.0))  # gimbal range
    pitch_max: float = float(np.deg2rad(15.0))
    min_height: float = 0.3  # m above the ground


class SimDrone:
    """Point mass + heading + gimbal pitch; `advance` flies one rendered frame of a planned segment."""

    def __init__(self, position: np.ndarray, yaw: float, pitch: float, limits: DroneLimits | None = None,
                 kp: float = 9.0, kd: float = 6.0, k_yaw: float = 4.0, substeps: int = 4):
        self.limits = limits or DroneLimits()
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


# -------------------------------------------------------------------------------------- baselines
class _SegmentPlanner:
    """The learned policy's receding-horizon min-snap step (OneShotPolicy.plan_segment), shared."""

    plan_segment = OneShotPolicy.plan_segment

    def __init__(self, dt: float, planner: MinSnapPlanner | None = None):
        self.dt = float(dt)
        self.planner = planner or MinSnapPlanner()
        self._yaw_rate = 0.0


class _TrackingBaseline:
    """Common part of the hand-written controllers: localise + Kalman, a goal position, min-snap, gimbal."""

    name = "baseline"

    def __init__(self, K: np.ndarray, image_size: tuple[int, int], dt: float = 0.25, subject_height: float = 1.8,
                 planner: MinSnapPlanner | None = None):
        self.K = np.asarray(K, float)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.dt = float(dt)
        self.subject_height = float(subject_height)
        self.seg = _SegmentPlanner(dt, planner)
        self.kalman = ConstantVelocityKalman()
        self.gimbal = PDGimbal()
        self._gimbal_ready = False

    def goal(self, p: np.ndarray, subject: np.ndarray, subject_vel: np.ndarray, extras: dict) -> np.ndarray:
        raise NotImplementedError

    def step(self, obs: Observation, extras: dict | None = None) -> Command:
        t0 = time.perf_counter()
        extras = extras or {}
        p, R = np.asarray(obs.position, float), np.asarray(obs.R_c2w, float)
        yaw, pitch = yaw_pitch(R)
        pose = np.array([*p, yaw])
        if not self._gimbal_ready:
            self.gimbal.reset(pitch)
            self._gimbal_ready = True
        track_subject(self.kalman, obs.bbox_xywh, self.K, R, p, self.subject_height, self.dt)
        if not self.kalman.initialised:
            return Command(hover(pose, "no-subject", self.dt), None, None, np.full(7, np.nan), np.full(3, np.nan),
                           "hover:no-subject", {"total": 1e3 * (time.perf_counter() - t0)})
        subject = self.kalman.predict_position(self.dt)
        goal = self.goal(p, subject, self.kalman.velocity, extras)  # (3,)
        d = goal - p
        dist = float(np.linalg.norm(d))
        lam = min(dist, self.seg.planner.v_max * self.dt)
        step_pos = p + (d / dist * lam if dist > 1e-9 else 0.0)
        look = subject - step_pos
        wyaw = float(np.arctan2(look[1], look[0]))
        wpitch = float(np.arctan2(look[2], np.linalg.norm(look[:2]) + 1e-9))
        wp = Waypoint(step_pos, level_rotation(wyaw, wpitch), wyaw, wpitch, lam, float("nan"), "ok", goal_step=dist)
        v0 = np.zeros(3) if obs.velocity is None else np.asarray(obs.velocity, float)
        traj = self.seg.plan_segment(pose, v0, wp, subject)
        W, H = self.image_size
        current = self._current_uv(obs, p, R)
        gimbal = self.gimbal.step(current, np.array([W / 2.0, H / 2.0]), self.K, self.dt)
        return Command(traj, wp, gimbal, np.full(7, np.nan), subject, traj.status,
                       {"total": 1e3 * (time.perf_counter() - t0)})

    def _current_uv(self, obs: Observation, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        if obs.bbox_xywh is not None and np.all(np.isfinite(obs.bbox_xywh)):
            x, y, w, h = np.asarray(obs.bbox_xywh, float)
            return np.array([x + w / 2, y + h / 2])
        xc = R.T @ (self.kalman.position - p)
        return (self.K @ (xc / xc[2]))[:2] if xc[2] > 1e-6 else np.full(2, np.nan)


class FollowBaseline(_TrackingBaseline):
    """'Active track': stay `distance` metres from the subject (horizontally, on the current bearing)
    at `height` metres above its centre, subject centred on screen."""

    name = "follow"

    def __init__(self, *args, distance: float = 6.0, height: float = 1.5, **kw):
        super().__init__(*args, **kw)
        self.distance, self.height = float(distance), float(height)

    def goal(self, p, subject, subject_vel, extras):
        rel = p[:2] - subject[:2]
        n = float(np.linalg.norm(rel))
        bearing = rel / n if n > 1e-6 else np.array([1.0, 0.0])
        xy = subject[:2] + self.distance * bearing
        return np.array([xy[0], xy[1], subject[2] + self.height])


def best_view_direction(keypoints3d: np.ndarray, ratio_min: float = 1.5) -> tuple[np.ndarray | None, np.ndarray]:
    """Thesis ch. 3 best viewpoint: unit eigenvector (3,) of the smallest eigenvalue of the skeleton's
    PCA (the normal of the plane the pose spreads in), or None when λ2/λ3 < ratio_min (no clear plane).
    Also returns the eigenvalues (3,) in decreasing order."""
    X = np.asarray(keypoints3d, float)
    X = X - X.mean(0)
    lam, vec = np.linalg.eigh(X.T @ X / len(X))  # ascending
    lam, vec = lam[::-1], vec[:, ::-1]
    if lam[2] <= 1e-12 or lam[1] / lam[2] < ratio_min:
        return None, lam
    return vec[:, 2] / np.linalg.norm(vec[:, 2]), lam


class BestViewBaseline(_TrackingBaseline):
    """Thesis chapter-3 heuristic: camera at r = r0 (1 + k v) along the best-view direction, the
    direction's elevation kept within the pitch limits (+15° / -45° of the camera: the camera looks
    down at most 45°, up at most 15°), at least `min_height` above the ground; when the λ2/λ3 test
    fails the previous direction is kept (initially the current bearing)."""

    name = "best-view"

    def __init__(self, *args, r0: float = 3.0, k: float = 0.4, ratio_min: float = 1.5, min_height: float = 0.3,
                 **kw):
        super().__init__(*args, **kw)
        self.r0, self.k, self.ratio_min, self.min_height = float(r0), float(k), float(ratio_min), float(min_height)
        self.direction: np.ndarray | None = None
        self.skipped = 0

    def goal(self, p, subject, subject_vel, extras):
        kp3 = extras.get("keypoints3d")
        d = None if kp3 is None else best_view_direction(kp3, self.ratio_min)[0]
        current = p - subject
        current = current / max(float(np.linalg.norm(current)), 1e-9)
        if d is None:
            self.skipped += 1
            d = self.direction if self.direction is not None else current
        elif self.direction is not None and d @ self.direction < 0:
            d = -d  # an eigenvector's sign is arbitrary: keep the side we are on
        elif self.direction is None and d @ current < 0:
            d = -d
        # camera elevation: looking down ≤ 45° (camera above) and up ≤ 15° (camera below the subject)
        horiz = float(np.linalg.norm(d[:2]))
        elev = float(np.clip(np.arctan2(d[2], horiz), np.deg2rad(-15.0), np.deg2rad(45.0)))
        az = float(np.arctan2(d[1], d[0])) if horiz > 1e-9 else float(np.arctan2(current[1], current[0]))
        d = np.array([np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)])
        self.direction = d
        speed = float(np.linalg.norm(subject_vel[:2]))
        r = self.r0 * (1.0 + self.k * speed)
        g = subject + r * d
        g[2] = max(g[2], self.min_height)
        return g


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
