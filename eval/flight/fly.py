"""The closed loop (issue #7): a policy flies the simulated drone in a scene, frame by frame.

The drone starts where the style's scripted camera starts and films at the render rate (12 Hz); every
`stride` frames (4 Hz at the dataset rate) the rendered frame goes through the GT perception and the
builder's motion features, and the policy decides the next min-snap segment and gimbal rates:

- `proposed` / `duan` / `dagger` / `literal`: the exported TorchScript style extractor + motion predictor (loaded with
  torch.jit.load by the onboard `OneShotPolicy`), given the demo's fg/bg snippets once and, each step, its
  framing and motion label at the same progress (`LearnedPolicy`);
  `dagger` is the proposed predictor retrained on DAgger rollouts (eval/flight/rollouts.py), `literal` the
  network exactly as the thesis writes it (configs/model/motion_predictor_literal.yaml);
- `constant`: the same onboard chain with the constant-motion predictor (a_{t+1} = a_t, no model: what
  the chain flies from the drone's start without a learned predictor; the baseline of the learned rows);
- `follow`: active-track baseline (subject centred, fixed distance and height);
- `best-view`: the thesis' chapter-3 skeleton-PCA viewpoint heuristic;
- `expert` (policy None): the scripted style trajectory of the scene replayed (not a policy, a yardstick);
- `expert-labels`: the onboard chain flying the expert's own motion labels (a yardstick for the chain);
  with `onboard.gimbal_target=demo` its gimbal keeps the subject where the labelled flight has it, as a
  learned policy keeps the demo's framing (without it the framing drifts, and with it the camera-frame
  direction of travel: an orbit spirals out);
- `demo-labels`: the onboard chain flying the DEMO's motion labels at the same progress (what replaying
  the demo, with no model, gives in a new scene), with the demo's framing.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from tqdm import tqdm

from mimicam.datasets.geometry import project, skeleton_centre, upper_body_orientation
from mimicam.datasets.labels import camera_motion_labels
from mimicam.datasets.synthetic.render import render_frame
from mimicam.eval.flight.baselines import BestViewBaseline, ExpertLabelPolicy, FollowBaseline, expert_labels
from mimicam.eval.flight.scene import Scene
from mimicam.eval.flight.sim import (
    DroneLimits,
    FeatureTracker,
    FlightError,
    FlightRecord,
    FrameGimbal,
    GtPerception,
    SimDrone,
)
from mimicam.export.runtime.camera_motion import yaw_pitch
from mimicam.export.runtime.minsnap import MinSnapPlanner
from mimicam.export.runtime.policy import Command, Observation, OneShotPolicy
from mimicam.models.style_extractor import SNIPPET_LENGTH, SNIPPET_STRIDE, cut_snippets

LEARNED = ("proposed", "duan", "dagger", "literal")
#: the policies that fly the onboard chain with an exported predictor: the learned ones and `constant`
CHAIN = LEARNED + ("constant",)
BASELINES = ("follow", "best-view")
ALL_POLICIES = CHAIN + BASELINES + ("expert", "expert-labels", "demo-labels")


def decision_stride(fps: float, dataset_fps: float) -> int:
    """Rendered frames per decision (the policy decides at the dataset rate); FlightError unless whole."""
    stride = round(fps / dataset_fps)
    if stride < 1 or abs(stride * dataset_fps - fps) > 1e-6:
        raise FlightError(f"render fps {fps} must be a multiple of the dataset fps {dataset_fps}")
    return stride


def _window(hist: deque, n: int = SNIPPET_LENGTH) -> np.ndarray:
    """Latest n entries stacked (n, ...), the first repeated in front while fewer exist (edge padding)."""
    items = list(hist)
    return np.stack([items[0]] * (n - len(items)) + items)


def demo_snippets(fg: np.ndarray, bg: np.ndarray, length: int = SNIPPET_LENGTH, stride: int = SNIPPET_STRIDE):
    """Snippets (S, 8, 6), (S, 8, 128) of per-frame features; a part shorter than 8 frames is edge-padded."""
    if len(fg) < length:
        pad = length - len(fg)
        fg = np.concatenate([fg, np.repeat(fg[-1:], pad, 0)])
        bg = np.concatenate([bg, np.repeat(bg[-1:], pad, 0)])
    return (cut_snippets(fg, length, stride).astype(np.float32),
            cut_snippets(bg, length, stride).astype(np.float32))


#: decisions of the demo's box height averaged (centred, in log) before its step-to-step change is read:
#: one pixel of box noise on a 50 px subject is a 2 % step
SIZE_SMOOTH = 5


def smoothed_size(h: np.ndarray, n: int = SIZE_SMOOTH) -> np.ndarray:
    """The demo's box heights (D,) smoothed: a centred mean of log h over n decisions, over the frames
    that see the subject (not finite or <= 0: left out; 0 where no frame in reach has one)."""
    h = np.asarray(h, float)
    ok = np.isfinite(h) & (h > 0)
    lg = np.where(ok, np.log(np.where(ok, h, 1.0)), 0.0)
    k = np.ones(n)
    num = np.convolve(lg, k, mode="same")
    den = np.convolve(ok.astype(float), k, mode="same")
    return np.where(den > 0, np.exp(num / np.maximum(den, 1e-9)), 0.0)


class LearnedPolicy:
    """OneShotPolicy with the demo's style feature; for mixed demos the feature of the demo segment
    at the same relative progress (segments from `segments` = [(start, end)] in demo sampled frames).
    Each step also hands the policy the demo's subject box at that progress (`set_framing`: the gimbal's
    target when onboard.gimbal_target="demo") and its motion label (`set_demo_motion`: read by a
    predictor trained with `model.demo_motion`, whose matched demo snippet the progress stands for)."""

    def __init__(self, policy: OneShotPolicy, fg: np.ndarray, bg: np.ndarray,
                 segments: list[tuple[int, int]] | None = None, motion: np.ndarray | None = None):
        self.policy = policy
        self.fg, self.bg = fg, bg  # (D, 6), (D, 128) demo features per sampled frame
        self.motion = motion  # (D, 7) the demo's motion labels per sampled frame (None: not handed over)
        D = len(fg)
        self.segments = segments or [(0, D)]
        self.features = [policy.set_demo(*demo_snippets(fg[a:b], bg[a:b])) for a, b in self.segments]
        self._current = -1
        self.status = {"segments": len(self.segments)}
        self._size = smoothed_size(fg[:, 3])

    def set_progress(self, u: float) -> None:
        D = len(self.fg)
        i = min(int(u * D), D - 1)
        # the demo's (smoothed) size change over the next decision, for size_target="ratio"
        now, nxt = self._size[i], self._size[min(i + 1, D - 1)]
        self.policy.set_framing(self.fg[i, :4], nxt / now if now > 0 and nxt > 0 else None)
        if self.motion is not None:
            self.policy.set_demo_motion(self.motion[min(i, len(self.motion) - 1)])
        k = next((j for j, (a, b) in enumerate(self.segments) if a <= i < b), len(self.segments) - 1)
        if k != self._current:
            import torch

            self.policy.style = torch.as_tensor(self.features[k], dtype=torch.float32)[None]
            self._current = k
            if self.motion is not None:
                self.policy.begin_segment(self.motion[min(i, len(self.motion) - 1)])

    def step(self, obs: Observation, extras: dict | None = None) -> Command:
        return self.policy.step(obs)


def onboard_planner(scene: Scene, planner: dict | None = None) -> MinSnapPlanner:
    """The min-snap planner every policy flies with: `planner` keys v_max / a_max (None: the limits of the
    drone that flew the demos, configs/dataset/synthetic.yaml `limits`) and the scene's safety sphere."""
    cfg = dict(planner or {})
    lim = scene.spec.limits
    v_max = cfg.pop("v_max", None)
    a_max = cfg.pop("a_max", None)
    return MinSnapPlanner(v_max=float(lim.v_max if v_max is None else v_max),
                          a_max=float(lim.a_max if a_max is None else a_max),
                          safety_radius=float(lim.safety_distance), **cfg)


