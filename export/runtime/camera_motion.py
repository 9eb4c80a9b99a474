"""Camera-motion estimation (thesis §4.4, Fig. 4.15): network output (ω, v, s) → next waypoint.

Conventions follow docs/interface.md §1 (world z up; camera OpenCV x right, y down, z forward; poses
camera-to-world). The runtime ships alone on the drone, so the two tiny formulas it needs (Rodrigues,
yaw/pitch of the optical axis) are duplicated here instead of importing mimicam.datasets.geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of an axis-angle vector (3,) (duplicate of geometry.rotation_exp)."""
    w = np.asarray(w, float)
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def yaw_pitch(R_c2w: np.ndarray) -> tuple[float, float]:
    """Heading (rad, from world +x towards +y) and pitch (rad, positive up) of the optical axis."""
    d = np.asarray(R_c2w, float)[:, 2]
    return float(np.arctan2(d[1], d[0])), float(np.arcsin(np.clip(d[2], -1.0, 1.0)))


def level_rotation(yaw: float, pitch: float) -> np.ndarray:
    """Camera-to-world rotation with no roll for a heading and pitch (same as geometry.yaw_pitch_to_R)."""
    z = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    x = np.array([np.sin(yaw), -np.cos(yaw), 0.0])  # z × up, normalised: horizontal, screen-right
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def localize_subject(bbox_xywh: np.ndarray, K: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray,
                     subject_height: float = 1.8) -> np.ndarray:
    """Subject centre in world (3,) from its box (pixels) and known height (Lim et al.).

    Depth along the optical axis from the box height (pinhole: h_px = f_y H / depth), then the ray
    through the box centre. A degenerate box gives NaNs (the Kalman filter skips them).
    """
    x, y, w, h = np.asarray(bbox_xywh, float)
    if not (np.isfinite(h) and h > 1.0):
        return np.full(3, np.nan)
    depth = K[1, 1] * subject_height / h
    ray = np.linalg.solve(K, np.array([x + w / 2, y + h / 2, 1.0]))  # (3,) with z = 1
    return np.asarray(R_c2w, float) @ (depth * ray) + np.asarray(t_c2w, float)


def screen_height(distance: np.ndarray, focal_y: float, image_h: float, subject_height: float = 1.8):
    """Subject on-screen height / image height at a camera-subject distance (subject centred)."""
    return focal_y * subject_height / (np.maximum(distance, 1e-6) * image_h)


@dataclass
class Waypoint:
    position: np.ndarray  # (3,) world
    R_c2w: np.ndarray  # (3, 3) camera orientation after ω Δt
    yaw: float
    pitch: float
    step: float  # metres moved along the ray
    predicted_scale: float  # on-screen height / H the subject will have at `position`
    status: str = "ok"  # ok | hold:<reason>
    goal_step: float = 0.0  # metres along the ray to the best point without the step clamp


