"""Minimum-snap trajectory generation (thesis chapter 3, Eqs. 3.7-3.11), onboard: numpy only.

A trajectory is a piecewise polynomial of order 7 per axis (x, y, z, yaw), one segment between each
pair of consecutive waypoints, in local time t in [0, T_i]. The coefficients minimise the integral of
the squared snap (k = 4) subject to linear equality constraints (waypoint positions, boundary
derivatives, continuity of derivatives 1..3 at interior waypoints); the equality-constrained QP is
solved through its KKT system. The four axes share Q and A, so one solve with four right-hand sides
handles them all (the thesis couples the axes into one cost; they separate because Q is per axis).

Feasibility: velocity and acceleration (of x, y, z) are sampled; when they exceed the limits the time
allocation is stretched by 1.2 and the QP re-solved, at most `max_iters` checks in all. A waypoint
inside the safety sphere around the subject is skipped; a NaN, an infeasible plan or a trajectory that
enters the sphere gives the safe fallback: hover (hold the current pose, zero velocity). Target
waypoints below the minimum height (0.3 m) are raised to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import factorial

import numpy as np

ORDER = 7  # polynomial order: 8 coefficients per segment and axis
N_COEF = ORDER + 1
SNAP = 4  # k: the derivative whose squared integral is minimised
N_AXES = 4  # x, y, z, yaw
SEGMENT_ACCEL = ("rest", "carry")  # MinSnapPlanner.segment_accel


def _deriv_row(t: float, d: int) -> np.ndarray:
    """Row r such that r @ c = d-th derivative at local time t of sum_j c_j t^j. (8,)"""
    row = np.zeros(N_COEF)
    for j in range(d, N_COEF):
        row[j] = factorial(j) / factorial(j - d) * t ** (j - d)
    return row


def snap_hessian(T: float) -> np.ndarray:
    """Q (8, 8) with c @ Q @ c = integral_0^T (d^4/dt^4 sum_j c_j t^j)^2 dt."""
    Q = np.zeros((N_COEF, N_COEF))
    for i in range(SNAP, N_COEF):
        for j in range(SNAP, N_COEF):
            a = factorial(i) / factorial(i - SNAP) * factorial(j) / factorial(j - SNAP)
            p = i + j - 2 * SNAP + 1
            Q[i, j] = a * T**p / p
    return Q


@dataclass
class Trajectory:
    """Piecewise order-7 polynomial in (x, y, z, yaw); `coeffs` (M, 8, 4), `durations` (M,)."""

    coeffs: np.ndarray
    durations: np.ndarray
    status: str = "ok"  # ok | extended | hover:<reason>
    iterations: int = 1
    skipped: list[int] = field(default_factory=list)  # indices of waypoints dropped by the safety sphere

    @property
    def is_hover(self) -> bool:
        return self.status.startswith("hover")

    @property
    def duration(self) -> float:
        return float(np.sum(self.durations))

    def evaluate(self, t: float | np.ndarray, deriv: int = 0) -> np.ndarray:
        """Derivative `deriv` of (x, y, z, yaw) at global time(s) t, clamped to [0, duration]. (..., 4)"""
        t = np.atleast_1d(np.asarray(t, float))
        ends = np.cumsum(self.durations)
        starts = ends - self.durations
        t = np.clip(t, 0.0, ends[-1])
        seg = np.minimum(np.searchsorted(ends, t, side="right"), len(self.durations) - 1)
        tl = t - starts[seg]  # (n,)
        j = np.arange(N_COEF)
        fac = np.array([factorial(k) / factorial(k - deriv) if k >= deriv else 0.0 for k in j])
        powers = np.where(j >= deriv, tl[:, None] ** np.maximum(j - deriv, 0), 0.0)  # (n, 8)
        out = np.einsum("nj,njd->nd", powers * fac, self.coeffs[seg])  # (n, 4)
        return out

    def sample(self, n_per_segment: int = 20, deriv: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Times (n,) and values (n, 4) sampled uniformly over each segment (both ends included)."""
        ends = np.cumsum(self.durations)
        starts = ends - self.durations
        ts = np.concatenate([np.linspace(s, e, n_per_segment) for s, e in zip(starts, ends)])
        return ts, self.evaluate(ts, deriv)


def hover(pose: np.ndarray, reason: str, duration: float = 0.25) -> Trajectory:
    """Safe fallback: hold `pose` (x, y, z, yaw) with zero velocity for `duration` seconds."""
    pose = np.asarray(pose, float).reshape(N_AXES)
    if not np.all(np.isfinite(pose)):
        pose = np.nan_to_num(pose)  # a NaN pose cannot be held; the caller must not trust it anyway
    coeffs = np.zeros((1, N_COEF, N_AXES))
    coeffs[0, 0] = pose
    return Trajectory(coeffs, np.array([float(duration)]), status=f"hover:{reason}")


