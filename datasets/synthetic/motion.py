"""Subject motion: procedural motions (stand and turn, walk, run, jump, arm gestures) and BVH
motions, both placed on a root path (straight, curved or turning, 1-5 m/s).

A motion is sampled at the render frame times into a `SubjectMotion`: body joints (T, 16, 3) in the
world (order `bvh.BODY_NAMES`: the 13 keypoints, then the hip joints and the neck) and the root.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mimicam.datasets.synthetic.bvh import BODY_NAMES, L_HIPJ, NECK, R_HIPJ, bvh_body, load_bvh, nose_point
from mimicam.datasets.synthetic.errors import SynthConfigError

PROCEDURAL_MOTIONS = ("stand_turn", "walk", "run", "jump", "gesture")
#: motions a config may add to `motions.procedural`: `ride` stands crouched, arms forward holding a
#: handle, on a fast smooth path (cycling, towed water sports); its speed range is the config's
#: `motions.speeds.ride`
EXTRA_MOTIONS = ("ride",)
PATH_KINDS = ("straight", "curved", "turning")
#: a path of play: a turn of 45-180° every 1-3 s (people running about in changing directions); drawn only
#: when asked for (the hovering camera's clips, generate._subject_motion), never among PATH_KINDS
WANDER = "wander"
#: root speed (m/s, uniform) of the procedural motions that travel; the others stand
SPEEDS = {"walk": (1.0, 1.8), "run": (2.5, 5.0), "jump": (0.0, 1.5)}


@dataclass
class SubjectMotion:
    """The subject sampled at the frame times."""

    times: np.ndarray      # (T,) seconds
    body: np.ndarray       # (T, 16, 3) world, metres
    root: np.ndarray       # (T, 3) skeleton root (pelvis), world
    height: float
    kind: str              # e.g. "walk/curved" or "bvh:cmu_131_01_walk/straight"

    @property
    def keypoints3d(self) -> np.ndarray:
        return self.body[:, :13]                                     # (T, 13, 3)

    def centre(self) -> np.ndarray:
        """Skeleton centre per frame (T, 3)."""
        return self.keypoints3d.mean(axis=1)


def smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 (sigma in samples). Edges are padded by odd reflection, so a
    linear trend (a subject walking at constant speed) is kept without lag at the clip ends."""
    if sigma <= 0 or len(x) < 2:
        return np.array(x, dtype=float)
    r = int(3 * sigma) + 1
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = [(r, r)] + [(0, 0)] * (x.ndim - 1)
    xp = np.pad(np.asarray(x, float), pad, mode="reflect", reflect_type="odd")
    out = np.zeros_like(x, dtype=float)
    for i, w in enumerate(k):
        out += w * xp[i:i + x.shape[0]]
    return out