def next_waypoint(p_t: np.ndarray, R_t: np.ndarray, omega: np.ndarray, v_dir: np.ndarray, s: float,
                  subject_next: np.ndarray, K: np.ndarray, image_h: float, dt: float = 0.25,
                  subject_height: float = 1.8, v_max: float = 1.5, max_step: float | None = None,
                  size_tol: float = 0.03, screen_now: np.ndarray | None = None, framing_weight: float = 0.0,
                  coast_step: float | None = None, radial_gain: float = 0.0,
                  speed_now: float | None = None, speed_weight: float = 0.0) -> Waypoint:
    """Thesis Fig. 4.15: orientation R_t exp(ω Δt); position on the ray p_t + λ R_t v, λ in [0, v_max Δt],
    chosen so that the subject (at its Kalman-predicted position) appears with on-screen height s.
    `max_step` (m) lowers the bound v_max Δt, e.g. to what the drone can reach from its current speed.

    Sideways motion (v more than 60° off the line of sight, e.g. orbiting or fly-by) only ever grows
    the distance, so the pure size search would keep the drone still; there the farthest point whose
    size error stays within `size_tol` (relative) is taken instead (an addition to the thesis).

    ω (3, rad/s) and v (3, unit) are in the current camera frame (interface §3 `action.camera_motion`).
    The on-screen height uses the camera-subject distance (the gimbal keeps the subject near the
    centre, so depth ≈ distance); |p(λ) - p_s| is convex in λ, so the best λ is one of: the roots of
    |p(λ) - p_s| = D*, the closest approach, or an end of the interval — checked in closed form.

    Framing (``framing_weight`` > 0 with ``screen_now``, the subject's pixel position now; an addition to
    the thesis): λ minimises (relative size error)² + w · (screen shift / image height)², the shift
    between where the subject is now and where it will appear from p_t + λ d under R_next. The label
    carries no speed; with ω this recovers it: a camera that turns at ω while keeping the subject
    framed (orbiting, fly-by, follow) must move at the speed that turn implies, and a size-only search
    keeps a sideways camera nearly still. ``coast_step`` (m): when the target size is not usable (the
    subject out of the demo's frame, s = 0), move this far along v instead of holding (a fly-through
    that has passed its subject keeps going). ``radial_gain`` (> 0, with framing; an addition): the point is
    then moved along the line of sight by that share of the distance error of size s (at most half a
    full step), which holds an orbit's radius and a follow's distance. ``speed_weight`` (> 0, with framing
    and ``speed_now``, m/s; an addition): λ is also pulled towards the current speed's step by
    that weight times ((λ - speed_now Δt) / λ_max)²: far from the subject a step changes its size by
    less than a pixel, and the size search alone brakes a fly-through on every rounded size.
    """
    p_t = np.asarray(p_t, float)
    R_t = np.asarray(R_t, float)
    R_next = R_t @ rodrigues(np.asarray(omega, float) * dt)
    yaw, pitch = yaw_pitch(R_next)
    p_s = np.asarray(subject_next, float)
    fy = float(K[1, 1])

    def hold(reason: str) -> Waypoint:
        dist = np.linalg.norm(p_t - p_s)
        return Waypoint(p_t.copy(), R_next, yaw, pitch, 0.0,
                        float(screen_height(dist, fy, image_h, subject_height)), f"hold:{reason}")

    if not (np.all(np.isfinite(omega)) and np.all(np.isfinite(v_dir)) and np.isfinite(s)):
        return hold("nan")
    if not np.all(np.isfinite(p_s)):
        return hold("no-subject")
    n = np.linalg.norm(v_dir)
    if n < 1e-6:
        return hold("no-direction")
    d = R_t @ (np.asarray(v_dir, float) / n)  # (3,) world direction of travel
    lam_max = v_max * dt if max_step is None else max(0.0, min(v_max * dt, float(max_step)))
    if s <= 1e-6:
        if coast_step is None or coast_step <= 1e-6:
            return hold("scale")
        lam = min(float(coast_step), lam_max)
        dist = float(np.linalg.norm(p_t + lam * d - p_s))
        return Waypoint(p_t + lam * d, R_next, yaw, pitch, lam, float(screen_height(dist, fy, image_h, subject_height)),
                        "coast", goal_step=float("inf"))  # keeps going: no braking towards it
    if framing_weight > 0 and screen_now is not None and np.all(np.isfinite(screen_now)):
        lam_now = None if speed_now is None or speed_weight <= 0 else float(speed_now) * dt
        lam, dist = _framed_step(p_t, d, R_next, p_s, K, image_h, subject_height, s, lam_max,
                                 np.asarray(screen_now, float), framing_weight, lam_now, speed_weight)
        pos = p_t + lam * d
        if radial_gain > 0 and dist > 1e-6:
            # along the line of sight (the subject keeps its place on screen) towards the distance of size s:
            # steps along a fixed direction alone spiral out of an orbit (each tangent step adds r (ωΔt)²/2)
            D = fy * subject_height / (s * image_h)
            mu = float(np.clip(radial_gain * (D - dist), -0.5 * lam_max, 0.5 * lam_max))
            pos = pos + mu * (pos - p_s) / dist
            dist = float(np.linalg.norm(pos - p_s))
        # framing is a per-step target, not a point to stop at: no braking towards it (goal_step inf)
        return Waypoint(pos, R_next, yaw, pitch, float(np.linalg.norm(pos - p_t)),
                        float(screen_height(dist, fy, image_h, subject_height)), goal_step=float("inf"))
    D = fy * subject_height / (s * image_h)  # distance at which the subject has height s
    a = p_t - p_s
    sideways = abs(float(a @ d)) < 0.5 * float(np.linalg.norm(a))
    tol = size_tol if sideways else 0.0
    lam, dist = _best_step(a, d, D, lam_max, fy, image_h, subject_height, s, tol)
    goal, _ = _best_step(a, d, D, max(10 * lam_max, 3 * D), fy, image_h, subject_height, s, tol)
    return Waypoint(p_t + lam * d, R_next, yaw, pitch, lam,
                    float(screen_height(dist, fy, image_h, subject_height)), goal_step=goal)


