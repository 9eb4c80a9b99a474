"""Constant-velocity Kalman filter for the subject's 3D position (thesis §4.4 camera-motion estimation).

State x = (p, v) (6,), world frame, metres and m/s. Process noise: white acceleration of spectral
density `accel_noise` (m^2/s^3); measurement: position with isotropic std `meas_std` (m).
"""

from __future__ import annotations

import numpy as np


class ConstantVelocityKalman:
    """predict(dt) / update(z) on a 3D constant-velocity model; `predict_position(dt)` looks ahead."""

    def __init__(self, accel_noise: float = 1.0, meas_std: float = 0.3, init_vel_std: float = 2.0):
        self.q = float(accel_noise)
        self.r = float(meas_std) ** 2
        self.init_vel_var = float(init_vel_std) ** 2
        self.x: np.ndarray | None = None  # (6,)
        self.P: np.ndarray | None = None  # (6, 6)

    @property
    def initialised(self) -> bool:
        return self.x is not None

    @property
    def position(self) -> np.ndarray:
        self._require()
        return self.x[:3].copy()

    @property
    def velocity(self) -> np.ndarray:
        self._require()
        return self.x[3:].copy()

    def _require(self) -> None:
        if self.x is None:
            raise RuntimeError("Kalman filter used before its first measurement")

    @staticmethod
    def _F(dt: float) -> np.ndarray:
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        return F

    def _Q(self, dt: float) -> np.ndarray:
        # discretised white-acceleration noise, per axis [[dt^3/3, dt^2/2], [dt^2/2, dt]] * q
        Q = np.zeros((6, 6))
        Q[:3, :3] = dt**3 / 3 * np.eye(3)
        Q[:3, 3:] = Q[3:, :3] = dt**2 / 2 * np.eye(3)
        Q[3:, 3:] = dt * np.eye(3)
        return self.q * Q

    def reset(self, position: np.ndarray, velocity: np.ndarray | None = None) -> None:
        self.x = np.concatenate([np.asarray(position, float), np.zeros(3) if velocity is None else velocity])
        self.P = np.diag([self.r] * 3 + [self.init_vel_var] * 3)

    def predict(self, dt: float) -> np.ndarray:
        """Propagate the state by dt seconds; returns the predicted position (3,)."""
        self._require()
        F = self._F(dt)
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + self._Q(dt)
        return self.x[:3].copy()

    def update(self, z: np.ndarray) -> np.ndarray:
        """Fuse a position measurement (3,); a NaN measurement is ignored. Returns the filtered position."""
        z = np.asarray(z, float).reshape(3)
        if not np.all(np.isfinite(z)):
            return self.position if self.initialised else np.full(3, np.nan)
        if self.x is None:
            self.reset(z)
            return self.position
        H = np.zeros((3, 6))
        H[:, :3] = np.eye(3)
        S = H @ self.P @ H.T + self.r * np.eye(3)
        K = np.linalg.solve(S, H @ self.P).T  # (6, 3), S symmetric
        self.x = self.x + K @ (z - H @ self.x)
        self.P = (np.eye(6) - K @ H) @ self.P
        return self.position

    def predict_position(self, dt: float) -> np.ndarray:
        """Position expected dt seconds ahead without changing the filter. (3,)"""
        self._require()
        return self.x[:3] + dt * self.x[3:]
