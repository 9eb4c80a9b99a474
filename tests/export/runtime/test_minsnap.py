import numpy as np
import pytest

from mimicam.export.runtime.minsnap import (
    MinSnapPlanner,
    Trajectory,
    allocate_times,
    snap_hessian,
    solve_minsnap,
)


def test_rest_to_rest_segment_matches_closed_form():
    # 1-D rest-to-rest on [0, T]: x(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 (tau = t / T)
    T = 2.0
    wp = np.zeros((2, 4))
    wp[1] = [3.0, -1.0, 0.5, 0.7]
    traj = Trajectory(solve_minsnap(wp, np.array([T])), np.array([T]))
    t = np.linspace(0, T, 41)
    tau = t / T
    shape = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    np.testing.assert_allclose(traj.evaluate(t), shape[:, None] * wp[1], atol=1e-9)


def test_snap_hessian_integrates_squared_snap():
    T = 1.3
    c = np.random.default_rng(0).normal(size=8)
    t = np.linspace(0, T, 20001)
    snap = sum(c[j] * j * (j - 1) * (j - 2) * (j - 3) * t ** (j - 4) for j in range(4, 8))
    numeric = np.trapezoid(snap**2, t)
    assert c @ snap_hessian(T) @ c == pytest.approx(numeric, rel=1e-6)


def test_waypoints_and_continuity_hold():
    rng = np.random.default_rng(1)
    wp = np.cumsum(rng.normal(size=(5, 4)), axis=0)
    T = np.array([1.0, 1.5, 0.8, 1.2])
    coeffs = solve_minsnap(wp, T, start_vel=np.array([0.3, 0, 0, 0]))
    traj = Trajectory(coeffs, T)
    knots = np.concatenate([[0], np.cumsum(T)])
    np.testing.assert_allclose(traj.evaluate(knots), wp, atol=1e-8)
    np.testing.assert_allclose(traj.evaluate(0.0, 1)[0], [0.3, 0, 0, 0], atol=1e-8)
    np.testing.assert_allclose(traj.evaluate(knots[-1], 1)[0], 0, atol=1e-8)
    eps = 1e-7
    for d in range(1, 7):  # 1..3 imposed, 4..6 follow from optimality (the snap optimum is C^6)
        left = traj.evaluate(knots[1:-1] - eps, d)
        right = traj.evaluate(knots[1:-1] + eps, d)
        scale = 1 + np.abs(left).max()
        assert np.abs(left - right).max() / scale < 1e-4, f"derivative {d} jumps"


def test_extra_freedom_lowers_cost():
    # imposing C^6 continuity (no freedom left) must give the same optimum as the C^3 QP
    wp = np.array([[0, 0, 0, 0], [1, 2, 0, 0], [3, 1, 1, 0.5]], float)
    T = np.array([1.0, 1.0])
    a = solve_minsnap(wp, T, continuity=3)
    b = solve_minsnap(wp, T, continuity=6)
    np.testing.assert_allclose(a, b, atol=1e-7)


def test_time_extension_respects_limits():
    planner = MinSnapPlanner(v_max=1.5, a_max=2.5)
    wp = np.array([[0, 0, 2, 0], [1.0, 0.2, 2, 0.1]])
    traj = planner.plan(wp, durations=np.array([1.0]))  # too short for 1 m rest-to-rest at a_max
    assert traj.status == "extended" and traj.iterations > 1
    v, a = planner.max_speed_acc(traj)
    assert v <= 1.5 + 1e-6 and a <= 2.5 + 1e-6
    assert traj.duration == pytest.approx(1.0 * 1.2 ** (traj.iterations - 1))
    np.testing.assert_allclose(traj.evaluate(traj.duration)[0], wp[1], atol=1e-9)


def test_infeasible_after_five_tries_hovers():
    planner = MinSnapPlanner()
    wp = np.array([[0, 0, 2, 0], [20.0, 0, 2, 0]])
    traj = planner.plan(wp, durations=np.array([0.25]))
    assert traj.is_hover and traj.status == "hover:infeasible" and traj.iterations == 5
    np.testing.assert_allclose(traj.evaluate([0, 0.1, 0.25]), np.tile(wp[0], (3, 1)))
    np.testing.assert_allclose(traj.evaluate(0.1, 1), 0)


