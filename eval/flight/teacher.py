"""The corrective DAgger label (issue #17): what the style's scripted camera does from the drone's own state.

The scene's scripted camera flies one path; once a policy has left it, that path's next motion (`horizon`
0) no longer says how to film from where the drone is, and rejoining it (`horizon` N) asks for jumps back
to a place the style does not need. The teacher re-plans the style from the drone's state at each
decision, as the renderer re-plans the next style of a mixed clip from where the previous one left the
camera (`styles.STYLE_FUNCTIONS` with a start and a velocity): a follow holds the drone's current offset
behind the subject, a super-dolly swings to the front and leads, a fly-by or fly-through takes the
straight pass closest to the drone's velocity and, once past the subject, goes on along it (a fly-through
holds its view). An orbit turns at the DEMO's rate, in the sense the drone already turns in (else the
demo's: an orbit's sense is drawn at random, README session 35), at its height, back to the radius where
its orbit began. The label is the 7-dim motion towards the re-planned path's next two decisions: ω and
direction from the drone's pose, size from the re-planned pose's view. README session 38: not kept.
"""

from __future__ import annotations

import numpy as np

from mimicam.datasets.labels import camera_motion_labels
from mimicam.datasets.synthetic.render import render_frame
from mimicam.datasets.synthetic.styles import STYLE_FUNCTIONS, _look, subject_ref

#: the radius an orbit teacher keeps: the drone's, within these metres of the subject's centre (the
#: renderer's orbits: 3.5-8 m, at most 12 when re-planned)
ORBIT_RADIUS = (3.0, 12.0)
#: seconds in which an orbit teacher's path returns to the orbit's radius
ORBIT_SETTLE_S = 1.0
#: m/s of tangential speed (relative to the subject) above which an orbit teacher keeps the drone's sense
ORBIT_SENSE_SPEED = 0.5


def _velocity_at(X: np.ndarray, k: int, dt: float) -> np.ndarray:
    """d X / dt at sample k of X (N, 3): central difference, one-sided at the ends (`np.gradient`'s, at one k)."""
    a, b = max(k - 1, 0), min(k + 1, len(X) - 1)
    return (X[b] - X[a]) / (max(b - a, 1) * dt)


def _segments(scene) -> list[dict]:
    """The scripted camera's segments (one covering the scene for a single style)."""
    return scene.expert.segments or [{"style": scene.styles[0], "start": 0, "end": scene.n_frames}]


def segment_style(scene, k: int) -> str:
    """The style of the scripted camera's segment holding frame k (the last one's after the end)."""
    segs = _segments(scene)
    return next((s["style"] for s in segs if s["start"] <= k < s["end"]), segs[-1]["style"])


def orbit_rate(scene) -> float:
    """Signed azimuth rate (rad/s) of the scene's scripted orbit (its orbiting segment; 0 without one)."""
    ref = subject_ref(scene.motion)
    seg = next((s for s in _segments(scene) if s["style"] == "orbiting"), None)
    if seg is None:
        return 0.0
    a, b = int(seg["start"]), int(seg["end"])
    rel = scene.expert.positions[a:b] - ref.smooth[a:b]
    phi = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    t = ref.times[a:b]
    return float(np.polyfit(t - t[0], phi, 1)[0]) if len(t) >= 2 else 0.0


