"""Hand-written baselines flown in the same scenes as the learned policy (issue #7):
`FollowBaseline` ("active track": the subject centred at a fixed distance and height) and
`BestViewBaseline` (thesis chapter 3: skeleton PCA, best view along the eigenvector of the smallest
eigenvalue, skipped when λ2/λ3 < 1.5, radius r = r0 (1 + k v)). Both use the same subject localisation,
Kalman filter, min-snap planner and PD gimbal as the learned policy, so only the decision differs.
`ExpertLabelPolicy` is a yardstick, not a baseline: the onboard one-shot chain with the network replaced
by the scripted expert's own next-motion labels of the flight scene, i.e. the best a perfect motion
predictor could fly through the camera-motion estimation and planner.
"""

from __future__ import annotations

import time

import numpy as np

from mimicam.datasets.labels import camera_motion_labels
from mimicam.export.runtime.camera_motion import Waypoint, level_rotation
from mimicam.export.runtime.gimbal import PDGimbal
from mimicam.export.runtime.kalman import ConstantVelocityKalman
from mimicam.export.runtime.minsnap import MinSnapPlanner
from mimicam.export.runtime.policy import Command, Observation, OneShotPolicy, observe_subject


class _SegmentPlanner:
    """The learned policy's receding-horizon min-snap step (OneShotPolicy.plan_segment), shared."""

    plan_segment = OneShotPolicy.plan_segment

    def __init__(self, dt: float, planner: MinSnapPlanner | None = None):
        self.dt = float(dt)
        self.planner = planner or MinSnapPlanner()
        self._yaw_rate = 0.0
        self._acc: np.ndarray | None = None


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
        p, R, pose, no_subject = observe_subject(self, obs, t0)
        if no_subject is not None:
            return no_subject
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


def expert_labels(rec, stride: int, fps: float, image_height: int) -> np.ndarray:
    """The 7-dim motion labels (S, 7) of a flight record at its decision frames (every `stride`)."""
    idx = np.arange(0, len(rec.positions), stride)
    return camera_motion_labels(np.stack(rec.R_c2w)[idx], np.stack(rec.positions)[idx], idx / float(fps),
                                np.asarray(rec.box_h, float)[idx], image_height)


class ExpertLabelPolicy(OneShotPolicy):
    """OneShotPolicy whose motion at decision i is the expert's label a_{i+1} (see the module doc)."""

    name = "expert-labels"

    def __init__(self, labels: np.ndarray, K: np.ndarray, image_size: tuple[int, int], dt: float = 0.25,
                 subject_height: float = 1.8, framing: np.ndarray | None = None, **kw):
        super().__init__(None, None, K, image_size, dt, subject_height, **kw)
        self.labels = np.asarray(labels, float)
        # (N, 4) where the labelled flight has the subject (cx/W, cy/H, -, h/H) by progress: with
        # gimbal_target="demo" the gimbal keeps it there, as a learned policy keeps the demo's framing
        self.framing = None if framing is None else np.asarray(framing, float)
        self.style = np.zeros(0)  # no demo feature: set_demo is not used
        self._i = 0

    def set_progress(self, u: float) -> None:
        if self.framing is not None:
            self.set_framing(self.framing[min(int(u * len(self.framing)), len(self.framing) - 1), :4])

    def step(self, obs: Observation, extras: dict | None = None) -> Command:
        return super().step(obs)

    def predict_motion(self, fg_window, bg_window, motion, motion_prev=None) -> np.ndarray:
        a = self.labels[min(self._i + 1, len(self.labels) - 1)].copy()
        self._i += 1
        return a