def test_nan_falls_back_to_hover():
    planner = MinSnapPlanner()
    wp = np.array([[1, 2, 3, 0.5], [np.nan, 0, 2, 0]])
    traj = planner.plan(wp)
    assert traj.status == "hover:nan"
    np.testing.assert_allclose(traj.evaluate(0.2)[0], wp[0])


def test_safety_sphere_skips_waypoint():
    planner = MinSnapPlanner()
    subject = np.array([5.0, 0, 1])
    wp = np.array([[0, 0, 1, 0], [4.0, 0, 1, 0], [2, 3, 1, 0]], float)  # middle one is 1 m from the subject
    traj = planner.plan(wp, subject=subject)
    assert traj.skipped == [1] and not traj.is_hover
    assert len(traj.durations) == 1
    assert planner.min_distance(traj, subject) >= 2.0
    only_bad = planner.plan(wp[:2], subject=subject)
    assert only_bad.status == "hover:safety"


def test_trajectory_through_sphere_hovers():
    planner = MinSnapPlanner()
    subject = np.array([2.0, 0, 1])
    wp = np.array([[0, 0, 1, 0], [4.0, 0, 1, 0]])  # both ends outside, the straight path crosses it
    assert planner.plan(wp, subject=subject).status == "hover:safety"


def test_time_allocation_trapezoid():
    wp = np.array([[0, 0, 0, 0], [0.9, 0, 0, 0], [10.9, 0, 0, 0]], float)
    T = allocate_times(wp, v_max=1.5, a_max=2.5)
    assert T[0] == pytest.approx(2 * np.sqrt(0.9 / 2.5))  # exactly the ramp distance v^2/a
    assert T[1] == pytest.approx(10 / 1.5 + 1.5 / 2.5)


def test_low_waypoints_are_raised_to_min_height():
    traj = MinSnapPlanner(min_height=0.3).plan(np.array([[0, 0, 1.0, 0], [1.0, 0, -0.5, 0]]))
    assert traj.evaluate(traj.duration)[0, 2] == pytest.approx(0.3)


def test_matching_end_accelerations_give_the_constant_acceleration_parabola():
    """start_acc = end_acc = a with the end state of constant acceleration: the min-snap segment is that
    parabola exactly (its snap is zero), so its peak acceleration is a, not the rest-to-rest bump."""
    T = 0.25
    v0, a = np.array([3.0, 0.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0, 0.0])
    start = np.array([0.0, 0.0, 1.0, 0.0])  # above the minimum height
    wp = np.stack([start, start + v0 * T + 0.5 * a * T**2])
    traj = MinSnapPlanner(v_max=8.0, a_max=4.0).plan(wp, np.array([T]), start_vel=v0, start_acc=a,
                                                      end_vel=v0 + a * T, end_acc=a)
    t = np.linspace(0, T, 11)
    np.testing.assert_allclose(traj.evaluate(t), start + v0 * t[:, None] + 0.5 * a * t[:, None] ** 2, atol=1e-9)
    np.testing.assert_allclose(traj.evaluate(t, 2), np.repeat(a[None], 11, 0), atol=1e-7)
    rest = MinSnapPlanner(v_max=8.0, a_max=4.0).plan(wp, np.array([T]), start_vel=v0, end_vel=v0 + a * T)
    assert np.abs(rest.evaluate(t, 2)[:, 1]).max() > 1.8 * a[1]  # the same change with zero end accelerations


def test_segment_options_are_checked():
    with pytest.raises(ValueError, match="segment_accel"):
        MinSnapPlanner(segment_accel="smooth")
    with pytest.raises(ValueError, match="dv_share"):
        MinSnapPlanner(dv_share=1.5)
    # one feasibility check: no time extension
    wp = np.array([[0, 0, 0, 0], [100.0, 0, 0, 0]])
    assert MinSnapPlanner(v_max=1.0).plan(wp, np.array([1.0]), max_iters=1).iterations == 1