def _orbit_path(ref, k: int, start: np.ndarray, v0: np.ndarray, rate: float, limits, radius: float | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    c = ref.smooth
    rel = start - c[k]
    lo = max(ORBIT_RADIUS[0], limits.safety_distance + 1.0)
    r_now = float(np.hypot(rel[0], rel[1]))
    r = float(np.clip(r_now if radius is None else radius, lo, ORBIT_RADIUS[1]))
    t = ref.times - ref.times[k]
    # back to the orbit's radius within about a second (a radius held wherever the drone is drifts away)
    rr = r + (r_now - r) * np.exp(-np.maximum(t, 0.0) / ORBIT_SETTLE_S)
    # within the drone's limits as the renderer's orbits are (speed room above the subject's, centripetal)
    v_room = max(limits.v_max * 0.8 - float(ref.speed.max()), 0.5)
    # the sense the drone already turns in (as the renderer re-plans an orbit), else the demo's
    tang = np.array([-rel[1], rel[0], 0.0]) / max(r_now, 1e-9)
    vt = float(np.dot(np.asarray(v0, float) - _velocity_at(c, k, ref.dt), tang))
    sense = np.sign(vt) if abs(vt) > ORBIT_SENSE_SPEED else np.sign(rate)
    w = float(sense * min(abs(rate), v_room / r, np.sqrt(limits.a_max * 0.5 / r)))
    phi = np.arctan2(rel[1], rel[0]) + w * t
    P = c.copy()
    P[:, 0] += rr * np.cos(phi)
    P[:, 1] += rr * np.sin(phi)
    P[:, 2] = start[2]
    return P, _look(P, c)


#: the styles that pass their subject on a straight line: once passed, the line goes on (a re-plan would turn back)
PASSES = ("fly-by", "fly-through")


def _passed(ref, k: int, start: np.ndarray, v0: np.ndarray) -> bool:
    """Whether the closest approach of the straight line at v0 (relative to the subject) is behind."""
    rel = (start - ref.smooth[k])[:2]
    vr = (v0 - _velocity_at(ref.smooth, k, ref.dt))[:2]
    return float(rel @ vr) >= 0.0


def _straight_on(ref, k: int, start: np.ndarray, R0: np.ndarray, v0: np.ndarray, style: str):
    """The pass continued: the line at v0; a fly-by keeps looking at the subject, a fly-through keeps its view."""
    P = start[None] + (ref.times - ref.times[k])[:, None] * v0[None]
    if style == "fly-through":
        return P, np.broadcast_to(R0, (len(P), 3, 3)).copy()
    return P, _look(P, ref.smooth)


def teacher_label(scene, ref, k: int, p: np.ndarray, R: np.ndarray, v0: np.ndarray, stride: int,
                  demo_rate: float, seed: int = 0, orbit_radius: float | None = None) -> np.ndarray:
    """The label (7,) of the drone at frame k of `scene` with pose p (3,), R (3, 3) and velocity v0 (3,):
    the style re-planned from there (`ref`: the scene's `subject_ref`), and the motion from the drone's pose
    along it at the next decision; NaN where the scene ends before the decision after next.
    `orbit_radius`: the radius an orbit keeps (the drone's where its orbit began; None: the drone's now)."""
    if k + 2 * stride >= scene.n_frames:
        return np.full(7, np.nan)
    limits = scene.spec.limits
    p, R, v0 = np.asarray(p, float), np.asarray(R, float), np.asarray(v0, float)
    style = segment_style(scene, k)
    if style == "orbiting":
        Pt, Rt = _orbit_path(ref, k, p, v0, demo_rate, limits, orbit_radius)
    elif style in PASSES and _passed(ref, k, p, v0):
        Pt, Rt = _straight_on(ref, k, p, R, v0, style)
    else:  # the same draws at every decision: the re-planned path does not jitter between them
        Pt, Rt = STYLE_FUNCTIONS[style](np.random.default_rng([int(seed), 17]), ref, int(k), p.copy(), limits, v0)
        if style == "fly-through":  # a fly-through does not turn: the drone's view is held along the pass
            Rt = np.broadcast_to(R, Rt.shape).copy()
    n1, n2 = k + stride, k + 2 * stride
    _, gt = render_frame(scene.world, scene.motion.body[n1], scene.K, Rt[n1], Pt[n1], scene.look, scene.size,
                         gt_only=True)
    h = float(gt.bbox_xywh[3])
    dt = stride / float(scene.fps)
    lab = camera_motion_labels(np.stack([R, Rt[n1], Rt[n2]]), np.stack([p, Pt[n1], Pt[n2]]),
                               np.array([0.0, dt, 2 * dt]), np.array([h, h, h]), scene.size[1])
    return lab[1]


def orbit_start_radius(scene, ref, positions: np.ndarray, k: int) -> float | None:
    """The drone's horizontal distance to the subject where the orbit segment holding frame k began."""
    seg = next((s for s in _segments(scene) if s["start"] <= k < s["end"] and s["style"] == "orbiting"), None)
    if seg is None:
        return None
    a = int(seg["start"])
    rel = np.asarray(positions, float)[a] - ref.smooth[a]
    return float(np.hypot(rel[0], rel[1]))


def teacher_labels(scene, positions: np.ndarray, R_c2w: np.ndarray, sampled, stride: int, demo_rate: float,
                   seed: int = 0) -> np.ndarray:
    """Corrective labels (D, 7) of a flight in `scene` (positions (N, 3), R_c2w (N, 3, 3)), one per decision
    frame of `sampled` (`teacher_label`, the velocity from the flown positions).
    `demo_rate`: the demo's signed orbit rate (rad/s, `orbit_rate` of the demo scene)."""
    ref = subject_ref(scene.motion)
    P, R = np.asarray(positions, float), np.asarray(R_c2w, float)
    out = np.full((len(sampled), 7), np.nan)
    for j, k in enumerate(np.asarray(sampled, int)):
        out[j] = teacher_label(scene, ref, int(k), P[k], R[k], _velocity_at(P, int(k), 1.0 / scene.fps), stride,
                               demo_rate, seed, orbit_start_radius(scene, ref, P, k))
    return out