# ---------------------------------------------------------------- root paths
def root_path(rng: np.random.Generator, times: np.ndarray, speed: float, kind: str,
              start_heading: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal root path: positions (T, 2) and heading (T,) for a path kind at `speed` m/s."""
    if kind not in PATH_KINDS + (WANDER,):
        raise SynthConfigError(f"unknown path kind {kind!r}; known: {', '.join(PATH_KINDS + (WANDER,))}")
    h0 = rng.uniform(-np.pi, np.pi) if start_heading is None else start_heading
    T = times[-1] - times[0] if len(times) > 1 else 1.0
    if kind == "straight":
        rate = np.zeros_like(times)
    elif kind == "curved":  # constant curvature, radius 8-25 m (wider when fast: a drone must keep up)
        r_min = max(8.0, speed ** 2 / 1.5)
        radius = rng.uniform(r_min, max(25.0, 2 * r_min))
        rate = np.full_like(times, rng.choice([-1, 1]) * speed / radius)
    elif kind == WANDER:  # turns of 45-180° (either way) every 1-3 s, each over 0.6 s
        rate = np.zeros_like(times)
        t_turn = times[0] + rng.uniform(0.5, 2.0)
        while t_turn < times[-1]:
            angle = rng.choice([-1, 1]) * np.deg2rad(rng.uniform(45, 180))
            s = np.clip((times - t_turn) / 0.6, 0, 1)
            rate += np.where((s > 0) & (s < 1), angle / 0.6 * 2 * np.sin(np.pi * s) ** 2, 0.0)
            t_turn += rng.uniform(1.0, 3.0)
    else:  # one smooth turn of 60-120 degrees in the middle of the clip
        angle = rng.choice([-1, 1]) * np.deg2rad(rng.uniform(60, 120))
        t0, dur = times[0] + rng.uniform(0.3, 0.5) * T, max(3.0, 0.3 * T)
        s = np.clip((times - t0) / dur, 0, 1)
        rate = np.where((s > 0) & (s < 1), angle / dur * 2 * np.sin(np.pi * s) ** 2, 0.0)
    dt = np.diff(times, prepend=times[0])
    heading = h0 + np.cumsum(rate * dt)
    v = speed * np.stack([np.cos(heading), np.sin(heading)], -1)     # (T, 2)
    pos = np.cumsum(v * dt[:, None], axis=0)
    return pos, heading


# ---------------------------------------------------------------- procedural bodies
def _proportions(H: float) -> dict[str, float]:
    return dict(hip_z=0.53 * H, thigh=0.245 * H, shin=0.245 * H, ankle=0.045 * H, shoulder_z=0.815 * H,
                neck_z=0.86 * H, head_top=H, half_sh=0.115 * H, half_hip=0.055 * H,
                upper_arm=0.17 * H, forearm=0.155 * H)


def _limb(start, a1, a2, l1, l2, side_axis):
    """Two-segment limb in the sagittal plane: angles from straight down (positive = forward)."""
    d1 = np.stack([np.sin(a1), np.zeros_like(a1), -np.cos(a1)], -1)
    d2 = np.stack([np.sin(a2), np.zeros_like(a2), -np.cos(a2)], -1)
    mid = start + l1 * d1
    return mid, mid + l2 * d2


def procedural_local(kind: str, times: np.ndarray, H: float, speed: float, rng: np.random.Generator):
    """Body joints (T, 16, 3) in the body frame (x forward, y left, z up, root at the origin
    on the ground) and a yaw offset (T,) for turning in place."""
    p = _proportions(H)
    T = len(times)
    yaw = np.zeros(T)
    lift = np.zeros(T)
    crouch = np.zeros(T)
    gesture = np.zeros((T, 2))                                       # arm raise (l, r) radians
    arm_fwd = None                                                   # arms held forward (rad)
    if kind in ("walk", "run"):
        cadence = (0.8 + 0.25 * speed) if kind == "walk" else (1.2 + 0.12 * speed)   # cycles / s
        ph = 2 * np.pi * cadence * times + rng.uniform(0, 2 * np.pi)
        amp_leg = np.deg2rad(22 + 4 * speed) if kind == "walk" else np.deg2rad(35)
        knee_amp = np.deg2rad(45) if kind == "walk" else np.deg2rad(85)
        arm_amp = np.deg2rad(18) if kind == "walk" else np.deg2rad(35)
        elbow = np.deg2rad(15) if kind == "walk" else np.deg2rad(80)
        if kind == "run":
            lift = 0.03 * H * np.abs(np.sin(ph))
    else:
        ph = np.zeros(T)
        amp_leg = knee_amp = arm_amp = 0.0
        elbow = np.deg2rad(10)
    if kind == "stand_turn":  # turns back and forth smoothly
        total = rng.choice([-1, 1]) * np.deg2rad(rng.uniform(90, 270))
        dur = max(times[-1] - times[0], 1e-6)
        s = (times - times[0]) / dur
        yaw = total * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    elif kind == "jump":
        period = rng.uniform(1.0, 1.6)
        s = ((times + rng.uniform(0, period)) % period) / period     # 0..1 per jump
        flight = (s > 0.45) & (s < 0.8)
        u = np.clip((s - 0.45) / 0.35, 0, 1)
        lift = np.where(flight, 0.18 * H * 4 * u * (1 - u), 0.0)
        crouch = np.where(s <= 0.45, np.sin(np.pi * s / 0.45) ** 2, 0.0)
        gesture[:] = (crouch * 0.6 + flight * 1.8)[:, None]
    elif kind == "gesture":
        f = rng.uniform(0.6, 1.5)
        which = rng.integers(0, 3)                                   # left, right or both arms wave
        wave = np.deg2rad(rng.uniform(110, 160)) + np.deg2rad(30) * np.sin(2 * np.pi * f * times)
        rest = np.deg2rad(8)
        gesture[:, 0] = wave if which in (0, 2) else rest
        gesture[:, 1] = wave if which in (1, 2) else rest
    elif kind == "ride":  # knees bent 20-30°, bobbing slowly, arms forward to the handle
        crouch = rng.uniform(0.3, 0.42) + 0.06 * np.sin(2 * np.pi * rng.uniform(0.3, 0.8) * times + rng.uniform(0, 6.3))
        arm_fwd = np.deg2rad(rng.uniform(40, 70))
        elbow = np.deg2rad(30)
    body = np.zeros((T, 16, 3))
    knee_bend = np.deg2rad(70) * crouch
    for side, sgn, off in (("l", 1.0, 0.0), ("r", -1.0, np.pi)):
        a = amp_leg * np.sin(ph + off) + 0.5 * knee_bend
        swing = np.maximum(0.0, np.cos(ph + off)) if knee_amp else 0.0
        k = knee_amp * swing + np.deg2rad(5) + knee_bend
        hipj = np.stack([np.zeros(T), np.full(T, sgn * p["half_hip"]), np.full(T, p["hip_z"])], -1)
        knee, foot = _limb(hipj, a, a - k, p["thigh"], p["shin"], 1)
        body[:, L_HIPJ if side == "l" else R_HIPJ] = hipj
        body[:, 9 if side == "l" else 10] = knee
        body[:, 11 if side == "l" else 12] = foot
        # arm: sagittal swing opposite to the leg, raised sideways by the gesture angle
        b = -arm_amp * np.sin(ph + off)
        if arm_fwd is not None:
            b = b + arm_fwd
        raise_ = gesture[:, 0 if side == "l" else 1]
        sh = np.stack([np.zeros(T), np.full(T, sgn * p["half_sh"]), np.full(T, p["shoulder_z"])], -1)
        up_dir = np.stack([np.sin(b) * np.cos(raise_), sgn * np.sin(raise_), -np.cos(b) * np.cos(raise_)], -1)
        elb = sh + p["upper_arm"] * up_dir
        fa = b + elbow
        fore_dir = np.stack([np.sin(fa) * np.cos(raise_), sgn * np.sin(raise_) * np.cos(elbow),
                             -np.cos(fa) * np.cos(raise_) + np.sin(raise_) * np.sin(elbow) * 0.5], -1)
        fore_dir /= np.linalg.norm(fore_dir, axis=-1, keepdims=True)
        body[:, 5 if side == "l" else 6] = elb
        body[:, 7 if side == "l" else 8] = elb + p["forearm"] * fore_dir
        body[:, 3 if side == "l" else 4] = sh
    body[:, NECK] = [0, 0, p["neck_z"]]
    body[:, 0] = [0.0, 0.0, p["head_top"]]
    # crouch lowers the upper body with the bent knees; feet stay on the ground
    low = body[:, [11, 12], 2].min(axis=1) - p["ankle"]               # (T,)
    body[..., 2] -= low[:, None]
    body[:, [11, 12], 2] = np.maximum(body[:, [11, 12], 2], p["ankle"])
    body[..., 2] += lift[:, None]
    body[:, 2] = 0.5 * (body[:, L_HIPJ] + body[:, R_HIPJ])
    body[:, 1] = nose_point(body, H)
    return body, yaw


def _place(local: np.ndarray, pos2: np.ndarray, heading: np.ndarray) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    R = np.zeros((len(heading), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    world = np.einsum("tij,tkj->tki", R, local)
    world[..., :2] += pos2[:, None, :]
    return world


def procedural_motion(rng: np.random.Generator, times: np.ndarray, height: float, kind: str,
                      path: str | None = None, speed: float | None = None,
                      speeds: dict | None = None) -> SubjectMotion:
    """A procedural motion of `kind` (PROCEDURAL_MOTIONS + EXTRA_MOTIONS) on a root path; `speed` m/s,
    else uniform in `speeds[kind]` (default `SPEEDS`)."""
    if kind not in PROCEDURAL_MOTIONS + EXTRA_MOTIONS:
        raise SynthConfigError(f"unknown procedural motion {kind!r}; known: "
                               f"{', '.join(PROCEDURAL_MOTIONS + EXTRA_MOTIONS)}")
    if speed is None:
        ranges = {**SPEEDS, **(speeds or {})}
        # every SPEEDS range is drawn, whatever the kind (the random stream of existing clips stays)
        drawn = {k: rng.uniform(*ranges[k]) for k in SPEEDS}
        if kind in EXTRA_MOTIONS:
            if kind not in ranges:
                raise SynthConfigError(f"motion {kind!r} needs a speed range: motions.speeds.{kind}: [lo, hi] m/s")
            drawn[kind] = rng.uniform(*ranges[kind])
        speed = drawn.get(kind, 0.0)
    # a fast rider keeps to wide curves (a 60-120° turn in 3 s is beyond a drone's acceleration)
    path = path or str(rng.choice(PATH_KINDS if kind not in EXTRA_MOTIONS else PATH_KINDS[:2]))
    local, yaw = procedural_local(kind, times, height, speed, rng)
    pos2, heading = root_path(rng, times, speed, path)
    body = _place(local, pos2, heading + yaw)
    return SubjectMotion(times, body, body[:, 2].copy(), height, f"{kind}/{path}")


def procedural_on_path(rng: np.random.Generator, times: np.ndarray, height: float, kind: str, speed: float,
                       pos2: np.ndarray, heading: np.ndarray) -> SubjectMotion:
    """A procedural motion of `kind` at `speed` m/s on a given root path: positions (T, 2), heading (T,)
    (another person walking beside the subject)."""
    local, yaw = procedural_local(kind, times, height, speed, rng)
    body = _place(local, pos2, heading + yaw)
    return SubjectMotion(times, body, body[:, 2].copy(), height, f"{kind}/given")


# ---------------------------------------------------------------- BVH motions re-rooted on a path
def bvh_motion(rng: np.random.Generator, times: np.ndarray, height: float, bvh_path: str,
               path: str | None = None, aliases: dict | None = None, up_axis: str = "auto") -> SubjectMotion:
    """A BVH motion, its own root path and heading replaced by a generated path at the BVH's mean
    horizontal speed (so the feet do not slide); looped with a short cross-fade when too short.
    An implausible motion (see `bvh.bvh_body`) raises `BvhError` naming the file and the check."""
    bvh = load_bvh(bvh_path)
    body = bvh_body(bvh, height, aliases, up_axis)                   # (F, 16, 3)
    F, dt = body.shape[0], bvh.frame_time
    root2 = body[:, 2, :2]
    sh = body[:, 3] - body[:, 4]
    fwd = np.cross(sh, np.array([0.0, 0.0, 1.0]))[:, :2]
    head = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    head_s = smooth(head, 0.5 / dt)                                   # keep the natural sway
    c, s = np.cos(-head_s), np.sin(-head_s)
    rel = body.copy()
    rel[..., :2] -= root2[:, None, :]
    x, y = rel[..., 0].copy(), rel[..., 1].copy()
    rel[..., 0], rel[..., 1] = c[:, None] * x - s[:, None] * y, s[:, None] * x + c[:, None] * y
    rel[..., 2] -= rel[:, [11, 12], 2].min() - 0.045 * height          # ankles just above the ground
    step = np.linalg.norm(np.diff(smooth(root2, 0.5 / dt), axis=0), axis=1)
    speed = float(step.sum() / (F * dt))
    # loop the local pose with a cross-fade of 0.3 s
    dur = F * dt
    fade = min(0.3, 0.25 * dur)
    tt = (times - times[0]) % max(dur - fade, dt)
    idx = tt / dt
    pose = _interp(rel, idx)
    over = tt < fade
    if (times[-1] - times[0]) > dur - fade and np.any(over):
        w = (tt[over] / fade)[:, None, None]
        tail = _interp(rel, idx[over] + (dur - fade) / dt)
        looped = times - times[0] >= dur - fade
        sel = np.where(over)[0]
        sel_l = looped[sel]
        pose[sel[sel_l]] = (w * pose[sel] + (1 - w) * tail)[sel_l]
    path = path or str(rng.choice(PATH_KINDS))
    pos2, heading = root_path(rng, times, speed, path)
    world = _place(pose, pos2, heading)
    world[:, 1] = nose_point(world, height)
    name = bvh_path.rsplit("/", 1)[-1].rsplit(".", 1)[0]
    root = world[:, 2].copy()
    return SubjectMotion(times, world, root, height, f"bvh:{name}/{path}")


def _interp(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    i0 = np.clip(np.floor(idx).astype(int), 0, len(x) - 1)
    i1 = np.clip(i0 + 1, 0, len(x) - 1)
    w = (idx - np.floor(idx))[:, None, None]
    return (1 - w) * x[i0] + w * x[i1]


assert len(BODY_NAMES) == 16
