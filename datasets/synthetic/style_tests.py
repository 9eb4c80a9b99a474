"""Geometric tests of the five camera styles on a camera path relative to its subject: the one
definition shared by the renderer's own style checks (tests/datasets/synthetic/test_styles.py) and the
closed-loop flight score (eval/flight/score.py `style_success`).

Each test restates how datasets/synthetic/styles.py makes the style, with the slack a flown (not
scripted) camera needs. Every threshold is a field of `StyleThresholds` (defaults `THRESHOLDS`), with
the renderer value it relaxes and why. `style_passes(style, path)` -> (passed, {criterion: value, op,
threshold, ok}):

- orbiting (renderer: the world azimuth about the subject's smoothed centre turns at a constant rate,
  110-300° asked and >= 95° enforced by `check_style_shape`, at a constant horizontal radius and
  height): the azimuth sweeps >= 90° end to end, and >= 60° measured from the subject's direction of
  travel (`travel_heading`, world-fixed while it stands), at a horizontal radius within 25 %. The
  second sweep keeps a follow shot of a subject walking a curve (its world azimuth sweeps too, up to
  ~110° in 6 s) from passing as an orbit; an orbit of a person turning on the spot stays one.
- follow (renderer: side angle to the heading within ±80° of straight behind, ±100° after a
  transition; distance and height constant; walking subjects only): the subject walks (>= 0.3 m/s), the
  camera travels with it (>= 0.3 of its path length: a hover does not), its azimuth relative to the
  heading stays within 30° of its mean and within 110° of straight behind, its distance within 20 % of
  the median and its elevation angle within 10°.
- super-dolly (renderer: in front within ±30° of the heading, retreating at the subject's velocity plus
  a 0-0.3 m/s lead, or along a fixed direction at 0.8-1.5 m/s from a subject slower than 0.8 m/s): in
  front (within 50° of straight ahead over the first quarter), the bearing held within 30° (to the
  heading, or in the world for the slow subject, as the renderer), moving backwards, away from the
  subject faster than 0.3 m/s, in >= 80 % of the frames while it approaches, and the distance not
  shrinking below 0.8 of its start.
- fly-by (renderer: a constant-velocity line planned in the subject's moving frame, 2-6 m/s relative,
  crossing at 55-80 % of the clip at 3-8 m, the camera looking at the subject, yaw range >= 35°
  enforced): a straight line (no point further than 0.1 of the chord from the best line, chord >= 1 m)
  past the subject (in the world-aligned moving frame the closest approach lies inside the path, the
  camera ends on the other side, the farther end >= 1.05 times the closest distance, and it moves >= 2 m
  relative to the subject) with the view angle swinging (camera yaw range >= 30°).
- fly-through (renderer: the same line through the subject, 0-1 m offset, at a fixed orientation
  looking along the relative motion): the same pass, closest horizontal approach <= 1.5 m, camera yaw
  range <= 10°, median yaw within 30° of the direction of the relative motion, chord >= 1 m.

Frames (`SubjectFramePath`, made by `subject_frame_path` from world camera poses and the subject's
`styles.SubjectRef`): the camera relative to the subject's smoothed skeleton centre, in the subject
frame of docs/interface.md (thesis Eq. 4.1: x forward = the smoothed heading the renderer tracks, y
left, z up), with the headings to return to world-aligned axes and the subject's direction of travel
(the two agree for a walking subject; a standing one turns its body, not its direction of travel).

Criteria that hold something (distances, relative azimuth, retreat) skip the first `settle_seconds`
(2 s: a flown drone starts at rest where the scripted camera starts, and its planner, 1.5 m/s, needs
that long to close a few metres of framing); criteria that add up (sweep, yaw swing, pass) use every
frame. A segment of a mixed clip (`style_passes(style, path, frames, clip_frames)`) is judged on its
frames (`segment_frames`: outside the transition windows, or the labelled frames when the blend covers
nearly all of them) with the amounts scaled by the segment's share of the clip, since the renderer
spreads an orbit's sweep over the clip; what a style only completes over a whole clip is not asked of a
segment: an orbit's sweep from the direction of travel (after a follow the renderer keeps turning at
the follow's rate), a pass's crossing (it may fall before or after the segment), a super-dolly's
start in front (it swings round to the front first; its end in front is asked instead).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from mimicam.datasets.geometry import HEADING_SMOOTH_S, STYLE_NAMES

#: the subject's speed (m/s) above which it walks (styles.subject_ref blends the heading from the
#: velocity above 0.3 m/s)
MOVING_SPEED = 0.3
#: median subject speed (m/s) above which the renderer's super-dolly keeps its side angle to the
#: subject's heading (styles.super_dolly `moving`); below it the camera retreats along a fixed direction
DOLLY_MOVING_SPEED = 0.8


@dataclass(frozen=True)
class StyleThresholds:
    """Every threshold of the geometric style tests (defaults: `THRESHOLDS`), each with the renderer
    value it relaxes (datasets/synthetic/styles.py) and why."""

    # common
    settle_seconds: float = 2.0  # held criteria skip this start: a flown drone starts at rest, its planner
    #                              (1.5 m/s) needs ~2 s to close a 3 m framing difference
    # orbiting (renderer: world sweep 110-300° asked, >= 95° enforced; radius and height constant)
    orbit_sweep_deg: float = 90.0  # issue #17's 90°, under the renderer's enforced 95°
    orbit_travel_sweep_deg: float = 60.0  # from the direction of travel; follow shots hold it (<= 2 x 30°)
    orbit_radius_var: float = 0.25  # (max - min) / median horizontal radius; renderer 0, fly-bys >= 0.5
    # follow (renderer: side angle, distance, height constant; |side| <= 80°, <= 100° in mixes)
    follow_azimuth_deg: float = 30.0  # max deviation from the mean; the active-track baseline drifts
    #                                   from beside to behind (pursuit) by up to ~35° in 12 s
    follow_moves_with: float = 0.3  # camera / subject path length; renderer >= 0.45 (inside a curve), hover 0
    follow_distance_var: float = 0.2  # max |d - median| / median (the renderer's own test: 0.15 of raw)
    follow_elevation_deg: float = 10.0  # max deviation of the elevation angle from its median
    follow_behind_deg: float = 110.0  # |azimuth from straight behind| (renderer <= 80°, <= 100° mixed)
    # super-dolly (renderer: within ±30° of the heading, retreating at subject speed + 0-1.5 m/s)
    dolly_front_deg: float = 50.0  # |azimuth from ahead| over the first quarter of the held frames
    #                                (renderer 30°; a slow subject turns away from the fixed retreat)
    dolly_bearing_deg: float = 30.0  # bearing held, to the heading (or in the world: slow subject)
    dolly_retreat_speed: float = 0.3  # m/s away from the subject, horizontally, ...
    dolly_retreat_fraction: float = 0.8  # ... in this share of the held frames (flight subjects >= 0.7 m/s)
    dolly_distance_keep: float = 0.8  # last held distance / first held distance (renderer >= 1)
    # fly-by / fly-through (renderer: constant-velocity line, 2-6 m/s relative speed)
    line_straightness: float = 0.1  # max distance from the best line / chord (renderer 0; 90° arcs >= 0.2)
    line_min_chord_m: float = 1.0  # a shorter world path is no line (a hover a subject walks past)
    pass_min_relative_m: float = 2.0  # path length in the subject frame (renderer >= 2 m/s x clip; follow 0)
    pass_approach_ratio: float = 1.05  # farther end / closest distance (a 35° swing gives >= 1/cos 17.5°)
    fly_by_yaw_deg: float = 30.0  # camera yaw range (renderer >= 35° enforced by check_style_shape)
    fly_through_offset_m: float = 1.5  # closest horizontal approach (renderer offset 0-1 m)
    fly_through_yaw_deg: float = 10.0  # camera yaw range (renderer 0)
    fly_through_align_deg: float = 30.0  # median yaw vs the direction of the relative motion (renderer 0)


THRESHOLDS = StyleThresholds()


@dataclass
class SubjectFramePath:
    """A camera path relative to its subject, per frame (T): `positions` (T, 3) the camera in the
    subject frame (origin the smoothed skeleton centre, x the subject's heading, y left, z up),
    `heading` (T,) that heading in the world (rad, unwrapped), `travel_heading` (T,) the subject's
    direction of travel (world-fixed while it stands), `yaw` (T,) the camera's optical-axis heading in
    the world (unwrapped), `centre` (T, 3) and `subject_velocity` (T, 3) the smoothed subject centre and
    its velocity in the world, `times` (T,) seconds."""

    times: np.ndarray
    positions: np.ndarray
    heading: np.ndarray
    travel_heading: np.ndarray
    yaw: np.ndarray
    centre: np.ndarray
    subject_velocity: np.ndarray

    def __len__(self) -> int:
        return len(self.times)

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.times))) if len(self.times) > 1 else 1.0

    @property
    def relative_world(self) -> np.ndarray:
        """Camera minus subject centre in world-aligned axes (T, 3)."""
        c, s = np.cos(self.heading), np.sin(self.heading)
        x, y = self.positions[:, 0], self.positions[:, 1]
        return np.stack([c * x - s * y, s * x + c * y, self.positions[:, 2]], 1)

    def travel_positions(self) -> np.ndarray:
        """The camera (T, 3) in the subject's travel frame: x its direction of travel, y left, z up."""
        rel = self.relative_world
        c, s = np.cos(self.travel_heading), np.sin(self.travel_heading)
        return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], 1)

    def take(self, idx) -> SubjectFramePath:
        idx = np.asarray(idx)
        return SubjectFramePath(self.times[idx], self.positions[idx], self.heading[idx], self.travel_heading[idx],
                                self.yaw[idx], self.centre[idx], self.subject_velocity[idx])

    def azimuth(self) -> np.ndarray:
        """Camera azimuth in the subject frame (T,), unwrapped: 0 in front, ±π behind, +π/2 at its left."""
        return np.unwrap(np.arctan2(self.positions[:, 1], self.positions[:, 0]))

    def elevation(self) -> np.ndarray:
        """Elevation angle of the camera seen from the subject centre (T,) rad."""
        return np.arctan2(self.positions[:, 2], np.hypot(self.positions[:, 0], self.positions[:, 1]))

    def distance(self) -> np.ndarray:
        return np.linalg.norm(self.positions, axis=1)


