"""Geometric checks of the camera styles on many random subject motions (no rendering)."""

import numpy as np
import pytest

from mimicam.datasets.geometry import STYLE_IDS, camera_in_subject_frame
from mimicam.datasets.synthetic.errors import SynthConfigError
from mimicam.datasets.synthetic.motion import procedural_motion
from mimicam.datasets.synthetic.styles import (
    Limits,
    TrajectoryError,
    camera_yaw,
    make_trajectory,
    pure_frames,
    subject_ref,
)

FPS = 12
MOTIONS = ("walk", "run", "stand_turn", "jump", "gesture")
LIM = Limits()


def _clips(style, n=25, seconds=12.0, motions=MOTIONS):
    """(motion, ref, trajectory) for n random clips of a style; a clip whose subject motion admits
    no trajectory is redrawn (as the generator does)."""
    out = []
    t = np.arange(int(seconds * FPS)) / FPS
    for seed in range(n):
        rng = np.random.default_rng(1000 + seed)
        for _ in range(5):
            m = procedural_motion(rng, t, rng.uniform(1.6, 1.9), motions[seed % len(motions)])
            ref = subject_ref(m)
            try:
                out.append((m, ref, make_trajectory(rng, ref, [style], LIM)))
                break
            except TrajectoryError:
                continue
        else:
            pytest.fail(f"no {style} trajectory for seed {seed}")
    return out


def _assert_limits(m, traj):
    P = traj.positions
    v = np.linalg.norm(np.gradient(P, 1 / FPS, axis=0), axis=1)
    a = np.linalg.norm(np.diff(P, 2, axis=0), axis=1) * FPS ** 2
    assert v.max() <= LIM.v_max * 1.05 and a.max() <= LIM.a_max * 1.05
    d = np.linalg.norm(P - m.centre(), axis=1)
    assert d.min() >= LIM.safety_distance / 1.05


def test_orbit_sweeps_90_degrees_at_constant_radius():
    for m, ref, traj in _clips("orbiting"):
        rel = traj.positions - m.centre()
        ang = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        assert abs(ang[-1] - ang[0]) >= np.deg2rad(90)
        r = np.hypot(rel[:, 0], rel[:, 1])
        assert (r.max() - r.min()) / np.median(r) < 0.2, (r.min(), r.max())
        _assert_limits(m, traj)
        assert (traj.style == STYLE_IDS["orbiting"]).all()


def test_follow_keeps_distance_within_15_percent():
    for m, ref, traj in _clips("follow", motions=("walk", "run")):
        d = np.linalg.norm(traj.positions - m.centre(), axis=1)
        med = np.median(d)
        assert np.all(np.abs(d - med) <= 0.15 * med), (d.min(), d.max(), med)
        # behind or beside the subject, never ahead of it
        Ts = camera_in_subject_frame(m.keypoints3d, traj.positions)
        assert np.mean(Ts[:, 0] < 0.5 * med) > 0.9
        _assert_limits(m, traj)


def test_super_dolly_stays_in_front_moving_backwards():
    for m, ref, traj in _clips("super-dolly", motions=("walk", "run")):
        Ts = camera_in_subject_frame(m.keypoints3d, traj.positions)       # (T, 3)
        assert np.mean(Ts[:, 0] > 0) > 0.95, Ts[:, 0].min()
        v = np.gradient(traj.positions, 1 / FPS, axis=0)
        axis = traj.R_c2w[:, :, 2]                                       # optical axis, world
        backwards = np.einsum("ti,ti->t", v, axis) < 0
        assert backwards.mean() > 0.95
        _assert_limits(m, traj)