def _framed_step(p_t: np.ndarray, d: np.ndarray, R_next: np.ndarray, p_s: np.ndarray, K: np.ndarray,
                 image_h: float, subject_height: float, s: float, lam_max: float, screen_now: np.ndarray,
                 weight: float, lam_now: float | None = None, speed_weight: float = 0.0,
                 n: int = 49) -> tuple[float, float]:
    """λ in [0, lam_max] (grid of n) minimising size and framing errors (next_waypoint); (λ, distance)."""
    lams = np.linspace(0.0, lam_max, n)
    pos = p_t[None] + lams[:, None] * d[None]  # (n, 3)
    dist = np.linalg.norm(pos - p_s[None], axis=1)
    size_err = (screen_height(dist, float(K[1, 1]), image_h, subject_height) - s) / s
    xc = (p_s[None] - pos) @ R_next  # (n, 3) subject in the next camera frame
    z = np.maximum(xc[:, 2], 1e-3)
    uv = (xc[:, :2] / z[:, None]) * np.diag(K)[:2] + K[:2, 2]
    shift = np.linalg.norm(uv - screen_now[None], axis=1) / image_h
    shift = np.where(xc[:, 2] > 1e-3, shift, 10.0)  # behind the camera: framing lost
    cost = size_err**2 + weight * shift**2
    if lam_now is not None and lam_max > 0:  # keep the current speed where size and framing barely decide
        cost = cost + speed_weight * ((lams - min(lam_now, lam_max)) / lam_max) ** 2
    best = int(np.argmin(cost))
    return float(lams[best]), float(dist[best])


def _best_step(a: np.ndarray, d: np.ndarray, D: float, lam_max: float, fy: float, image_h: float,
               subject_height: float, s: float, tol: float = 0.0) -> tuple[float, float]:
    """λ in [0, lam_max] whose distance |a + λ d| gives the on-screen height closest to s; (λ, distance).
    With tol > 0: the largest λ whose relative size error is within tol (if the best one is)."""
    ad = float(a @ d)
    cands = [0.0, lam_max, float(np.clip(-ad, 0.0, lam_max))]
    disc = ad * ad - (a @ a - D * D)
    if disc >= 0:
        for lam in (-ad - np.sqrt(disc), -ad + np.sqrt(disc)):
            if 0.0 <= lam <= lam_max:
                cands.append(float(lam))
    if tol > 0:
        cands.extend(np.linspace(0.0, lam_max, 41).tolist())
    lams = np.array(cands)
    dist = np.linalg.norm(a[None] + lams[:, None] * d[None], axis=1)
    err = np.abs(screen_height(dist, fy, image_h, subject_height) - s)
    # ties (both roots of |a + λ d| = D, in floating point) go to the nearer point: the braking goal
    # must be the first place with the size, not the far side of the subject
    tied = np.flatnonzero(err <= err.min() + 1e-9 * s)
    best = int(tied[np.argmin(lams[tied])])
    if tol > 0 and err[best] <= tol * s:
        ok = np.flatnonzero(err <= tol * s)
        best = int(ok[np.argmax(lams[ok])])
    return float(lams[best]), float(dist[best])


def track_subject(kalman, bbox_xywh: np.ndarray | None, K: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray,
                  subject_height: float, dt: float) -> None:
    """One 4 Hz tracking step: localise the subject from its box (None: not detected) and run the
    Kalman filter's predict (once it has a state) and update (a NaN measurement only predicts)."""
    z = np.full(3, np.nan) if bbox_xywh is None else localize_subject(bbox_xywh, K, R_c2w, t_c2w, subject_height)
    if kalman.initialised:
        kalman.predict(dt)
    kalman.update(z)
