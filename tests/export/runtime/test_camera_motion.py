import numpy as np
import pytest

from mimicam.datasets.geometry import intrinsics, project, rotation_exp, yaw_pitch_to_R
from mimicam.export.runtime.camera_motion import (
    level_rotation,
    localize_subject,
    next_waypoint,
    rodrigues,
    screen_height,
    yaw_pitch,
)

K = intrinsics(640, 480, 70.0)


def test_duplicated_formulas_match_geometry():
    rng = np.random.default_rng(0)
    for w in rng.normal(size=(5, 3)):
        np.testing.assert_allclose(rodrigues(w), rotation_exp(w), atol=1e-12)
    for yaw, pitch in [(0.3, -0.2), (-2.5, 0.1), (1.0, -0.7)]:
        R = level_rotation(yaw, pitch)
        np.testing.assert_allclose(R, yaw_pitch_to_R(yaw, pitch), atol=1e-12)
        assert yaw_pitch(R) == pytest.approx((yaw, pitch))


def test_localize_subject_from_box():
    R = yaw_pitch_to_R(0.4, -0.15)
    t = np.array([0.0, 0.0, 2.0])
    centre = t + 7.0 * R[:, 2] + np.array([0.3, -0.2, 0.0])
    centre[2] = 0.9
    head, feet = centre + [0, 0, 0.9], centre - [0, 0, 0.9]  # a 1.8 m person
    uv, _ = project(np.stack([head, feet]), K, R, t)
    h = abs(uv[1, 1] - uv[0, 1])
    box = np.array([uv[:, 0].mean() - 0.2 * h, uv[:, 1].min(), 0.4 * h, h])
    est = localize_subject(box, K, R, t, subject_height=1.8)
    assert np.linalg.norm(est - centre) < 0.15  # small error: the box is taller than f H / depth off-axis
    assert np.all(np.isnan(localize_subject(np.array([0, 0, 0, 0.0]), K, R, t)))


def _setup(dist=6.0):
    R = yaw_pitch_to_R(0.0, 0.0)  # looking along world +x
    p = np.array([0.0, 0.0, 1.5])
    subject = p + np.array([dist, 0, 0])
    return p, R, subject


def test_waypoint_reaches_requested_scale_on_the_ray():
    p, R, subject = _setup(6.0)
    s = screen_height(5.8, K[1, 1], 480)  # ask for the subject as seen from 5.8 m
    wp = next_waypoint(p, R, np.zeros(3), np.array([0, 0, 1.0]), s, subject, K, 480, dt=0.25)
    assert wp.status == "ok"
    np.testing.assert_allclose(wp.position, p + [0.2, 0, 0], atol=1e-9)  # camera z = world +x
    assert wp.predicted_scale == pytest.approx(s)


def test_waypoint_step_is_clamped_and_moves_sideways():
    p, R, subject = _setup(6.0)
    s = screen_height(3.0, K[1, 1], 480)  # much closer: only v_max * dt reachable
    wp = next_waypoint(p, R, np.zeros(3), np.array([0, 0, 1.0]), s, subject, K, 480, dt=0.25, v_max=1.5)
    assert wp.step == pytest.approx(0.375)
    # sideways motion (camera x = screen right = world -y here) keeps the distance: picks the root
    s6 = screen_height(np.hypot(6.0, 0.3), K[1, 1], 480)
    wp = next_waypoint(p, R, np.zeros(3), np.array([1.0, 0, 0]), s6, subject, K, 480, size_tol=0.0)
    np.testing.assert_allclose(wp.position, p + [0, -0.3, 0], atol=1e-9)


def test_orientation_integrates_omega_in_camera_frame():
    p, R, subject = _setup()
    omega = np.array([0.0, 0.4, 0.0])  # about camera y (down): the view turns right
    wp = next_waypoint(p, R, omega, np.array([0, 0, 1.0]), 0.2, subject, K, 480, dt=0.25)
    np.testing.assert_allclose(wp.R_c2w, R @ rotation_exp(omega * 0.25), atol=1e-12)
    assert wp.yaw == pytest.approx(-0.1)
    assert wp.pitch == pytest.approx(0.0, abs=1e-12)


def test_nan_output_holds_position():
    p, R, subject = _setup()
    wp = next_waypoint(p, R, np.zeros(3), np.array([np.nan, 0, 1]), 0.2, subject, K, 480)
    assert wp.status == "hold:nan"
    np.testing.assert_allclose(wp.position, p)


def test_sideways_motion_keeps_moving_within_size_tolerance():
    p, R, subject = _setup(5.0)
    s = screen_height(5.0, K[1, 1], 480)  # keep the current size while moving screen-right
    wp = next_waypoint(p, R, np.zeros(3), np.array([1.0, 0, 0]), s, subject, K, 480, dt=0.25, size_tol=0.03)
    assert wp.step == pytest.approx(0.375)  # the pure size search would stay at 0
    assert abs(wp.predicted_scale - s) <= 0.03 * s
    still = next_waypoint(p, R, np.zeros(3), np.array([1.0, 0, 0]), s, subject, K, 480, size_tol=0.0)
    assert still.step == pytest.approx(0.0)