def test_fly_by_straight_line_while_yawing():
    for m, ref, traj in _clips("fly-by"):
        P = traj.positions
        c = P.mean(0)
        _, _, vt = np.linalg.svd(P - c)
        resid = np.linalg.norm((P - c) - np.outer((P - c) @ vt[0], vt[0]), axis=1)
        length = np.linalg.norm(P[-1] - P[0])
        assert resid.max() < 0.01 * length
        assert np.ptp(camera_yaw(traj.R_c2w)) >= np.deg2rad(30)
        _assert_limits(m, traj)


def test_fly_through_translates_without_rotating():
    for m, ref, traj in _clips("fly-through"):
        assert np.ptp(camera_yaw(traj.R_c2w)) <= np.deg2rad(5)
        assert np.linalg.norm(traj.positions[-1] - traj.positions[0]) > 10.0
        # the camera passes the subject: the horizontal distance first shrinks then grows
        d = np.linalg.norm((traj.positions - m.centre())[:, :2], axis=1)
        k = int(np.argmin(d))
        assert d[k] < 1.5 and 0 < k < len(d) - 1
        _assert_limits(m, traj)


SHAPES = {
    "fly-through": lambda m, P, R: np.ptp(camera_yaw(R)) <= np.deg2rad(5),
    "orbiting": lambda m, P, R: np.ptp(np.hypot(*(P - m.centre())[:, :2].T)) < 0.2 * np.median(np.hypot(*(P - m.centre())[:, :2].T)),
    "follow": lambda m, P, R: np.ptp(np.linalg.norm(P - m.centre(), axis=1)) < 0.3 * np.median(np.linalg.norm(P - m.centre(), axis=1)),
}


def test_mixed_clips_switch_at_labelled_frames():
    t = np.arange(12 * FPS) / FPS
    checked = 0
    for seed, styles in enumerate([["orbiting", "fly-through"], ["follow", "orbiting"], ["fly-through", "follow"],
                                   ["follow", "super-dolly", "orbiting"], ["orbiting", "follow", "fly-by"]] * 3):
        rng = np.random.default_rng(seed)
        for _ in range(6):
            m = procedural_motion(rng, t, 1.75, "walk")
            ref = subject_ref(m)
            try:
                traj = make_trajectory(rng, ref, styles, LIM)
                break
            except TrajectoryError:
                continue
        else:
            pytest.fail(f"no mixed trajectory {styles}")
        # labels: contiguous segments covering [0, T) in order
        assert traj.segments[0]["start"] == 0 and traj.segments[-1]["end"] == len(t)
        for k, seg in enumerate(traj.segments):
            assert seg["style"] == styles[k]
            assert (traj.style[seg["start"]:seg["end"]] == STYLE_IDS[styles[k]]).all()
            if k:
                assert seg["start"] == traj.segments[k - 1]["end"]
                a, b = seg["transition"]
                assert a < seg["start"] < b                              # the switch is inside the blend
            idx = pure_frames(traj, k)
            if styles[k] in SHAPES and len(idx) >= 6:
                P, R = traj.positions[idx], traj.R_c2w[idx]
                mm = type(m)(m.times[idx], m.body[idx], m.root[idx], m.height, m.kind)
                assert SHAPES[styles[k]](mm, P, R), (styles, k)
                checked += 1
        # continuous position and velocity: bounded acceleration, no jumps
        _assert_limits(m, traj)
    assert checked >= 15


def test_random_camera_motion_and_errors():
    t = np.arange(6 * FPS) / FPS
    rng = np.random.default_rng(0)
    m = procedural_motion(rng, t, 1.75, "walk")
    traj = make_trajectory(rng, subject_ref(m), ["random"], LIM)
    assert (traj.style == -1).all()
    _assert_limits(m, traj)
    with pytest.raises(SynthConfigError, match="unknown style 'dolly-zoom'"):
        make_trajectory(rng, subject_ref(m), ["dolly-zoom"], LIM)
    with pytest.raises(SynthConfigError, match="impossible drone limits"):
        Limits(v_max=0.0)
    with pytest.raises(SynthConfigError, match="too tight"):
        Limits(v_max=0.5)