def make_policy(name: str, scene: Scene, demo_rec: FlightRecord, models: dict, dt: float, demo_segments,
                follow: dict, best_view: dict, onboard: dict | None = None, expert_rec: FlightRecord | None = None):
    """The policy `name` (ALL_POLICIES) for `scene`; None for the expert. `models[name]`: (style.pt, motion.pt).
    `onboard`: the learned policy's camera-motion options (framing_weight, coast) and the `planner` of all;
    `expert_rec`: the expert's flight of `scene` (for expert-labels)."""
    if name == "expert":
        return None
    onboard = dict(onboard or {})
    planner = onboard_planner(scene, onboard.pop("planner", None))
    if name in ("expert-labels", "demo-labels"):
        if name == "expert-labels" and expert_rec is None:
            raise ValueError("expert-labels needs the expert's flight of the scene (expert_rec)")
        rec = expert_rec if name == "expert-labels" else demo_rec
        labels = expert_labels(rec, round(dt * scene.fps), scene.fps, scene.size[1])
        W, H = scene.size
        xy, h = np.asarray(rec.screen_xy, float), np.asarray(rec.box_h, float)  # (N, 2), (N,): every frame
        framing = np.column_stack([xy[:, 0] / W, xy[:, 1] / H, np.zeros(len(h)), np.where(h > 0, h / H, np.nan)])
        return ExpertLabelPolicy(labels, scene.K, scene.size, dt, scene.motion.height, planner=planner,
                                 framing=framing, **onboard)
    if name == "follow":
        return FollowBaseline(scene.K, scene.size, dt, scene.motion.height, planner=planner, **follow)
    if name == "best-view":
        return BestViewBaseline(scene.K, scene.size, dt, scene.motion.height, planner=planner, **best_view)
    style_pt, motion_pt = models[name]
    pol = OneShotPolicy(style_pt, motion_pt, scene.K, scene.size, dt=dt, subject_height=scene.motion.height,
                        planner=planner, **onboard)
    fg = np.asarray(demo_rec.fg, np.float32)  # (D, 6)
    bg = np.asarray(demo_rec.bg_motion, np.float32).reshape(len(fg), 128)
    labels = expert_labels(demo_rec, round(dt * scene.fps), scene.fps, scene.size[1])  # (D, 7) the demo's motion
    return LearnedPolicy(pol, fg, bg, demo_segments, labels)


