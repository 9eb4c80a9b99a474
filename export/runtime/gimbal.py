"""PD gimbal controller: keeps the subject at the desired screen position (thesis §4.3 gimbal control).

The pixel error is turned into angle errors through the intrinsics (exact for a pinhole:
atan((u - c_x) / f_x)), then pitch and yaw rates come from a PD law. Pitch is kept inside the
gimbal's range (+15° up, -45° down, as in the thesis). Sign conventions: yaw is the heading from
world +x towards +y (a subject right of the target needs a negative yaw rate); pitch is positive up
(a subject below the target, larger v, needs a negative pitch rate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class GimbalCommand:
    yaw_rate: float  # rad/s
    pitch_rate: float  # rad/s
    pitch: float  # rad, the commanded pitch after this step (within limits)
    error: np.ndarray  # (2,) angle error (yaw, pitch) in rad


@dataclass
class PDGimbal:
    kp: float = 2.0  # 1/s
    kd: float = 0.1  # dimensionless (rate per angle rate)
    pitch_min: float = float(np.deg2rad(-45.0))
    pitch_max: float = float(np.deg2rad(15.0))
    max_rate: float = float(np.deg2rad(120.0))  # rad/s
    pitch: float = 0.0
    _prev_error: np.ndarray | None = field(default=None, repr=False)

    def reset(self, pitch: float = 0.0) -> None:
        self.pitch = float(np.clip(pitch, self.pitch_min, self.pitch_max))
        self._prev_error = None

    @staticmethod
    def angle_error(subject_uv: np.ndarray, desired_uv: np.ndarray, K: np.ndarray) -> np.ndarray:
        """(yaw error, pitch error) in rad: rotation needed to bring the subject to the desired pixel."""
        (u, v), (ud, vd) = np.asarray(subject_uv, float), np.asarray(desired_uv, float)
        ax = np.arctan2(u - K[0, 2], K[0, 0]) - np.arctan2(ud - K[0, 2], K[0, 0])
        ay = np.arctan2(v - K[1, 2], K[1, 1]) - np.arctan2(vd - K[1, 2], K[1, 1])
        return np.array([-ax, -ay])  # right of target → turn right (yaw down); below → pitch down

    def step(self, subject_uv: np.ndarray, desired_uv: np.ndarray, K: np.ndarray, dt: float) -> GimbalCommand:
        """One control step; a NaN subject position (lost) commands zero rates."""
        if not (np.all(np.isfinite(subject_uv)) and np.all(np.isfinite(desired_uv))):
            self._prev_error = None
            return GimbalCommand(0.0, 0.0, self.pitch, np.full(2, np.nan))
        e = self.angle_error(subject_uv, desired_uv, K)
        de = np.zeros(2) if self._prev_error is None else (e - self._prev_error) / dt
        self._prev_error = e
        rate = np.clip(self.kp * e + self.kd * de, -self.max_rate, self.max_rate)  # (2,) yaw, pitch
        new_pitch = float(np.clip(self.pitch + rate[1] * dt, self.pitch_min, self.pitch_max))
        pitch_rate = (new_pitch - self.pitch) / dt  # what the limits allow
        self.pitch = new_pitch
        return GimbalCommand(float(rate[0]), float(pitch_rate), new_pitch, e)