def travel_heading(velocity: np.ndarray, dt: float) -> np.ndarray:
    """Direction of travel (T,) rad, unwrapped, of a smoothed subject velocity (T, 2|3): the velocity's
    heading where the subject walks (blended in over 0.3-0.7 m/s as `styles.subject_ref` does), held
    while it stands; world +x for a subject that never walks."""
    from mimicam.datasets.synthetic.motion import smooth

    v = np.asarray(velocity, float)[:, :2]
    speed = np.linalg.norm(v, axis=1)
    w = np.clip((speed - MOVING_SPEED) / 0.4, 0, 1)[:, None]
    f = smooth(w * v / np.maximum(speed[:, None], 1e-9), HEADING_SMOOTH_S / dt)
    n = np.linalg.norm(f, axis=1)
    ok = n > 0.2
    if not ok.any():
        return np.zeros(len(v))
    ang = np.arctan2(f[:, 1], f[:, 0])
    idx = np.flatnonzero(ok)
    fill = idx[np.clip(np.searchsorted(idx, np.arange(len(v)), side="right") - 1, 0, len(idx) - 1)]
    return np.unwrap(ang[fill])


def subject_frame_path(times: np.ndarray, cam_positions: np.ndarray, R_c2w: np.ndarray, ref) -> SubjectFramePath:
    """`SubjectFramePath` of world camera centres (T, 3) and orientations R_c2w (T, 3, 3) around the
    subject of `ref` (a `styles.SubjectRef` sampled at the same T frames)."""
    P = np.asarray(cam_positions, float)
    R = np.asarray(R_c2w, float)
    rel = P - ref.smooth
    h = np.asarray(ref.heading, float)
    c, s = np.cos(h), np.sin(h)
    local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], 1)
    dt = float(ref.dt)
    vel = np.gradient(ref.smooth, dt, axis=0) if len(P) > 1 else np.zeros_like(P)
    yaw = np.unwrap(np.arctan2(R[:, 1, 2], R[:, 0, 2]))
    return SubjectFramePath(np.asarray(times, float), local, h, travel_heading(vel, dt), yaw,
                            np.asarray(ref.smooth, float), vel)