def test_framing_recovers_the_orbit_speed_from_omega():
    """An orbit at radius r turning at ω about the vertical: keeping the subject where it is on screen
    takes a step of about ω r Δt sideways; the size-only search cannot tell any step in its tolerance."""
    r, dt = 6.0, 0.25
    p, R, subject = _setup(r)
    uv_now, _ = project(subject[None], K, R, p)
    s = screen_height(r, K[1, 1], 480)
    for w in (0.2, 0.4):  # rad/s: moving screen-right, the camera turns left (-ω_y, y points down)
        omega = np.array([0.0, -w, 0.0])
        wp = next_waypoint(p, R, omega, np.array([1.0, 0, 0]), s, subject, K, 480, dt=dt, v_max=8.0,
                           screen_now=uv_now[0], framing_weight=4.0)
        assert wp.step == pytest.approx(w * r * dt, rel=0.15)
        assert wp.goal_step == np.inf  # a per-step target: no braking towards it



def test_radial_gain_holds_an_orbit_radius_and_keeps_the_framing():
    """A tangent step alone drifts outwards (r sqrt(1 + (ωΔt)²)); the line-of-sight correction takes that
    share of the distance error back without moving the subject on screen."""
    r, dt, w = 6.0, 0.25, 0.4
    p, R, subject = _setup(r)
    uv_now, _ = project(subject[None], K, R, p)
    s = screen_height(r, K[1, 1], 480)
    omega = np.array([0.0, -w, 0.0])
    kw = dict(dt=dt, v_max=8.0, screen_now=uv_now[0], framing_weight=4.0)
    plain = next_waypoint(p, R, omega, np.array([1.0, 0, 0]), s, subject, K, 480, **kw)
    held = next_waypoint(p, R, omega, np.array([1.0, 0, 0]), s, subject, K, 480, radial_gain=1.0, **kw)
    d_plain = np.linalg.norm(plain.position - subject)
    d_held = np.linalg.norm(held.position - subject)
    assert d_plain > r + 0.01  # the spiral
    assert d_held == pytest.approx(r, abs=1e-6)  # gain 1: the whole error, along the line of sight
    # on the same ray from the subject: its screen position from the new pose does not change
    u1, u2 = plain.position - subject, held.position - subject
    np.testing.assert_allclose(u1 / np.linalg.norm(u1), u2 / np.linalg.norm(u2), atol=1e-9)
    half = next_waypoint(p, R, omega, np.array([1.0, 0, 0]), s, subject, K, 480, radial_gain=0.5, **kw)
    assert np.linalg.norm(half.position - subject) == pytest.approx(r + 0.5 * (d_plain - r), abs=1e-6)

def test_coast_keeps_going_when_the_size_is_unknown():
    p, R, subject = _setup(5.0)
    held = next_waypoint(p, R, np.zeros(3), np.array([0, 0, 1.0]), 0.0, subject, K, 480)
    assert held.status == "hold:scale" and held.step == 0.0
    wp = next_waypoint(p, R, np.zeros(3), np.array([0, 0, 1.0]), 0.0, subject, K, 480, v_max=8.0, coast_step=0.7)
    assert wp.status == "coast" and wp.step == pytest.approx(0.7)
    assert np.allclose(wp.position - p, 0.7 * R[:, 2])


def test_speed_weight_keeps_a_far_approach_going():
    """Far away a 1 m step changes the subject's size by ~7 %, less than a rounded box height: asked for
    the size it has now, the size search stops; the pull to the current speed keeps the step."""
    p, R, subject = _setup(15.0)
    uv_now, _ = project(subject[None], K, R, p)
    s = screen_height(15.0, K[1, 1], 480)
    kw = dict(dt=0.25, v_max=8.0, screen_now=uv_now[0], framing_weight=4.0, speed_now=4.0)
    fwd = np.array([0, 0, 1.0])
    assert next_waypoint(p, R, np.zeros(3), fwd, s, subject, K, 480, **kw).step == pytest.approx(0.0, abs=1e-9)
    kept = next_waypoint(p, R, np.zeros(3), fwd, s, subject, K, 480, speed_weight=1.0, **kw)
    assert 0.7 < kept.step <= 1.0  # 4 m/s x 0.25 s = 1 m, less the size error's share
    # near the subject the size weighs more: the same pull keeps only about half the step
    p2, R2, subject2 = _setup(3.0)
    s2 = screen_height(3.0, K[1, 1], 480)
    uv2, _ = project(subject2[None], K, R2, p2)
    kw2 = kw | {"screen_now": uv2[0]}
    near = next_waypoint(p2, R2, np.zeros(3), fwd, s2, subject2, K, 480, speed_weight=1.0, **kw2)
    assert near.step < 0.6


def test_coast_does_not_brake():
    p, R, subject = _setup(5.0)
    wp = next_waypoint(p, R, np.zeros(3), np.array([0, 0, 1.0]), 0.0, subject, K, 480, v_max=8.0, coast_step=0.7)
    assert wp.goal_step == np.inf  # a fly-through that has passed its subject keeps its speed