def allocate_times(waypoints: np.ndarray, v_max: float, a_max: float, yaw_rate_max: float = 1.5,
                   t_min: float = 0.1) -> np.ndarray:
    """Segment durations (M,) from a trapezoidal velocity profile on each segment's length."""
    d = np.linalg.norm(np.diff(waypoints[:, :3], axis=0), axis=1)  # (M,)
    d_ramp = v_max**2 / a_max  # distance to reach v_max and stop again
    T = np.where(d >= d_ramp, d / v_max + v_max / a_max, 2.0 * np.sqrt(d / a_max))
    T_yaw = np.abs(np.diff(waypoints[:, 3])) / yaw_rate_max
    return np.maximum(np.maximum(T, T_yaw), t_min)


def solve_minsnap(waypoints: np.ndarray, durations: np.ndarray, start_vel: np.ndarray | None = None,
                  start_acc: np.ndarray | None = None, end_vel: np.ndarray | None = None,
                  end_acc: np.ndarray | None = None, continuity: int = 3, end_free: bool = False,
                  start_jerk: np.ndarray | None = None) -> np.ndarray:
    """Coefficients (M, 8, 4) of the min-snap trajectory through `waypoints` (M+1, 4).

    Boundary derivatives default to rest (zero velocity, acceleration and jerk at both ends);
    `end_free=True` constrains only the final position (velocity, acceleration, jerk left to the
    optimiser). `continuity` = highest derivative kept continuous at interior waypoints (3 gives a
    true QP; its optimum is then C^6 by itself).
    """
    wp = np.asarray(waypoints, float)
    M = len(wp) - 1
    if M < 1:
        raise ValueError("min-snap needs at least two waypoints")
    T = np.asarray(durations, float).reshape(M)
    zeros = np.zeros(N_AXES)
    start = [wp[0], zeros if start_vel is None else np.asarray(start_vel, float),
             zeros if start_acc is None else np.asarray(start_acc, float),
             zeros if start_jerk is None else np.asarray(start_jerk, float)]
    end = [wp[-1], zeros if end_vel is None else np.asarray(end_vel, float),
           zeros if end_acc is None else np.asarray(end_acc, float), zeros]

    n = M * N_COEF
    rows, rhs = [], []

    def add(seg: int, t: float, d: int, value: np.ndarray, other: tuple[int, float] | None = None):
        r = np.zeros(n)
        r[seg * N_COEF:(seg + 1) * N_COEF] = _deriv_row(t, d)
        if other is not None:  # continuity: seg's derivative minus the next segment's at its start
            s2, t2 = other
            r[s2 * N_COEF:(s2 + 1) * N_COEF] -= _deriv_row(t2, d)
        rows.append(r)
        rhs.append(value)

    for d, val in enumerate(start):
        add(0, 0.0, d, val)
    for d, val in enumerate(end[:1] if end_free else end):
        add(M - 1, T[-1], d, val)
    for i in range(M - 1):  # interior waypoint i+1
        add(i, T[i], 0, wp[i + 1])
        add(i + 1, 0.0, 0, wp[i + 1])
        for d in range(1, continuity + 1):
            add(i, T[i], d, zeros, other=(i + 1, 0.0))

    A = np.array(rows)  # (m, n)
    b = np.array(rhs)  # (m, 4)
    Q = np.zeros((n, n))
    for i in range(M):
        Q[i * N_COEF:(i + 1) * N_COEF, i * N_COEF:(i + 1) * N_COEF] = snap_hessian(T[i])
    m = len(A)
    # KKT of min p^T Q p s.t. A p = b:  [2Q A^T; A 0] [p; lam] = [0; b]
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = 2.0 * Q
    kkt[:n, n:] = A.T
    kkt[n:, :n] = A
    rhs_full = np.zeros((n + m, N_AXES))
    rhs_full[n:] = b
    try:
        sol = np.linalg.solve(kkt, rhs_full)
    except np.linalg.LinAlgError:
        sol = np.linalg.lstsq(kkt, rhs_full, rcond=None)[0]
    return sol[:n].reshape(M, N_COEF, N_AXES)