# ------------------------------------------------------------------------------------- helpers
def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a, float)))


def _circ_mean(a: np.ndarray) -> float:
    return float(np.angle(np.mean(np.exp(1j * a))))


def _line(P: np.ndarray) -> tuple[float, float]:
    """(chord m, max distance from the principal line / chord) of points (T, 3)."""
    chord = float(np.linalg.norm(P[-1] - P[0]))
    c = P.mean(0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    resid = np.linalg.norm((P - c) - np.outer((P - c) @ vt[0], vt[0]), axis=1)
    return chord, float(resid.max() / max(chord, 1e-9))


def _passing(rel_h: np.ndarray) -> dict[str, float]:
    """The pass in the subject's moving frame (world-aligned, as `styles._pass_line` plans it), of
    horizontal relative positions (T, 2): whether the camera passes (its closest approach to the subject
    lies inside the path, away from both ends, and it ends on the other side of the subject along its
    relative displacement), the farther end's distance over the closest one, the closest horizontal
    distance and the heading of the relative displacement."""
    disp = rel_h[-1] - rel_h[0]
    u = disp / max(float(np.linalg.norm(disp)), 1e-9)
    s = rel_h @ u
    d = np.linalg.norm(rel_h, axis=1)
    k = int(np.argmin(d))
    edge = max(1, int(round(0.05 * len(d))))
    inside = edge <= k < len(d) - edge
    offset = float(np.abs(rel_h[0] @ np.array([-u[1], u[0]])))  # of the subject from the relative line
    return {"passes": bool(s[0] < 0 < s[-1] and inside),
            "approach_ratio": float(max(d[0], d[-1]) / max(d[k], 1e-9)), "closest_m": float(d[k]),
            "line_offset_m": offset, "direction": float(np.arctan2(u[1], u[0]))}


def _held(path: SubjectFramePath, th: StyleThresholds) -> SubjectFramePath:
    """The path without its first `settle_seconds` (never fewer than half its frames)."""
    n = len(path)
    k = min(int(round(th.settle_seconds / max(path.dt, 1e-9))), n // 2)
    return path.take(np.arange(k, n))


# ------------------------------------------------------------------------------------- the tests
def measure(style: str, path: SubjectFramePath, scale: float = 1.0, settle: bool = True, segment: bool = False,
            th: StyleThresholds = THRESHOLDS) -> dict[str, tuple[float, str, float]]:
    """The criteria of `style` on `path`: name -> (value, '>=' | '<=', threshold). `scale` (0, 1] scales
    the amounts (sweep, yaw swing, relative displacement); `settle`: held criteria skip the first
    `settle_seconds`; `segment`: the path is one segment of a mixed clip (see `style_passes`)."""
    if style not in STYLE_NAMES:
        raise ValueError(f"unknown style {style!r}; known: {', '.join(STYLE_NAMES)}")
    held = _held(path, th) if settle else path
    rel = path.relative_world
    out: dict[str, tuple[float, str, float]] = {}
    if style == "orbiting":
        az_w = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        az_t = np.unwrap(az_w - path.travel_heading)
        out["sweep_deg"] = (float(np.degrees(abs(az_w[-1] - az_w[0]))), ">=", th.orbit_sweep_deg * scale)
        if not segment:  # an orbit after a follow keeps the follow's turn rate: it may turn with the subject
            out["travel_sweep_deg"] = (float(np.degrees(abs(az_t[-1] - az_t[0]))), ">=", th.orbit_travel_sweep_deg)
        r = np.hypot(held.positions[:, 0], held.positions[:, 1])
        out["radius_var"] = (float(np.ptp(r) / max(np.median(r), 1e-9)), "<=", th.orbit_radius_var)
    elif style == "follow":
        speed = np.linalg.norm(held.subject_velocity[:, :2], axis=1)
        out["subject_speed"] = (float(np.median(speed)), ">=", MOVING_SPEED)
        cam = held.relative_world + held.centre
        walked = float(np.linalg.norm(np.diff(held.centre[:, :2], axis=0), axis=1).sum())
        flown = float(np.linalg.norm(np.diff(cam[:, :2], axis=0), axis=1).sum())
        out["moves_with"] = (flown / max(walked, 1e-9), ">=", th.follow_moves_with)
        az = held.azimuth()
        mean = _circ_mean(az)
        out["azimuth_dev_deg"] = (float(np.degrees(np.abs(_wrap(az - mean)).max())), "<=", th.follow_azimuth_deg)
        out["behind_deg"] = (float(np.degrees(np.abs(_wrap(az - np.pi)).max())), "<=", th.follow_behind_deg)
        d = held.distance()
        med = max(float(np.median(d)), 1e-9)
        out["distance_dev"] = (float(np.abs(d - med).max() / med), "<=", th.follow_distance_var)
        el = held.elevation()
        out["elevation_dev_deg"] = (float(np.degrees(np.abs(el - np.median(el)).max())), "<=", th.follow_elevation_deg)
    elif style == "super-dolly":
        az = held.azimuth()
        q = max(1, len(az) // 4)
        hrel = held.relative_world[:, :2]
        u = hrel / np.maximum(np.linalg.norm(hrel, axis=1, keepdims=True), 1e-9)
        # camera velocity = subject velocity + d(relative)/dt
        v_cam = held.subject_velocity[:, :2] + (np.gradient(hrel, held.dt, axis=0) if len(held) > 1 else 0.0)
        retreat = np.einsum("ti,ti->t", v_cam, u) > th.dolly_retreat_speed
        d = held.distance()
        if segment:  # after another style the renderer first swings round to the front: judge where it gets
            out["front_deg"] = (float(np.degrees(abs(_wrap(_circ_mean(az[-q:]))))), "<=", th.dolly_front_deg)
            out["retreat_fraction"] = (float(np.mean(retreat[-2 * q:])), ">=", th.dolly_retreat_fraction)
        else:
            out["front_deg"] = (float(np.degrees(abs(_wrap(_circ_mean(az[:q]))))), "<=", th.dolly_front_deg)
            # the renderer holds the side angle to the heading of a walking subject (median speed above
            # DOLLY_MOVING_SPEED), and retreats along a fixed world direction from a slower one
            if np.median(np.linalg.norm(path.subject_velocity[:, :2], axis=1)) > DOLLY_MOVING_SPEED:
                bearing = az
            else:
                bearing = np.arctan2(hrel[:, 1], hrel[:, 0])
            dev = np.abs(_wrap(bearing - _circ_mean(bearing))).max()
            out["bearing_dev_deg"] = (float(np.degrees(dev)), "<=", th.dolly_bearing_deg)
            out["retreat_fraction"] = (float(np.mean(retreat)), ">=", th.dolly_retreat_fraction)
        out["distance_keep"] = (float(d[-1] / max(d[0], 1e-9)), ">=", th.dolly_distance_keep)
    else:  # fly-by, fly-through: a pass
        ps = _passing(rel[:, :2])
        # how far the camera moves relative to the subject: along its path in the subject frame (a
        # follow shot of a subject on a curve moves in the world-aligned moving frame, not in this one)
        moved = float(np.linalg.norm(np.diff(path.positions, axis=0), axis=1).sum())
        out["relative_m"] = (moved, ">=", th.pass_min_relative_m * scale)
        if not segment:  # in a mixed clip the renderer's pass may fall before, in or after the segment
            out["passes"] = (float(ps["passes"]), ">=", 1.0)
            out["approach_ratio"] = (ps["approach_ratio"], ">=", th.pass_approach_ratio)
        yaw_range = float(np.degrees(np.ptp(path.yaw)))
        chord, straight = _line(rel + path.centre)
        out["chord_m"] = (chord, ">=", th.line_min_chord_m * scale)  # the camera flies (a subject may walk past a hover)
        if style == "fly-by":
            out["straightness"] = (straight, "<=", th.line_straightness)
            out["yaw_range_deg"] = (yaw_range, ">=", th.fly_by_yaw_deg * scale)
        else:
            out["closest_m"] = (ps["line_offset_m"] if segment else ps["closest_m"], "<=", th.fly_through_offset_m)
            out["yaw_range_deg"] = (yaw_range, "<=", th.fly_through_yaw_deg)
            out["align_deg"] = (float(np.degrees(abs(_wrap(_circ_mean(path.yaw) - ps["direction"])))), "<=",
                                th.fly_through_align_deg)
    return out


def style_passes(style: str, path: SubjectFramePath, frames=None, clip_frames: int | None = None,
                 th: StyleThresholds = THRESHOLDS) -> tuple[bool, dict[str, Any]]:
    """Whether the camera path (or its `frames`, a segment) passes the geometric test of `style`, and
    the details {criterion: {"value", "op", "threshold", "ok"}}. For a segment, `clip_frames` (the
    clip's frame count) scales the amounts by the segment's share of the clip (at most 1)."""
    p = path if frames is None else path.take(np.asarray(frames))
    if len(p) < 3:
        return False, {"frames": {"value": float(len(p)), "op": ">=", "threshold": 3.0, "ok": False}}
    scale = 1.0 if clip_frames is None else float(min(1.0, len(p) / max(int(clip_frames), 1)))
    settle = frames is None or int(np.asarray(frames)[0]) == 0
    details = {}
    for k, (v, op, t) in measure(style, p, scale, settle, scale < 1.0, th).items():
        ok = bool(v >= t if op == ">=" else v <= t) and bool(np.isfinite(v))
        details[k] = {"value": round(float(v), 4), "op": op, "threshold": round(float(t), 4), "ok": ok}
    return all(d["ok"] for d in details.values()), details


def segment_frames(segments: list[dict], k: int, min_frames: int = 6) -> np.ndarray:
    """Frames to judge segment k of a clip's labelled `segments` ({"start", "end", "transition"}, as
    `styles.CameraTrajectory.segments`): its pure frames (outside the transition windows, as
    `styles.pure_frames`) when there are at least `min_frames`, else its labelled frames [start, end):
    the blend of a short mixed clip can cover nearly all of it."""
    seg = segments[k]
    lo, hi = int(seg["start"]), int(seg["end"])
    if "transition" in seg:
        lo = max(lo, int(seg["transition"][1]))
    if k + 1 < len(segments) and "transition" in segments[k + 1]:
        hi = min(hi, int(segments[k + 1]["transition"][0]))
    if hi - lo >= min_frames:
        return np.arange(lo, hi)
    return np.arange(int(seg["start"]), int(seg["end"]))


def style_verdicts(path: SubjectFramePath, frames=None, clip_frames: int | None = None,
                   th: StyleThresholds = THRESHOLDS) -> dict[str, bool]:
    """Every style's verdict on the same path: {style: passes}."""
    return {s: style_passes(s, path, frames, clip_frames, th)[0] for s in STYLE_NAMES}


def thresholds_dict(th: StyleThresholds = THRESHOLDS) -> dict[str, float]:
    return asdict(th)
