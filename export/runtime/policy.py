"""One-shot imitation policy onboard (thesis §4.4, Fig. 4.13 right): the 4 Hz decision step.

Loads the exported TorchScript style extractor and motion predictor (torch.jit.load only; nothing
from mimicam's training code), computes the demo's style feature once, then each step:

  subject box → Lim et al. localisation → Kalman filter → predicted subject position p_s(t + Δt)
  fg/bg observation of the latest 8 frames → snippet embeddings → predictor(v, fg, bg, motion) → (ω, v, s)
  camera-motion estimation → waypoint (lifted over the safety sphere) → min-snap trajectory (limits,
  safety sphere, hover fallback)
  PD gimbal: the subject's screen position now vs where the previous predicted orientation was to put
  it; the correction goes to the yaw target and to the gimbal pitch (Command.gimbal.pitch). With
  gimbal_target="demo" the target is where the demo has the subject at the same progress (`set_framing`,
  from the demo's observation.fg, which the drone holds anyway), and the yaw turn to it is folded into ω.

Forward signatures assumed (docs/interface.md §4, models/style_extractor.py, models/motion_predictor.py):
  extractor.embed_snippets(fg (B, S, 8, 6), bg (B, S, 8, 128)) -> (fg_embed (B, S, 64), bg_embed (B, S, 128))
  extractor.style_feature(fg (B, S, 8, 6), bg (B, S, 8, 128), mask (B, S) bool) -> (B, 160)
  predictor(style_feature (B, 160), fg_embed (B, 64), bg_embed (B, 128), motion a_t (B, 7),
            motion_prev a_{t-1} (B, 7)[, demo_motion a^s_t (B, 7)]) -> a_{t+1} (B, 7)
  (a predictor exported with the optional demo_motion argument is handed the demo's motion at the same
  progress, `set_demo_motion`; one exported without it never is)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .camera_motion import Waypoint, next_waypoint, track_subject, yaw_pitch
from .gimbal import GimbalCommand, PDGimbal
from .kalman import ConstantVelocityKalman
from .minsnap import MinSnapPlanner, Trajectory, hover


@dataclass
class Observation:
    """What perception and the navigation system hand to one decision step."""

    fg_window: np.ndarray  # (8, 6) observation.fg of the latest 8 frames
    bg_window: np.ndarray  # (8, 128) observation.bg_motion of the latest 8 frames, flattened
    position: np.ndarray  # (3,) drone camera centre, world
    R_c2w: np.ndarray  # (3, 3) camera orientation
    bbox_xywh: np.ndarray | None = None  # (4,) subject box in pixels (None: not detected)
    velocity: np.ndarray | None = None  # (3,) current velocity, world (None: zero)
    motion: np.ndarray | None = None  # (7,) current camera motion (None: the policy's last output)
    motion_prev: np.ndarray | None = None  # (7,) the previous step's motion (None: the last step's input)


@dataclass
class Command:
    trajectory: Trajectory  # what the flight controller follows until the next step
    waypoint: Waypoint | None
    gimbal: GimbalCommand | None
    motion: np.ndarray  # (7,) predicted (ω, v, s)
    subject_next: np.ndarray  # (3,) predicted subject position at t + Δt
    status: str
    timings_ms: dict[str, float] = field(default_factory=dict)


def load_torchscript(path_or_module: str | Path | torch.jit.ScriptModule) -> torch.jit.ScriptModule:
    if isinstance(path_or_module, (str, Path)):
        if not Path(path_or_module).exists():
            raise FileNotFoundError(f"exported model {path_or_module} not found (run mimicam-export first)")
        module = torch.jit.load(str(path_or_module), map_location="cpu")
    else:
        module = path_or_module
    return module.eval()


def observe_subject(policy, obs: Observation, t0: float):
    """The start of every decision step (the one-shot policy's and the flight baselines'): the camera
    pose, the gimbal initialised on the first step, and one subject-tracking step. Returns (p (3,),
    R_c2w (3, 3), pose (x, y, z, yaw), a hover Command when no subject is tracked yet, else None);
    `policy` has `kalman`, `gimbal`, `_gimbal_ready`, `K`, `subject_height` and `dt`."""
    p = np.asarray(obs.position, float)
    R = np.asarray(obs.R_c2w, float)
    yaw, pitch = yaw_pitch(R)
    pose = np.array([*p, yaw])
    if not policy._gimbal_ready:
        policy.gimbal.reset(pitch)
        policy._gimbal_ready = True
    track_subject(policy.kalman, obs.bbox_xywh, policy.K, R, p, policy.subject_height, policy.dt)
    if policy.kalman.initialised:
        return p, R, pose, None
    return p, R, pose, Command(hover(pose, "no-subject", policy.dt), None, None, np.full(7, np.nan),
                               np.full(3, np.nan), "hover:no-subject", {"total": 1e3 * (time.perf_counter() - t0)})


#: a segment end inside this multiple of the safety radius is lifted onto it (`lift_over_sphere`): the
#: planner refuses any plan that enters the sphere, and a chord between two points on it dips inside
SPHERE_MARGIN = 1.15


def lift_over_sphere(end: np.ndarray, subject: np.ndarray | None, radius: float) -> np.ndarray | None:
    """`end` (3,) raised, its horizontal position kept, until it is `radius` from the subject (above it);
    None when it is that far already."""
    if subject is None or not np.all(np.isfinite(subject)) or radius <= 0:
        return None
    rel = np.asarray(end, float) - np.asarray(subject, float)
    if float(np.linalg.norm(rel)) >= radius:
        return None
    out = np.asarray(end, float).copy()
    out[2] = subject[2] + np.sqrt(radius * radius - float(rel[:2] @ rel[:2]))
    return out


#: what the predictor is given as the current motion a_t: the motion the drone flew over the last step
#: ("flown", the thesis' onboard loop) or its own last prediction with the measured size ("predicted")
MOTION_FEEDBACK = ("flown", "predicted")


#: the on-screen size s the step's camera-motion estimation aims at: the predictor's ("predicted", the
#: thesis) or the demo's at the same progress ("demo", `set_framing`'s box height; 0 where the demo does
#: not see its subject, so the drone coasts): size feedback, as gimbal_target="demo" is for the position;
#: "ratio": the measured size times the demo's own size change over the step (`set_framing`'s `size_ratio`),
#: the demo's relative approach or retreat whatever the two scenes' distances (README session 44)
SIZE_TARGETS = ("predicted", "demo", "ratio")

#: the motion a segment of the demo starts from (`begin_segment`, at each of the demo's segments, the first
#: included): the policy's own ("predicted": the predictor carries on from where the last step left it) or
#: the demo's at that progress ("demo": its (ω, direction) become the current and previous motion, so a
#: mixed demo's next style starts moving as the demo's camera does there; issue 17, README session 44)
SEGMENT_STARTS = ("predicted", "demo")

#: where the PD gimbal keeps the subject: where the previous step's predicted orientation was to put it
#: ("predicted", the thesis' loop: it corrects only the chain's errors) or where the demo has it at the
#: same progress ("demo", `set_framing`; framing feedback: a predictor that under-turns is pulled round)
GIMBAL_TARGETS = ("predicted", "demo")


class OneShotPolicy:
    """The onboard decision step of the one-shot imitation policy (perception excluded)."""

    def __init__(self, style_extractor, motion_predictor, K: np.ndarray, image_size: tuple[int, int],
                 dt: float = 0.25, subject_height: float = 1.8, planner: MinSnapPlanner | None = None,
                 gimbal: PDGimbal | None = None, kalman: ConstantVelocityKalman | None = None,
                 num_threads: int | None = None, framing_weight: float = 0.0, coast: bool = False,
                 motion_feedback: str = "flown", radial_gain: float = 0.0,
                 speed_weight: float = 0.0, gimbal_target: str = "predicted",
                 size_target: str = "predicted", segment_start: str = "predicted"):
        if num_threads is not None:
            torch.set_num_threads(int(num_threads))
        if style_extractor is not None:  # None: a subclass supplies predict_motion (eval's expert-labels)
            self.extractor = load_torchscript(style_extractor)
            self.predictor = load_torchscript(motion_predictor)
            for name, mod, attr in (("style extractor", self.extractor, "embed_snippets"),
                                    ("style extractor", self.extractor, "style_feature")):
                if not hasattr(mod, attr):
                    raise TypeError(f"the exported {name} has no `{attr}` method (export it with @torch.jit.export)")
        self.K = np.asarray(K, float)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.dt = float(dt)
        self.subject_height = float(subject_height)
        self.planner = planner or MinSnapPlanner()
        self.gimbal = gimbal or PDGimbal()
        self.kalman = kalman or ConstantVelocityKalman()
        self.framing_weight = float(framing_weight)  # camera_motion.next_waypoint: 0 = size only (thesis)
        self.coast = bool(coast)  # s = 0 (subject out of the demo's frame): keep the current speed
        self.radial_gain = float(radial_gain)  # camera_motion.next_waypoint: 0 = no line-of-sight correction
        self.speed_weight = float(speed_weight)  # camera_motion.next_waypoint: 0 = no pull to the current speed
        if motion_feedback not in MOTION_FEEDBACK:
            raise ValueError(f"OneShotPolicy: motion_feedback must be one of {MOTION_FEEDBACK}, got {motion_feedback!r}")
        self.motion_feedback = motion_feedback
        if gimbal_target not in GIMBAL_TARGETS:
            raise ValueError(f"OneShotPolicy: gimbal_target must be one of {GIMBAL_TARGETS}, got {gimbal_target!r}")
        self.gimbal_target = gimbal_target
        if size_target not in SIZE_TARGETS:
            raise ValueError(f"OneShotPolicy: size_target must be one of {SIZE_TARGETS}, got {size_target!r}")
        self.size_target = size_target
        if segment_start not in SEGMENT_STARTS:
            raise ValueError(f"OneShotPolicy: segment_start must be one of {SEGMENT_STARTS}, got {segment_start!r}")
        self.segment_start = segment_start
        self.framing_size = 0.0  # the demo's box height / H now (set_framing; 0: not on screen)
        self.framing_ratio: float | None = None  # the demo's size change over the next decision (set_framing)
        self.framing_uv: np.ndarray | None = None  # (2,) px: where the demo has the subject now (set_framing)
        self.demo_motion: np.ndarray | None = None  # (7,) the demo's motion at the current progress (set_demo_motion)
        # a predictor exported with forward(..., motion_prev, demo_motion) takes the demo's motion
        self._takes_demo = style_extractor is not None and len(self.predictor.forward.schema.arguments) > 6
        self.style: torch.Tensor | None = None  # (1, 160)
        self.last_motion: np.ndarray | None = None
        self._motion_in: np.ndarray | None = None  # the previous step's current motion a_{t-1}
        self._gimbal_ready = False
        self._yaw_rate = 0.0  # rad/s at the end of the previous plan
        self._acc: np.ndarray | None = None  # (4,) acceleration at the end of the previous plan (segment_accel carry)
        self._desired_uv: np.ndarray | None = None  # where the last predicted orientation puts the subject

    # -- once per demo -------------------------------------------------------------------------
    def set_demo(self, fg_snippets: np.ndarray, bg_snippets: np.ndarray,
                 snippet_mask: np.ndarray | None = None) -> np.ndarray:
        """Style feature (160,) of the demo from its snippets fg (S, 8, 6), bg (S, 8, 128)."""
        fg = torch.as_tensor(np.asarray(fg_snippets), dtype=torch.float32)[None]  # (1, S, 8, 6)
        bg = torch.as_tensor(np.asarray(bg_snippets), dtype=torch.float32)[None]  # (1, S, 8, 128)
        mask = torch.ones(fg.shape[:2], dtype=torch.bool) if snippet_mask is None \
            else torch.as_tensor(np.asarray(snippet_mask), dtype=torch.bool)[None]
        with torch.no_grad():
            self.style = self.extractor.style_feature(fg, bg, mask)  # (1, 160)
        return self.style[0].numpy().copy()

    def set_framing(self, box_xywh_norm: np.ndarray | None, size_ratio: float | None = None) -> None:
        """The demo's subject box (cx/W, cy/H, w/W, h/H) at the current progress (None or off-screen: none);
        the gimbal's target when gimbal_target="demo". `size_ratio`: the demo's box height at the next
        decision over its height now (size_target="ratio": the size change the step aims at; None, not
        finite or not positive: none)."""
        b = None if box_xywh_norm is None else np.asarray(box_xywh_norm, float)
        ok = b is not None and np.all(np.isfinite(b)) and 0.0 < b[0] < 1.0 and 0.0 < b[1] < 1.0 and b[3] > 0
        self.framing_uv = np.array([b[0] * self.image_size[0], b[1] * self.image_size[1]]) if ok else None
        self.framing_size = float(b[3]) if ok else 0.0
        ratio = None if not ok or size_ratio is None else float(size_ratio)
        self.framing_ratio = ratio if ratio is not None and np.isfinite(ratio) and ratio > 0 else None

    def set_demo_motion(self, motion: np.ndarray | None, direction_valid: bool = True) -> None:
        """The demo's camera motion (7,) at the current progress (its `action.camera_motion` label; None or
        ω / s not finite: none), handed to a predictor that takes it. An unknown direction (the label's
        `direction_valid` false: a rotation-only pose path, README) is left out: the predictor then sees
        no gap to it."""
        m = None if motion is None else np.array(motion, float)
        if m is None or m.shape != (7,) or not np.all(np.isfinite(m[[0, 1, 2, 6]])):
            self.demo_motion = None
            return
        if not direction_valid or not np.all(np.isfinite(m[3:6])):
            m[3:6] = np.nan
        self.demo_motion = m

    def begin_segment(self, motion: np.ndarray | None) -> None:
        """A new segment of the demo starts (its style feature is set): with segment_start="demo" the
        demo's motion (7,) there becomes the current and previous motion (ω and direction; the size is
        measured each step). Nothing with "predicted", or for a motion that is not finite."""
        if self.segment_start != "demo" or motion is None:
            return
        m = np.asarray(motion, float)
        if m.shape != (7,) or not np.all(np.isfinite(m)):
            return
        self.last_motion = m.copy()
        self._motion_in = m.copy()

    # -- every step ----------------------------------------------------------------------------
    def predict_motion(self, fg_window: np.ndarray, bg_window: np.ndarray, motion: np.ndarray,
                       motion_prev: np.ndarray | None = None) -> np.ndarray:
        """Next (ω, v, s) (7,) from the latest 8-frame observation, the current motion a_t, the
        previous one a_{t-1} (None: a_t, i.e. no change yet) and the demo's (`set_demo_motion`)."""
        if self.style is None:
            raise RuntimeError("set_demo() must run before the first step (the style feature is missing)")
        fg = torch.as_tensor(np.asarray(fg_window), dtype=torch.float32)[None, None]  # (1, 1, 8, 6)
        bg = torch.as_tensor(np.asarray(bg_window), dtype=torch.float32)[None, None]  # (1, 1, 8, 128)
        m = torch.as_tensor(np.asarray(motion), dtype=torch.float32)[None]  # (1, 7)
        m_prev = m if motion_prev is None else torch.as_tensor(np.asarray(motion_prev), dtype=torch.float32)[None]
        with torch.no_grad():
            fg_e, bg_e = self.extractor.embed_snippets(fg, bg)  # (1, 1, 64), (1, 1, 128)
            if self._takes_demo and self.demo_motion is not None:
                demo = torch.as_tensor(self.demo_motion, dtype=torch.float32)[None]  # (1, 7)
                demo = torch.where(torch.isfinite(demo), demo, m)  # an unknown direction: no gap to it
                out = self.predictor(self.style, fg_e[:, 0], bg_e[:, 0], m, m_prev, demo)  # (1, 7)
            else:
                out = self.predictor(self.style, fg_e[:, 0], bg_e[:, 0], m, m_prev)
        return out[0].double().numpy()

    def _default_motion(self, obs: Observation) -> np.ndarray:
        if self.last_motion is not None:
            return self.last_motion
        s = 0.0 if obs.bbox_xywh is None else float(obs.bbox_xywh[3]) / self.image_size[1]
        return np.array([0, 0, 0, 0, 0, 1.0, s])

    def step(self, obs: Observation) -> Command:
        """One decision step; never raises on bad numbers: it hovers and says why in `status`."""
        if self.style is None:
            raise RuntimeError("set_demo() must run before the first step (the style feature is missing)")
        t0 = time.perf_counter()
        p, R, pose, no_subject = observe_subject(self, obs, t0)  # subject: localise, filter
        t1 = time.perf_counter()
        if no_subject is not None:
            return no_subject
        subject_next = self.kalman.predict_position(self.dt)

        # network
        motion_in = self._default_motion(obs) if obs.motion is None else np.asarray(obs.motion, float)
        if self.motion_feedback == "predicted" and self.last_motion is not None:
            # the predictor's own last (ω, direction) and the measured size: the chain's corrections
            # (gimbal yaw, braking) are not fed back as if they were the style's motion
            motion_in = np.concatenate([self.last_motion[:6], motion_in[6:]])
        motion_prev = self._motion_in if obs.motion_prev is None else np.asarray(obs.motion_prev, float)
        self._motion_in = motion_in
        try:
            motion = self.predict_motion(obs.fg_window, obs.bg_window, motion_in, motion_prev)
        except RuntimeError as e:  # a model failing onboard must not crash the flight
            self._yaw_rate, self._acc = 0.0, None  # the drone hovers: the next plan starts at rest
            return Command(hover(pose, "model-error", self.dt), None, None, np.full(7, np.nan), subject_next,
                           f"hover:model-error: {e}", {"total": 1e3 * (time.perf_counter() - t0)})
        t2 = time.perf_counter()

        # camera-motion estimation → waypoint
        v0 = np.zeros(3) if obs.velocity is None else np.asarray(obs.velocity, float)
        speed = float(np.linalg.norm(v0))
        current = self._current_uv(obs, p, R)
        demo_uv = self.framing_uv if self.gimbal_target == "demo" else None  # the gimbal's target, if the demo's
        omega, folded = motion[:3], False
        if demo_uv is not None and np.all(np.isfinite(current)):
            # the turn towards the demo's framing goes into the step's orientation, so the framed step may
            # move sideways as far as that turn keeps the subject framed (an under-turning predictor's
            # orbit otherwise stops: any sideways step shifts the subject under its own small ω)
            yaw_err = float(PDGimbal.angle_error(current, demo_uv, self.K)[0])
            omega = omega + R.T @ np.array([0.0, 0.0, self.gimbal.kp * yaw_err])
            folded = True
        size = self._target_size(obs, motion)
        wp = next_waypoint(p, R, omega, motion[3:6], size, subject_next, self.K,
                           self.image_size[1], self.dt, self.subject_height, self.planner.v_max,
                           screen_now=current, framing_weight=self.framing_weight, radial_gain=self.radial_gain,
                           speed_now=speed, speed_weight=self.speed_weight,
                           coast_step=speed * self.dt if self.coast else None)
        # PD gimbal: the error is between where the subject is now and where the previous step's
        # predicted orientation was to put it; its correction is added to the yaw target (drone yaw)
        # and to the pitch of the predicted orientation (gimbal pitch, within its limits)
        desired = demo_uv if demo_uv is not None else current if self._desired_uv is None else self._desired_uv
        self.gimbal.pitch = float(np.clip(wp.pitch, self.gimbal.pitch_min, self.gimbal.pitch_max)) \
            if np.isfinite(wp.pitch) else self.gimbal.pitch
        gimbal = self.gimbal.step(current, desired, self.K, self.dt)
        t3 = time.perf_counter()

        # min-snap towards the waypoint
        if wp.status == "hold:nan":
            traj = hover(pose, "nan", self.dt)
            self._yaw_rate = 0.0
            self._acc = None
            self._desired_uv = None
        else:
            self.last_motion = motion
            traj = self.plan_segment(pose, v0, wp, subject_next,
                                     yaw_correction=0.0 if folded else gimbal.yaw_rate * self.dt)
            self._desired_uv = self._project(subject_next, wp.position, wp.R_c2w)
        t4 = time.perf_counter()
        status = traj.status if traj.is_hover else (wp.status if wp.status != "ok" else traj.status)
        timings = {"subject": 1e3 * (t1 - t0), "network": 1e3 * (t2 - t1), "gimbal": 1e3 * (t3 - t2),
                   "planning": 1e3 * (t4 - t3), "total": 1e3 * (t4 - t0)}
        return Command(traj, wp, gimbal, motion, subject_next, status, timings)

    def _target_size(self, obs: Observation, motion: np.ndarray) -> float:
        """The size the step aims at (`size_target`); "ratio" without a measured box or a demo ratio: the
        predictor's."""
        if self.size_target == "demo":
            return self.framing_size
        if self.size_target == "ratio" and self.framing_ratio is not None and obs.bbox_xywh is not None \
                and np.all(np.isfinite(obs.bbox_xywh)) and obs.bbox_xywh[3] > 0:
            return float(obs.bbox_xywh[3]) / self.image_size[1] * self.framing_ratio
        return float(motion[6])

    def plan_segment(self, pose: np.ndarray, v0: np.ndarray, wp: Waypoint, subject: np.ndarray,
                     yaw_correction: float = 0.0) -> Trajectory:
        """Min-snap segment over Δt towards the waypoint, re-planned every step (receding horizon).

        The waypoint sets the desired velocity (its step / Δt, at most v_max, and slow enough to stop at
        the goal distance with 0.25 a_max); the segment ends at the velocity the drone can reach from v0
        with a bounded change (`planner.dv_share` a_max Δt) and at the matching point, so consecutive
        plans join smoothly. `planner.segment_accel` "rest": zero acceleration and jerk at both ends (a
        smooth 7th-order velocity change then peaks at about 2 Δv / T; infeasible → ×1.2 time, then
        hover); "carry": the previous segment's end acceleration at the start and the segment's mean
        (Δv / Δt) at the end, and an infeasible plan is retried with a smaller velocity change (the
        drone keeps most of its speed) before it hovers.
        """
        carry = self.planner.segment_accel == "carry"
        lim = self.planner.dv_share * self.planner.a_max * self.dt
        v_des = (wp.position - pose[:3]) / self.dt  # (3,)
        speed = float(np.linalg.norm(v_des))
        # slow enough to stop at the goal with a deceleration (0.25 a_max) below the per-step change limit
        # (the goal distance left after this step at the current speed)
        left = max(wp.goal_step - 0.5 * float(np.linalg.norm(v0)) * self.dt, 0.0)
        brake = float(np.sqrt(2.0 * 0.25 * self.planner.a_max * left))
        if speed > brake:
            v_des = v_des * (brake / speed)
        dv = v_des - v0
        n = float(np.linalg.norm(dv))
        if n > lim:
            dv = dv * (lim / n)
        yaw_end = pose[3] + np.angle(np.exp(1j * (wp.yaw + yaw_correction - pose[3])))
        yaw_rate_end = (yaw_end - pose[3]) / self.dt
        a0 = self._acc if carry else None
        traj = None
        for shrink in ((1.0, 0.5, 0.0) if carry else (1.0,)):
            v_end = v0 + shrink * dv
            end = pose[:3] + 0.5 * (v0 + v_end) * self.dt
            lifted = lift_over_sphere(end, subject, SPHERE_MARGIN * self.planner.safety_radius)
            if lifted is not None:  # slide over the safety sphere instead of stopping at it (a fly-through passes)
                end = lifted
                v_end = 2.0 * (end - pose[:3]) / self.dt - v0
            a1 = np.array([*((v_end - v0) / self.dt), 0.0]) if carry else None
            traj = self.planner.plan(np.stack([pose, np.array([*end, yaw_end])]), durations=np.array([self.dt]),
                                     start_vel=np.array([*v0, self._yaw_rate]), start_acc=a0,
                                     end_vel=np.array([*v_end, yaw_rate_end]), subject=subject, end_acc=a1,
                                     max_iters=1 if carry else None)
            if not traj.is_hover:
                break
        self._yaw_rate = 0.0 if traj.is_hover else yaw_rate_end
        if carry:
            self._acc = None if traj.is_hover else traj.evaluate(traj.duration, 2)[0] * np.array([1.0, 1.0, 1.0, 0.0])
        return traj

    def _project(self, X: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        xc = R.T @ (np.asarray(X, float) - p)  # (3,) camera frame
        if xc[2] <= 1e-6:
            return np.full(2, np.nan)
        return (self.K @ (xc / xc[2]))[:2]

    def _current_uv(self, obs: Observation, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        if obs.bbox_xywh is not None and np.all(np.isfinite(obs.bbox_xywh)):
            x, y, w, h = np.asarray(obs.bbox_xywh, float)
            return np.array([x + w / 2, y + h / 2])
        return self._project(self.kalman.position, p, R)
