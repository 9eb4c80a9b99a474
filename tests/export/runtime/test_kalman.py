import numpy as np
import pytest

from mimicam.export.runtime.kalman import ConstantVelocityKalman


def _track(seed=0, n=80, dt=0.25, noise=0.3):
    rng = np.random.default_rng(seed)
    v = np.array([1.2, -0.5, 0.0])
    truth = np.array([2.0, 1.0, 0.9]) + np.arange(n)[:, None] * dt * v  # (n, 3)
    return truth, truth + rng.normal(scale=noise, size=truth.shape), v, dt


def test_filter_beats_raw_measurements():
    truth, meas, v, dt = _track()
    kf = ConstantVelocityKalman(accel_noise=0.05, meas_std=0.3)
    est, vel, ahead = [], [], []
    for i, z in enumerate(meas):
        if i:
            kf.predict(dt)
        est.append(kf.update(z))
        vel.append(kf.velocity)
        ahead.append(kf.predict_position(dt))
    est, vel, ahead = np.array(est), np.array(vel), np.array(ahead)
    raw_err = np.linalg.norm(meas[20:] - truth[20:], axis=1).mean()
    kf_err = np.linalg.norm(est[20:] - truth[20:], axis=1).mean()
    assert kf_err < 0.6 * raw_err, (kf_err, raw_err)
    np.testing.assert_allclose(vel[40:].mean(axis=0), v, atol=0.15)  # velocity is estimated, not given
    # one-step look-ahead beats holding the last measurement
    ahead_err = np.linalg.norm(ahead[20:-1] - truth[21:], axis=1).mean()
    hold_err = np.linalg.norm(meas[20:-1] - truth[21:], axis=1).mean()
    assert ahead_err < 0.6 * hold_err, (ahead_err, hold_err)


def test_nan_measurement_is_ignored_and_predict_requires_init():
    kf = ConstantVelocityKalman()
    with pytest.raises(RuntimeError):
        kf.predict(0.25)
    kf.update(np.array([1.0, 2.0, 3.0]))
    p = kf.update(np.array([np.nan, 0, 0]))
    np.testing.assert_allclose(p, [1, 2, 3])


def test_nan_before_first_measurement_stays_uninitialised():
    kf = ConstantVelocityKalman()
    assert np.all(np.isnan(kf.update(np.full(3, np.nan))))
    assert not kf.initialised
