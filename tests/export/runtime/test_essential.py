import numpy as np
import pytest

from mimicam.datasets.geometry import intrinsics, rotation_exp, rotation_log
from mimicam.export.runtime.essential import (
    ScaleInitializer,
    flow_to_correspondences,
    motion_from_flow,
    relative_motion,
)

W, H = 640, 480
K = intrinsics(W, H, 70.0)


def synthetic_flow(R01, c, seed=0, noise_px=0.05, grid=(20, 40)):
    """Flow map (2, 20, 40), cells per interval, of a random point cloud (one point per cell, random
    depth 4-15 m) seen from camera 0 (identity) and camera 1 (orientation R01, centre c, cam-0 frame)."""
    rng = np.random.default_rng(seed)
    h, w = grid
    u = (np.arange(w) + 0.5) * W / w
    v = (np.arange(h) + 0.5) * H / h
    uu, vv = np.meshgrid(u, v)  # (h, w)
    rays = np.stack([uu, vv, np.ones_like(uu)], -1) @ np.linalg.inv(K).T  # (h, w, 3)
    X = rays * rng.uniform(4, 15, size=(h, w, 1))
    x1 = (X - c) @ R01  # R01^T (X - c)
    uv1 = (x1[..., :2] / x1[..., 2:]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    d = uv1 - np.stack([uu, vv], -1) + rng.normal(scale=noise_px, size=uv1.shape)
    return np.stack([d[..., 0] / (W / w), d[..., 1] / (H / h)]).astype(np.float32)  # (2, h, w)


def _angle_deg(a, b):
    return np.rad2deg(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_correspondences_sample_cells_exactly():
    flow = np.random.default_rng(1).normal(size=(2, 20, 40)).astype(np.float32)
    p0, p1 = flow_to_correspondences(flow, (W, H), 800)
    assert p0.shape == (800, 2)
    d = (p1 - p0).reshape(20, 40, 2)
    np.testing.assert_allclose(d[..., 0], flow[0] * W / 40, atol=1e-4)
    np.testing.assert_allclose(d[..., 1], flow[1] * H / 20, atol=1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_motion_recovered_from_synthetic_flow(seed):
    rng = np.random.default_rng(100 + seed)
    w = rng.normal(scale=0.03, size=3)
    R01 = rotation_exp(w)
    c = rng.normal(size=3)
    c = 0.35 * c / np.linalg.norm(c)
    est = motion_from_flow(synthetic_flow(R01, c, seed), K, (W, H))
    assert est.ok and est.inliers > 600
    rot_err = np.rad2deg(np.linalg.norm(rotation_log(est.R.T @ R01)))
    assert rot_err < 1.0, rot_err
    assert _angle_deg(est.direction, c) < 3.0


def test_degenerate_inputs_are_reported():
    pts = np.random.default_rng(0).uniform(0, 400, size=(100, 2))
    est = relative_motion(pts, pts + 0.01, K)  # (almost) no motion
    assert not est.ok and est.reason == "no parallax"
    assert relative_motion(pts[:5], pts[:5] + 3, K).reason == "too few points"


def test_scale_from_known_backward_move():
    # thesis: 2 m backwards with 10 images → 9 pairs of 2/9 m each along camera -z
    init = ScaleInitializer()
    step = np.array([0.0, 0.0, -2.0 / 9])
    for i in range(9):
        R01 = rotation_exp(np.array([0.0, 0.004 * (i - 4), 0.0]))
        est = motion_from_flow(synthetic_flow(R01, step, seed=10 + i), K, (W, H))
        assert est.ok
        init.add(step, est.direction)
    assert init.scale == pytest.approx(2.0 / 9, rel=0.02)
    assert not init.add(step, -step)  # a flipped estimate is rejected
    assert init.rejected == 1
    np.testing.assert_allclose(init.metric(np.array([0, 0, -1.0])), [0, 0, -init.scale])


def test_scale_requires_pairs():
    with pytest.raises(RuntimeError, match="no accepted pair"):
        _ = ScaleInitializer().scale


def test_cheirality_choice_matches_recover_pose():
    import cv2

    from mimicam.export.runtime.essential import _cheirality

    R01 = rotation_exp(np.array([0.01, -0.02, 0.005]))
    p0, p1 = flow_to_correspondences(synthetic_flow(R01, np.array([0.2, 0.05, -0.25]), seed=5), (W, H))
    E, mask = cv2.findEssentialMat(p0, p1, K, method=cv2.RANSAC, prob=0.999, threshold=1.0)
    inl = mask.ravel().astype(bool)
    _, R_cv, t_cv, _ = cv2.recoverPose(E[:3], p0[inl], p1[inl], K)
    _, R, t = _cheirality(E[:3], p0[inl], p1[inl], K)
    np.testing.assert_allclose(R, R_cv, atol=1e-9)
    np.testing.assert_allclose(t, t_cv.ravel(), atol=1e-9)


def test_flow_waypoints_follow_a_known_path():
    from mimicam.export.runtime.essential import flow_waypoints
    from mimicam.export.runtime.minsnap import MinSnapPlanner

    # 5 predicted intervals of a camera moving 0.3 m to its right and turning slightly left each time
    step_R = rotation_exp(np.array([0.0, -0.02, 0.0]))
    step_c = np.array([0.3, 0.0, 0.05])
    flows = np.stack([synthetic_flow(step_R, step_c, seed=20 + i) for i in range(5)])
    R0 = np.eye(3)
    p0 = np.array([0.0, 0.0, 2.0])  # above the planner's minimum height
    pos, rot, ok = flow_waypoints(flows, K, (W, H), p0, R0, scale=float(np.linalg.norm(step_c)))
    assert all(ok)
    p_true, R_true = p0.copy(), R0.copy()
    for i in range(5):
        p_true = p_true + R_true @ step_c
        R_true = R_true @ step_R
        assert np.linalg.norm(pos[i] - p_true) < 0.05 * (i + 1)
        assert np.rad2deg(np.linalg.norm(rotation_log(rot[i].T @ R_true))) < 1.0
    # and the min-snap planner flies through them (yaw of the optical axis as the fourth axis)
    yaw = np.arctan2(rot[:, 1, 2], rot[:, 0, 2])
    wp = np.concatenate([[[*p0, np.arctan2(R0[1, 2], R0[0, 2])]], np.c_[pos, yaw]])
    traj = MinSnapPlanner().plan(wp)
    assert not traj.is_hover
    knots = np.concatenate([[0], np.cumsum(traj.durations)])
    np.testing.assert_allclose(traj.evaluate(knots)[:, :3], wp[:, :3], atol=1e-6)
