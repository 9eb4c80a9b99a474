import numpy as np
import pytest

from mimicam.datasets.geometry import intrinsics, project, yaw_pitch_to_R
from mimicam.export.runtime.gimbal import PDGimbal

K = intrinsics(640, 480, 70.0)


def _fly(subject, desired, steps=60, dt=1 / 12, yaw=0.4, pitch=0.0):
    gimbal = PDGimbal(kp=3.0, kd=0.05)
    gimbal.reset(pitch)
    cam = np.array([0.0, 0.0, 3.0])
    errs = []
    for _ in range(steps):
        uv, _ = project(subject, K, yaw_pitch_to_R(yaw, gimbal.pitch), cam)
        errs.append(np.linalg.norm(uv - desired))
        cmd = gimbal.step(uv, desired, K, dt)
        yaw += cmd.yaw_rate * dt
    return np.array(errs), gimbal


def test_pd_brings_subject_to_desired_pixel():
    errs, _ = _fly(np.array([6.0, -1.0, 1.0]), np.array([400.0, 200.0]))
    assert errs[0] > 50 and errs[-1] < 2.0, (errs[0], errs[-1])
    assert np.all(np.diff(errs[:20]) < 1e-6)  # no overshoot at these gains


def test_pitch_limits_hold():
    # subject almost straight below: would need about -70° pitch, the gimbal stops at -45°
    _, gimbal = _fly(np.array([1.0, 0.5, 0.0]), np.array([320.0, 240.0]), yaw=0.46)
    assert gimbal.pitch == pytest.approx(np.deg2rad(-45.0))
    gimbal = PDGimbal()
    gimbal.reset(np.deg2rad(30))
    assert gimbal.pitch == pytest.approx(np.deg2rad(15.0))


def test_lost_subject_commands_zero():
    cmd = PDGimbal().step(np.array([np.nan, 1.0]), np.array([320, 240.0]), K, 0.25)
    assert cmd.yaw_rate == 0.0 and cmd.pitch_rate == 0.0
