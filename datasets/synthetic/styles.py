"""Camera trajectories of the five basic styles (thesis §4: fly-by, fly-through, follow, orbiting,
super-dolly), their mixes and a random-motion baseline, with drone-limit checks.

Every style is a function `(rng, ref, i0, start, limits, v0, fr) -> (positions (T, 3), R_c2w (T, 3, 3))`
of a `SubjectRef` (smoothed subject centre and heading), its distances and heights scaled by the clip's
`Framing` `fr` (the ranges below at NO_FRAMING). It is valid from frame `i0`; when `start` is
given (mixed clips) the style starts from that camera position. Mixed clips blend consecutive
styles over a transition window in polar coordinates around the subject (so the camera goes round
the subject, never through it) with a smoothstep weight: position and velocity stay continuous.

The geometric test of each style, restating the parameters below with the slack a flown camera needs,
lives in `style_tests.py` (shared with the flight score, eval/flight/score.py); change a style's
parameters here and its thresholds there together (tests/datasets/synthetic/test_styles.py checks that
every style's clips pass their own test and fail the others'). A path that fails its own test (a
mixed one: any segment's) is drawn again (`check_style_shape`), so a label always meets its style's definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mimicam.datasets.geometry import (
    HEADING_SMOOTH_S,
    HOVER_STYLE,
    NON_STYLES,
    RANDOM_STYLE,
    STYLE_IDS,
    look_at,
    rotation_exp,
    rotation_log,
)
from mimicam.datasets.synthetic.errors import SynthConfigError, TrajectoryError
from mimicam.datasets.synthetic.motion import SubjectMotion, smooth
from mimicam.datasets.synthetic.style_tests import (
    segment_frames,
    style_passes,
    style_verdicts,
    subject_frame_path,
)

RANDOM_STYLE_ID = -1  # the style id of every camera of `geometry.NON_STYLES`


@dataclass
class Limits:
    """Drone limits. `fly_through_distance` < `safety_distance` lets fly-through pass closer."""

    v_max: float = 8.0               # m/s
    a_max: float = 4.0               # m/s^2
    safety_distance: float = 2.0     # m from the skeleton centre
    fly_through_distance: float | None = None   # None: same as safety_distance
    min_height: float = 0.5          # m above the ground
    tolerance: float = 0.05          # relative slack of the checks (finite differences)

    def __post_init__(self):
        if not (self.v_max > 0 and self.a_max > 0):
            raise SynthConfigError(f"impossible drone limits: v_max={self.v_max}, a_max={self.a_max} must be > 0")
        if self.safety_distance < 0 or self.min_height < 0:
            raise SynthConfigError(f"safety_distance={self.safety_distance} and min_height={self.min_height} must be >= 0")
        if self.v_max < 1.0 or self.a_max < 0.5:
            raise SynthConfigError(f"drone limits too tight to film a moving person: v_max={self.v_max} m/s "
                                   f"(need >= 1), a_max={self.a_max} m/s^2 (need >= 0.5)")
        if self.fly_through_distance is None:
            self.fly_through_distance = self.safety_distance


@dataclass(frozen=True)
class Framing:
    """Scale of a clip's camera geometry against the styles' own ranges (3.5-8 m out, 1.2-6 m up):
    distances (radii, offsets, look-ahead) times `distance`, camera heights times `altitude`, at most
    `max_altitude` m; pass speeds times sqrt(`distance`) (a farther pass needs more relative motion to
    swing the view as much, and gets it within the drone's speed). (1, 1): the styles as they are."""

    distance: float = 1.0
    altitude: float = 1.0
    max_altitude: float = float("inf")

    def d(self, x):
        return x * self.distance

    def h(self, x):
        return min(x * self.altitude, self.max_altitude)

    def v(self, x):
        return x * np.sqrt(self.distance)


NO_FRAMING = Framing()
#: m: median camera-to-subject-centre distance of each style's clips at NO_FRAMING (measured over 30
#: 12 s walks each; the passes are far at their ends)
NOMINAL_DISTANCE = {"fly-by": 13.4, "fly-through": 13.3, "follow": 6.6, "orbiting": 6.7, "super-dolly": 6.2,
                    "random": 7.7, "hover": 7.0}


@dataclass
class SubjectRef:
    """What the camera tracks: smoothed skeleton centre, heading and speed."""

    times: np.ndarray        # (T,)
    centre: np.ndarray       # (T, 3) raw skeleton centre
    smooth: np.ndarray       # (T, 3) smoothed centre
    heading: np.ndarray      # (T,) smoothed heading (rad, unwrapped)
    speed: np.ndarray        # (T,) m/s

    @property
    def dt(self) -> float:
        return float(self.times[1] - self.times[0]) if len(self.times) > 1 else 1.0

    def fwd(self, i=slice(None)) -> np.ndarray:
        h = self.heading[i]
        return np.stack([np.cos(h), np.sin(h), np.zeros_like(h)], -1)


def subject_ref(motion: SubjectMotion) -> SubjectRef:
    """Smoothed reference of a subject motion (heading from the velocity when moving, from the
    shoulders when standing)."""
    t = motion.times
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    c = motion.centre()
    cs = smooth(c, 0.4 / dt)
    vel = np.gradient(cs, dt, axis=0) if len(t) > 1 else np.zeros_like(cs)
    speed = np.linalg.norm(vel[:, :2], axis=1)
    sh = motion.body[:, 3] - motion.body[:, 4]
    body_fwd = np.cross(sh, np.array([0.0, 0.0, 1.0]))[:, :2]
    body_fwd /= np.maximum(np.linalg.norm(body_fwd, axis=1, keepdims=True), 1e-9)
    vdir = vel[:, :2] / np.maximum(speed[:, None], 1e-9)
    w = np.clip((speed - 0.3) / 0.4, 0, 1)[:, None]
    f = smooth(w * vdir + (1 - w) * body_fwd, HEADING_SMOOTH_S / dt)
    heading = np.unwrap(np.arctan2(f[:, 1], f[:, 0]))
    return SubjectRef(t, c, cs, heading, speed)


def _look(P: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Vectorised `geometry.look_at`: R_c2w (T, 3, 3) of cameras at P (T, 3) looking at target."""
    z = target - P
    z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12)
    x = np.stack([z[:, 1], -z[:, 0], np.zeros(len(z))], 1)          # z × up
    bad = np.linalg.norm(x, axis=1) < 1e-9
    if bad.any():
        x[bad] = np.array([look_at(p, q)[:, 0] for p, q in zip(P[bad], target[bad])])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _polar(rel):
    return np.hypot(rel[..., 0], rel[..., 1]), np.arctan2(rel[..., 1], rel[..., 0])


def _target(ref: SubjectRef) -> np.ndarray:
    return ref.smooth


# ---------------------------------------------------------------- the five styles
def orbiting(rng, ref: SubjectRef, i0: int, start, limits: Limits, v0=None, fr: Framing = NO_FRAMING):
    t = ref.times - ref.times[i0]
    T = max(ref.times[-1] - ref.times[i0], ref.dt)
    centre = ref.smooth
    if start is None:
        r, phi0, h = fr.d(rng.uniform(3.5, 8.0)), rng.uniform(-np.pi, np.pi), fr.h(rng.uniform(1.5, 5.0))
    else:
        r, phi0 = _polar(start - centre[i0])
        r, h = float(np.clip(r, limits.safety_distance + 1.0, fr.d(12.0))), float(start[2])
    sweep = np.deg2rad(rng.uniform(110, 300))
    v_room = max(limits.v_max * 0.8 - ref.speed.max(), 0.5)
    sign = rng.choice([-1, 1])
    w_abs = sweep / T
    if start is not None and v0 is not None:  # keep turning the way the camera already moves
        rel = start - centre[i0]
        tang = np.array([-rel[1], rel[0], 0.0]) / max(np.hypot(rel[0], rel[1]), 1e-9)
        vt = float(np.dot(v0 - np.gradient(centre, ref.dt, axis=0)[i0], tang))
        sign = 1 if vt >= 0 else -1
        w_abs = max(w_abs, abs(vt) / r)
    need = np.deg2rad(100) / T                   # sweep at least 100° over the style's frames
    if min(w_abs, v_room / r, np.sqrt(limits.a_max * 0.5 / r)) < need and start is None:
        r = float(max(limits.safety_distance + 1.0, min(r, v_room / need, limits.a_max * 0.5 / need ** 2)))
    omega = min(w_abs, v_room / r, np.sqrt(limits.a_max * 0.5 / r)) * sign
    phi = phi0 + omega * t
    P = centre.copy()
    P[:, 0] += r * np.cos(phi)
    P[:, 1] += r * np.sin(phi)
    P[:, 2] = h
    return P, _look(P, _target(ref))


def follow(rng, ref: SubjectRef, i0: int, start, limits: Limits, v0=None, fr: Framing = NO_FRAMING):
    base = ref.smooth
    if start is None:
        d = fr.d(rng.uniform(3.5, 8.0))
        side = np.deg2rad(rng.uniform(-80, 80))      # 0 = right behind, ±90° = beside
        h = fr.h(rng.uniform(1.2, 5.0))
    else:
        rel = start - base[i0]
        d, ang = _polar(rel)
        side = float(np.angle(np.exp(1j * (ang - ref.heading[i0] - np.pi))))
        side = float(np.clip(side, -np.deg2rad(100), np.deg2rad(100)))
        d, h = float(np.clip(d, limits.safety_distance + 1.0, fr.d(12.0))), float(start[2])
    ang = ref.heading + np.pi + side
    P = base.copy()
    P[:, 0] += d * np.cos(ang)
    P[:, 1] += d * np.sin(ang)
    P[:, 2] = h
    return P, _look(P, _target(ref))


def super_dolly(rng, ref: SubjectRef, i0: int, start, limits: Limits, v0=None, fr: Framing = NO_FRAMING):
    t = ref.times - ref.times[i0]
    base = ref.smooth
    moving = np.median(ref.speed) > 0.8
    lead = rng.uniform(0.0, 0.3) if moving else rng.uniform(0.8, 1.5)   # m/s of extra retreat
    side = np.deg2rad(rng.uniform(-30, 30))
    if start is None:
        d0 = fr.d(rng.uniform(3.5, 7.0))
        h = fr.h(rng.uniform(1.2, 4.0))
    else:
        d0, ang = _polar(start - base[i0])
        side0 = float(np.angle(np.exp(1j * (ang - ref.heading[i0]))))
        d0, h = float(np.clip(d0, limits.safety_distance + 1.0, fr.d(10.0))), float(start[2])
    d = d0 + lead * np.maximum(t, 0)
    # a standing subject: retreat along a fixed direction rather than swinging with its body
    ang = (ref.heading if moving else np.full_like(ref.heading, ref.heading[i0])) + side
    if start is not None:  # swing round to the front within the limits, then lead
        side = float(np.clip(side0, -np.deg2rad(30), np.deg2rad(30)))
        side0 = side + np.angle(np.exp(1j * (side0 - side)))
        arc = abs(side0 - side) * d0
        tau = max(1.0, 1.5 * arc / (0.35 * limits.v_max), np.sqrt(6 * arc / (0.35 * limits.a_max)))
        sw = side0 + (side - side0) * _smooth01(t / tau)
        ang = (ref.heading if moving else np.full_like(ref.heading, ref.heading[i0])) + sw
    P = base.copy()
    P[:, 0] += d * np.cos(ang)
    P[:, 1] += d * np.sin(ang)
    P[:, 2] = h
    return P, _look(P, _target(ref))


def _smooth01(x):
    x = np.clip(x, 0, 1)
    return x * x * (3 - 2 * x)


def _pass_line(rng, ref: SubjectRef, i0: int, start, offset: float, speed: float, height: float, v0=None,
               v_max: float = 8.0):
    """Straight constant-velocity line that passes the subject at horizontal distance `offset`.
    The pass is planned in the subject's moving frame: the camera velocity is the subject's mean
    velocity plus a relative velocity `speed` * w, so the subject approaches along w (the returned
    unit direction, which fly-through looks along). Returns (positions (T, 3), w (2,), crossing time)."""
    t = ref.times
    n_left = len(t) - 1 - i0
    vs = (ref.smooth[-1, :2] - ref.smooth[i0, :2]) / max(t[-1] - t[i0], ref.dt)   # mean subject velocity
    if start is None:
        ic = i0 + int(rng.uniform(0.55, 0.8) * n_left)
        for _ in range(20):
            ang = rng.uniform(-np.pi, np.pi)
            w = np.array([np.cos(ang), np.sin(ang)])
            vc = vs + speed * w
            if np.linalg.norm(vc) <= 0.85 * v_max:
                break
        else:
            w, vc = -vs / max(np.linalg.norm(vs), 1e-9), vs * 0.0 + (-vs / max(np.linalg.norm(vs), 1e-9)) * speed + vs
        n = np.array([-w[1], w[0]]) * rng.choice([-1, 1])
        p_c = ref.smooth[ic, :2] + offset * n
        P2 = p_c + (t - t[ic])[:, None] * vc
        z = np.full(len(t), height)
        return np.concatenate([P2, z[:, None]], 1), w, t[ic]
    s0 = np.asarray(start[:2], float)
    best = None
    for ic in range(i0 + max(2, int(round(1.0 / ref.dt))), len(t)):
        q = ref.smooth[ic, :2]
        d = q - s0
        if np.linalg.norm(d) < 1e-6:
            continue
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        for side in (-1, 1):
            vc = (q + side * offset * nrm - s0) / (t[ic] - t[i0])
            sp = np.linalg.norm(vc)
            cost = (np.linalg.norm(vc - v0[:2]) if v0 is not None else 0.0) + 10.0 * max(0.0, sp - 0.8 * v_max) \
                + 5.0 * max(0.0, 1.0 - sp)
            if best is None or cost < best[0]:
                best = (cost, vc, ic)
    if best is None:
        vc, ic = (v0[:2] if v0 is not None else np.array([1.0, 0.0])), len(t) - 1
    else:
        _, vc, ic = best
    rel = vc - vs
    w = rel / max(np.linalg.norm(rel), 1e-9)
    P2 = s0 + (t - t[i0])[:, None] * vc
    z = np.full(len(t), float(start[2]))
    return np.concatenate([P2, z[:, None]], 1), w, t[ic]


def fly_by(rng, ref: SubjectRef, i0: int, start, limits: Limits, v0=None, fr: Framing = NO_FRAMING):
    offset = fr.d(rng.uniform(max(3.0, limits.safety_distance + 1.0), 8.0))
    speed = min(fr.v(rng.uniform(2.0, min(6.0, limits.v_max * 0.9))), limits.v_max * 0.9)
    P, _, _ = _pass_line(rng, ref, i0, start, offset, speed, fr.h(rng.uniform(1.5, 6.0)), v0, limits.v_max)
    return P, _look(P, _target(ref))


def fly_through(rng, ref: SubjectRef, i0: int, start, limits: Limits, v0=None, fr: Framing = NO_FRAMING):
    clear = limits.fly_through_distance
    offset = rng.uniform(0.0, 1.0)
    # height so that the 3D distance to the skeleton centre stays above the allowed clearance
    zc = float(ref.smooth[:, 2].mean())
    h_min = zc + np.sqrt(max(clear ** 2 - offset ** 2, 0.0)) + 0.3
    height = max(fr.h(rng.uniform(max(h_min, 2.0), max(h_min, 2.0) + 3.0)), h_min)
    speed = min(fr.v(rng.uniform(2.0, min(6.0, limits.v_max * 0.9))), limits.v_max * 0.9)
    if start is not None and start[2] < h_min:
        start = np.array([start[0], start[1], h_min])
    P, u, _ = _pass_line(rng, ref, i0, start, offset, speed, height, v0, limits.v_max)
    yaw = np.arctan2(u[1], u[0])
    # look down at where the subject is half-way to the crossing
    ahead = float(np.clip(0.5 * np.linalg.norm(P[i0, :2] - ref.smooth[i0, :2]), fr.d(4.0), fr.d(12.0)))
    pitch = -np.arctan2(P[i0, 2] - zc, ahead)
    from mimicam.datasets.geometry import yaw_pitch_to_R
    R = np.broadcast_to(yaw_pitch_to_R(yaw, pitch), (len(P), 3, 3)).copy()
    return P, R


def random_motion(rng, ref: SubjectRef, i0: int, start, limits: Limits, v0=None, fr: Framing = NO_FRAMING):
    """Baseline: smooth random waypoints around the subject (polar), loosely framing it."""
    from scipy.interpolate import CubicSpline

    t = ref.times
    T = max(t[-1] - t[i0], ref.dt)
    n = max(3, int(np.ceil(T / 2.5)) + 1)
    tk = np.linspace(t[i0], t[-1], n)
    rho = rng.uniform(limits.safety_distance + 1.5, fr.d(10.0), n)
    phi = rng.uniform(-np.pi, np.pi) + np.cumsum(rng.uniform(-0.7, 0.7, n))
    z = np.minimum(rng.uniform(1.2, 6.0, n) * fr.altitude, fr.max_altitude)
    sp = CubicSpline(tk, np.stack([rho, phi, z], 1), bc_type="clamped")
    q = sp(np.clip(t, tk[0], tk[-1]))
    base = smooth(ref.smooth, 1.0 / ref.dt)
    P = base.copy()
    P[:, 0] += q[:, 0] * np.cos(q[:, 1])
    P[:, 1] += q[:, 0] * np.sin(q[:, 1])
    P[:, 2] = q[:, 2]
    jitter = smooth(rng.normal(0, 1.0, (len(t), 3)), 1.0 / ref.dt)
    jitter *= 0.8 / max(np.abs(jitter).max(), 1e-9)
    return P, _look(P, _target(ref) + jitter)


def hover(rng, ref: SubjectRef, i0: int, start, limits: Limits, v0=None, fr: Framing = NO_FRAMING):
    """No style: the drone hovers 4-10 m out, 2-8 m up, drifting slowly (0.1-0.5 m/s, a smooth random
    walk) and trailing a fraction (0-0.4) of the subject's displacement (smoothed over ~3 s); it pans
    after the subject late and only part of the way (a causal lag of 1-3 s, 0-60 % of the subject's
    move from the middle of its path), so the subject moves about the frame as in a hovering shot."""
    t = ref.times
    if start is None:
        d, phi = fr.d(rng.uniform(4.0, 10.0)), rng.uniform(-np.pi, np.pi)
        P0 = ref.smooth[i0] + np.array([d * np.cos(phi), d * np.sin(phi), 0.0])
        P0[2] = fr.h(rng.uniform(2.0, 8.0))
    else:
        P0 = np.asarray(start, float)
    drift = smooth(rng.normal(0, 1, (len(t), 3)), 2.0 / ref.dt)
    drift[:, 2] *= 0.3
    vel = np.gradient(drift, ref.dt, axis=0)
    drift *= rng.uniform(0.1, 0.5) / max(float(np.linalg.norm(vel, axis=1).max()), 1e-9)
    lagged = smooth(ref.smooth, 3.0 / ref.dt)
    trail = rng.uniform(0.0, 0.4) * (lagged - lagged[i0])
    trail[:, 2] = 0.0
    P = P0 + drift - drift[i0] + trail
    alpha = 1.0 - np.exp(-ref.dt / rng.uniform(1.0, 3.0))   # the pan's causal lag (first-order filter)
    aim = ref.smooth.copy()
    for i in range(i0 + 1, len(t)):
        aim[i] = aim[i - 1] + alpha * (ref.smooth[i] - aim[i - 1])
    mid = ref.smooth[i0:].mean(0)
    aim = mid + rng.uniform(0.0, 0.6) * (aim - mid)
    return P, _look(P, aim)


STYLE_FUNCTIONS = {"fly-by": fly_by, "fly-through": fly_through, "follow": follow, "orbiting": orbiting,
                   "super-dolly": super_dolly, RANDOM_STYLE: random_motion, HOVER_STYLE: hover}


def style_index(name: str) -> int:
    if name in NON_STYLES:
        return RANDOM_STYLE_ID
    if name not in STYLE_IDS:
        raise SynthConfigError(f"unknown style {name!r}; known styles: {', '.join(STYLE_FUNCTIONS)}")
    return STYLE_IDS[name]


# ---------------------------------------------------------------- clips: one style or a mix
@dataclass
class CameraTrajectory:
    times: np.ndarray        # (T,)
    positions: np.ndarray    # (T, 3) camera centre, world
    R_c2w: np.ndarray        # (T, 3, 3)
    style: np.ndarray        # (T,) int64 per-frame style id
    styles: list[str]
    segments: list[dict] = field(default_factory=list)


def _smoothstep(x):
    """Smootherstep: zero first and second derivatives at both ends (continuous acceleration)."""
    x = np.clip(x, 0, 1)
    return x * x * x * (x * (6 * x - 15) + 10)


def _blend(ref: SubjectRef, Pa, Ra, Pb, Rb, w, clearance: float):
    """Blend two trajectories with weights w (T,): positions relative to the subject, pushed smoothly
    out of a sphere of radius `clearance` during the transition (so the blend never cuts through
    the subject); rotations along the geodesic."""
    base = ref.smooth
    rel = (1 - w)[:, None] * (Pa - base) + w[:, None] * (Pb - base)
    r = np.linalg.norm(rel, axis=1)
    push = np.sqrt(r * r + clearance * clearance) / np.maximum(r, 1e-9) - 1.0
    rel *= (1.0 + 4 * w * (1 - w) * push)[:, None]
    P = base + rel
    dR = rotation_log(np.einsum("tji,tjk->tik", Ra, Rb))            # Ra^T Rb
    R = Ra @ rotation_exp(dR * w[:, None])
    return P, R


def make_trajectory(rng: np.random.Generator, ref: SubjectRef, styles: list[str], limits: Limits,
                    transition: float = 1.5, tries: int = 12, framing: Framing = NO_FRAMING,
                    no_style: bool = False) -> CameraTrajectory:
    """Camera trajectory of one style or a mix of 2-3 styles (consecutive, random boundaries) at
    `framing`, checked against the limits; raises `TrajectoryError` when no try satisfies them.
    `no_style` (a camera of `NON_STYLES`): a path that passes any of the five geometric tests is drawn
    again, so a clip of no style is none of the five by their definition."""
    for s in styles:
        style_index(s)
    if not styles:
        raise SynthConfigError("a clip needs at least one style")
    last = None
    for _ in range(tries):
        traj = _try_trajectory(rng, ref, styles, limits, transition, framing)
        problems = check_limits(traj, ref, limits) + check_style_shape(traj, ref)
        if no_style and not problems:
            problems = passes_a_style(traj, ref)
        if not problems:
            return traj
        last = problems
    raise TrajectoryError(f"no {'+'.join(styles)} trajectory within the limits after {tries} tries "
                          f"(last: {'; '.join(last)})")


def _try_trajectory(rng, ref, styles, limits, transition, framing) -> CameraTrajectory:
    T = len(ref.times)
    n = len(styles)
    if n == 1:
        bounds = [0, T]
    else:
        cuts = np.sort(rng.uniform(0.3, 0.7, n - 1)) if n == 2 else np.array([rng.uniform(0.25, 0.4), rng.uniform(0.6, 0.75)])
        bounds = [0] + [int(round(c * T)) for c in cuts] + [T]
    P, R = STYLE_FUNCTIONS[styles[0]](rng, ref, 0, None, limits, fr=framing)
    transitions: list[list[int]] = []
    for k in range(1, n):
        b = bounds[k]
        lo = b - bounds[k - 1] - 1                                   # window bounded by both segments
        hi = bounds[k + 1] - b - 1
        half = max(1, min(int(round(0.5 * transition / ref.dt)), lo, hi))
        for _ in range(3):  # lengthen the window until the blend is gentle enough for the limits
            i0 = b - half
            Pn, Rn = STYLE_FUNCTIONS[styles[k]](rng, ref, i0, P[i0], limits, np.gradient(P, ref.dt, axis=0)[i0],
                                                fr=framing)
            D = float(np.linalg.norm(Pn[i0:b + half] - P[i0:b + half], axis=1).max())
            # smootherstep over a window W: extra speed <= 1.9 D / W, extra acceleration <= 5.8 D / W^2
            win = max(transition, 1.9 * D / (0.3 * limits.v_max), np.sqrt(5.8 * D / (0.3 * limits.a_max)))
            want = int(round(0.5 * win / ref.dt))
            if want <= half or half >= min(lo, hi):
                break
            half = max(1, min(want, lo, hi))
        w = _smoothstep((np.arange(T) - i0) / (2 * half))
        P, R = _blend(ref, P, R, Pn, Rn, w, limits.safety_distance + 0.5)
        transitions.append([int(i0), int(min(i0 + 2 * half, T))])
    style = np.zeros(T, np.int64)
    segments = []
    for k, name in enumerate(styles):
        style[bounds[k]:bounds[k + 1]] = style_index(name)
        segments.append({"style": name, "style_id": style_index(name), "start": int(bounds[k]), "end": int(bounds[k + 1])})
        if k > 0:  # frames [a, b) blend the previous style into this one
            segments[-1]["transition"] = transitions[k - 1]
    return CameraTrajectory(ref.times.copy(), P, R, style, list(styles), segments)


def pure_frames(traj: CameraTrajectory, k: int) -> np.ndarray:
    """Frame indices of segment k outside the transition windows (pure style)."""
    seg = traj.segments[k]
    lo, hi = seg["start"], seg["end"]
    if "transition" in seg:
        lo = max(lo, seg["transition"][1])
    if k + 1 < len(traj.segments):
        hi = min(hi, traj.segments[k + 1]["transition"][0])
    return np.arange(lo, max(lo, hi))


def camera_yaw(R: np.ndarray) -> np.ndarray:
    """Unwrapped heading (rad) of the optical axis of R_c2w (T, 3, 3)."""
    return np.unwrap(np.arctan2(R[:, 1, 2], R[:, 0, 2]))


def check_style_shape(traj: CameraTrajectory, ref: SubjectRef) -> list[str]:
    """What a path labelled with styles must show (empty list = fine). A single-style clip: fly-by yaws
    >= 35°, orbiting sweeps >= 95°, and the style's own geometric test (style_tests.py, the flight
    score's) passes, so a clip labelled with a style is one by its definition (README: 9 of 110 clips
    were not before). A mixed clip: each segment passes its style's test as the flight score judges a
    segment (`segment_frames`, amounts scaled by its share); before, 0.46-0.92 of the segments of a 6 s
    flight demo did, by combination (README)."""
    if len(traj.segments) > 1:
        return _mixed_segment_problems(traj, ref)
    if not traj.segments:
        return []
    name = traj.segments[0]["style"]
    if name not in STYLE_IDS:  # the random camera of the random-camera clips has no definition to meet
        return []
    passed, details = style_passes(name, subject_frame_path(ref.times, traj.positions, traj.R_c2w, ref))
    if not passed:
        return [f"{name} fails its geometric test ({_failed(details)})"]
    if name == "fly-by":
        yaw = np.ptp(camera_yaw(traj.R_c2w))
        if yaw < np.deg2rad(35):
            return [f"fly-by yaws only {np.rad2deg(yaw):.0f}°"]
    if name == "fly-through":  # the subject must be ahead (within ~30° of the axis) for a while
        d = ref.centre - traj.positions
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        ahead = np.einsum("ti,ti->t", d, traj.R_c2w[:, :, 2]) > np.cos(np.deg2rad(30))
        if ahead.mean() < 0.4:
            return [f"fly-through sees the subject in only {100 * ahead.mean():.0f}% of the frames"]
    if name == "orbiting":
        rel = traj.positions - ref.smooth
        a = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        sweep = abs(a[-1] - a[0])
        if sweep < np.deg2rad(95):
            return [f"orbit sweeps only {np.rad2deg(sweep):.0f}°"]
    return []


def passes_a_style(traj: CameraTrajectory, ref: SubjectRef) -> list[str]:
    """The styles whose geometric test the whole path passes, as problems of a path meant to have none."""
    verdicts = style_verdicts(subject_frame_path(ref.times, traj.positions, traj.R_c2w, ref))
    return [f"a {'+'.join(traj.styles)} path passes the {s} test" for s, ok in verdicts.items() if ok]


def _mixed_segment_problems(traj: CameraTrajectory, ref: SubjectRef) -> list[str]:
    """One line per segment of a mixed path that fails its style's test (check_style_shape)."""
    path = subject_frame_path(ref.times, traj.positions, traj.R_c2w, ref)
    out = []
    for k, seg in enumerate(traj.segments):
        if seg["style"] not in STYLE_IDS:
            continue
        passed, details = style_passes(seg["style"], path, segment_frames(traj.segments, k), len(path))
        if not passed:
            out.append(f"segment {k} ({seg['style']}) fails its geometric test ({_failed(details)})")
    return out


def _failed(details: dict) -> str:
    """The failed criteria of `style_tests.style_passes` details, comma-separated."""
    return ", ".join(k for k, d in details.items() if not d["ok"])


def check_limits(traj: CameraTrajectory, ref: SubjectRef, limits: Limits) -> list[str]:
    """Violations of the drone limits (empty list = fine)."""
    P, dt = traj.positions, ref.dt
    out = []
    tol = 1 + limits.tolerance
    if len(P) > 2:
        v = np.linalg.norm(np.gradient(P, dt, axis=0), axis=1)
        a = np.linalg.norm(np.diff(P, 2, axis=0), axis=1) / dt ** 2
        if v.max() > limits.v_max * tol:
            out.append(f"speed {v.max():.2f} > v_max {limits.v_max}")
        if a.max() > limits.a_max * tol:
            out.append(f"acceleration {a.max():.2f} > a_max {limits.a_max}")
    dist = np.linalg.norm(P - ref.centre, axis=1)
    ft = traj.style == STYLE_IDS["fly-through"]
    need = np.where(ft, limits.fly_through_distance, limits.safety_distance)
    if np.any(dist < need / tol):
        i = int(np.argmin(dist - need))
        out.append(f"distance {dist[i]:.2f} m to the subject < {need[i]} m at frame {i}")
    if P[:, 2].min() < limits.min_height:
        out.append(f"height {P[:, 2].min():.2f} < min_height {limits.min_height}")
    return out