@dataclass
class MinSnapPlanner:
    """Feasible min-snap planning with time extension, safety sphere and hover fallback."""

    v_max: float = 1.5  # m/s
    a_max: float = 2.5  # m/s^2
    yaw_rate_max: float = 1.5  # rad/s, for time allocation only
    extend: float = 1.2  # time stretch per failed feasibility check
    max_iters: int = 5  # feasibility checks in all
    safety_radius: float = 2.0  # m, sphere around the subject
    min_height: float = 0.3  # m above the ground (thesis ch. 3): lower target waypoints are raised to it
    samples_per_segment: int = 20
    tolerance: float = 1e-6
    # the receding-horizon segments of the policies (OneShotPolicy.plan_segment): "rest" = each segment
    # starts and ends with zero acceleration (a steady turn is then one bump per segment, peaking at about
    # twice its mean), "carry" = it starts at the previous segment's end acceleration and ends at its own
    # mean, so a steady turn or speed change is one constant acceleration (an addition to the thesis)
    segment_accel: str = "rest"
    dv_share: float = 0.4  # the velocity change per segment is at most dv_share * a_max * its duration

    def __post_init__(self):
        if self.segment_accel not in SEGMENT_ACCEL:
            raise ValueError(f"MinSnapPlanner: segment_accel must be one of {SEGMENT_ACCEL}, got {self.segment_accel!r}")
        if not 0.0 < self.dv_share <= 1.0:
            raise ValueError(f"MinSnapPlanner: dv_share must be in (0, 1], got {self.dv_share}")

    def plan(self, waypoints: np.ndarray, durations: np.ndarray | None = None,
             start_vel: np.ndarray | None = None, start_acc: np.ndarray | None = None,
             end_vel: np.ndarray | None = None, subject: np.ndarray | None = None,
             end_free: bool = False, min_duration: float = 0.0, start_jerk: np.ndarray | None = None,
             end_acc: np.ndarray | None = None, max_iters: int | None = None) -> Trajectory:
        """Trajectory from waypoints (M+1, 4) = current pose first, then targets (x, y, z, yaw).

        `durations` (M,) default to a trapezoidal allocation (at least `min_duration` in all);
        `subject` (3,) enables the safety sphere; `end_free` leaves the final derivatives to the optimiser;
        `max_iters` (None: the planner's) feasibility checks, 1: no time extension.
        """
        wp = np.array(waypoints, float)
        if wp.ndim != 2 or wp.shape[1] != N_AXES or len(wp) < 2:
            raise ValueError(f"waypoints must be (M+1, 4) with M >= 1, got {wp.shape}")
        current = wp[0]
        if not np.all(np.isfinite(current)):
            return hover(current, "nan")
        vectors = [v for v in (start_vel, start_acc, start_jerk, end_vel, end_acc, subject, durations) if v is not None]
        if not np.all(np.isfinite(wp)) or not all(np.all(np.isfinite(v)) for v in vectors):
            return hover(current, "nan")

        skipped: list[int] = []
        if subject is not None:
            dist = np.linalg.norm(wp[1:, :3] - np.asarray(subject, float)[:3], axis=1)
            keep = dist >= self.safety_radius
            skipped = [int(i) + 1 for i in np.flatnonzero(~keep)]
            if skipped and durations is not None:  # merge a skipped segment's time into the next kept one
                durations = self._merge_durations(np.asarray(durations, float), keep)
            wp = np.concatenate([wp[:1], wp[1:][keep]])
            if len(wp) < 2:
                traj = hover(current, "safety")
                traj.skipped = skipped
                return traj
        wp[1:, 2] = np.maximum(wp[1:, 2], self.min_height)
        wp[:, 3] = np.unwrap(wp[:, 3])
        if durations is None:
            T = allocate_times(wp, self.v_max, self.a_max, self.yaw_rate_max)
            if T.sum() < min_duration:
                T = T * (min_duration / T.sum())
        else:
            T = np.asarray(durations, float).reshape(len(wp) - 1)
        if np.any(T <= 0):
            raise ValueError(f"segment durations must be positive, got {T}")

        iters = self.max_iters if max_iters is None else int(max_iters)
        for it in range(1, iters + 1):
            coeffs = solve_minsnap(wp, T, start_vel, start_acc, end_vel, end_acc, end_free=end_free,
                                   start_jerk=start_jerk)
            if not np.all(np.isfinite(coeffs)):
                return hover(current, "nan")
            traj = Trajectory(coeffs, T.copy(), status="ok" if it == 1 else "extended", iterations=it,
                              skipped=skipped)
            if self.feasible(traj):
                if subject is not None and self.min_distance(traj, subject) < self.safety_radius - 1e-9:
                    out = hover(current, "safety")
                    out.skipped = skipped
                    return out
                return traj
            T = T * self.extend
        out = hover(current, "infeasible")
        out.iterations = iters
        return out

    @staticmethod
    def _merge_durations(T: np.ndarray, keep: np.ndarray) -> np.ndarray:
        out, carry = [], 0.0
        for t, k in zip(T, keep):
            carry += t
            if k:
                out.append(carry)
                carry = 0.0
        return np.array(out)

    def max_speed_acc(self, traj: Trajectory) -> tuple[float, float]:
        """Largest sampled speed and acceleration norm of the (x, y, z) part."""
        _, vel = traj.sample(self.samples_per_segment, 1)
        _, acc = traj.sample(self.samples_per_segment, 2)
        return float(np.max(np.linalg.norm(vel[:, :3], axis=1))), float(np.max(np.linalg.norm(acc[:, :3], axis=1)))

    def feasible(self, traj: Trajectory) -> bool:
        v, a = self.max_speed_acc(traj)
        return v <= self.v_max * (1 + self.tolerance) and a <= self.a_max * (1 + self.tolerance)

    def min_distance(self, traj: Trajectory, subject: np.ndarray) -> float:
        _, pos = traj.sample(self.samples_per_segment, 0)
        return float(np.min(np.linalg.norm(pos[:, :3] - np.asarray(subject, float)[:3], axis=1)))