def fly(scene: Scene, policy=None, stride: int = 3, perception: dict | None = None, keep_frames: bool = True,
        progress: bool = False, desc: str = "", features: bool = True) -> FlightRecord:
    """Fly `policy` in `scene` (None: replay the scripted expert trajectory) and record the flight.
    `features` False (the expert only, no frames kept): the poses, boxes and decision frames alone, no
    image rendered (what motion labels need: DAgger's expert flights, expert-labels)."""
    if not features and (policy is not None or keep_frames):
        raise FlightError("fly(features=False) replays the expert without frames: policy=None, keep_frames=False")
    W, H = scene.size
    N = scene.n_frames
    dt_frame = 1.0 / scene.fps
    dt_dec = stride * dt_frame
    per = GtPerception(W, H, seed=scene.seed, **(perception or {}))
    feats = FeatureTracker(W, H)
    rec = FlightRecord()
    kp3 = scene.motion.keypoints3d  # (N, 13, 3)
    R0 = scene.expert.R_c2w[0]
    drone = SimDrone(scene.expert.positions[0], *yaw_pitch(R0), DroneLimits.from_limits(scene.spec.limits))
    # already flying as the scripted camera is at its first frame (a fly-by starts at speed)
    drone.v = (scene.expert.positions[1] - scene.expert.positions[0]) * scene.fps
    gimbal = FrameGimbal(scene.K)
    fg_hist: deque = deque(maxlen=SNIPPET_LENGTH)
    bg_hist: deque = deque(maxlen=SNIPPET_LENGTH)
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    cmd: Command | None = None
    t_traj = 0.0
    for k in tqdm(range(N), desc=desc or f"flight {scene.name}", disable=not progress, leave=False):
        if policy is None:
            p, R = scene.expert.positions[k].copy(), scene.expert.R_c2w[k].copy()
        else:
            p, R = drone.p.copy(), drone.R_c2w
        # between decisions only the subject's box is read (the gimbal's): no image unless it is kept
        img, gt = render_frame(scene.world, scene.motion.body[k], scene.K, R, p, scene.look, (W, H),
                               gt_only=not keep_frames and (k % stride != 0 or not features))
        c = skeleton_centre(kp3[k])  # (3,)
        uv, depth = project(c[None], scene.K, R, p)
        rec.screen_xy.append(uv[0] if depth[0] > 1e-3 else np.full(2, np.nan))
        rec.box_h.append(float(gt.bbox_xywh[3]))
        rec.orientation.append(float(upper_body_orientation(kp3[k], R)))
        rec.positions.append(p)
        rec.R_c2w.append(R)
        rec.subject_centre.append(c)
        if keep_frames:
            rec.frames.append(img)
        if k % stride == 0 and not features:
            rec.sampled.append(k)
        elif k % stride == 0:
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
                elif np.linalg.norm(drone.v) > 1e-6:  # first step: the navigation system's velocity, no turn yet
                    d = R.T @ drone.v
                    motion = np.array([0.0, 0.0, 0.0, *(d / np.linalg.norm(d)), float(o["bbox_xywh"][3]) / H])
                obs = Observation(_window(fg_hist), _window(bg_hist), p, R,
                                  bbox_xywh=o["bbox_xywh"] if o["detected"] else None,
                                  velocity=drone.v.copy(), motion=motion)
                if hasattr(policy, "set_progress"):
                    policy.set_progress(k / max(N - 1, 1))
                cmd = policy.step(obs, {"keypoints3d": o["keypoints3d"] if (o["detected"] or o["filled"]) else None})
                rec.status.append(cmd.status)
                fed = getattr(getattr(policy, "policy", None), "_motion_in", None)
                rec.motion_in.append(np.full(7, np.nan) if fed is None else np.asarray(fed, float).copy())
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
