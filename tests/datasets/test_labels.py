"""Camera-motion labels, shot features (on the renderer's subject) and the accuracy report on
hand-made trajectories."""

import numpy as np
import pytest

from mimicam.datasets.geometry import intrinsics, look_at, project, rotation_exp
from mimicam.datasets.labels import (
    angular_velocity,
    camera_motion_labels,
    label_accuracy_report,
    report_markdown,
    shot_features,
    velocity_direction,
)


def _yawing(T=12, fps=4.0, rate=0.3):
    ts = np.arange(T) / fps
    R0 = look_at(np.zeros(3), np.array([1.0, 0.0, 0.0]))  # level camera looking along +x
    R = np.stack([rotation_exp(np.array([0.0, 0.0, rate * t])) @ R0 for t in ts])
    return R, ts


def test_constant_yaw_rate_gives_omega_about_camera_minus_y():
    R, ts = _yawing(rate=0.3)
    w = angular_velocity(R, ts)
    # world z (up) is camera -y for a level camera: a left turn (+yaw) is ω = (0, -0.3, 0)
    np.testing.assert_allclose(w, np.tile([0.0, -0.3, 0.0], (len(ts), 1)), atol=1e-9)


def test_uneven_sampling_is_a_central_difference():
    ts = np.array([0.0, 0.25, 0.75, 1.0])
    R0 = look_at(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    R = np.stack([rotation_exp(np.array([0.0, 0.0, 0.5 * t])) @ R0 for t in ts])
    np.testing.assert_allclose(angular_velocity(R, ts)[:, 1], -0.5, atol=1e-9)


def test_straight_line_direction_and_rest():
    T, fps = 10, 4.0
    ts = np.arange(T) / fps
    R = np.tile(look_at(np.zeros(3), np.array([1.0, 0.0, 0.0])), (T, 1, 1))
    c = np.zeros((T, 3))
    c[:6, 1] = 2.0 * ts[:6]           # moves towards world +y (camera -x: screen left) ...
    c[6:, 1] = c[5, 1]                # ... then stops
    d, speed = velocity_direction(R, c, ts)
    np.testing.assert_allclose(d[:5], np.tile([-1.0, 0.0, 0.0], (5, 1)), atol=1e-9)
    assert speed[7] == 0.0
    np.testing.assert_allclose(d[7:], np.tile([-1.0, 0.0, 0.0], (3, 1)), atol=1e-9)  # previous direction


def test_rest_at_start_is_forward():
    T = 5
    ts = np.arange(T) / 4.0
    R = np.tile(np.eye(3), (T, 1, 1))
    d, _ = velocity_direction(R, np.zeros((T, 3)), ts)
    np.testing.assert_allclose(d, np.tile([0.0, 0.0, 1.0], (T, 1)))


def test_labels_are_scale_free_and_carry_height():
    R, ts = _yawing(T=8)
    c = np.stack([np.cos(ts), np.sin(ts), 0.1 * ts], -1)
    h = np.linspace(100, 140, len(ts))
    a = camera_motion_labels(R, c, ts, h, 480)
    b = camera_motion_labels(R, 37.0 * c + 5.0, ts, h, 480)
    np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(a[:, 6], h / 480)
    np.testing.assert_allclose(np.linalg.norm(a[:, 3:6], axis=1), 1.0)


def _head_to_feet(kp):
    return float(np.linalg.norm(kp[0] - 0.5 * (kp[11] + kp[12])))


@pytest.fixture
def shot_scene(skeleton):
    K = intrinsics(640, 480, 70.0)
    # the renderer's standing subject at the origin, facing +x (left shoulder at +y), scaled (its
    # proportions are fixed) so that head to feet is 1.75 m
    unit = _head_to_feet(skeleton(np.zeros((1, 2)), np.zeros(1), 1.0)[0])
    kp = skeleton(np.zeros((1, 2)), np.zeros(1), height=1.75 / unit)  # (1, 13, 3)
    assert abs(_head_to_feet(kp[0]) - 1.75) < 1e-9
    centre = kp[0].mean(0)
    eye = np.array([5.0, 2.0, 3.0])
    R = look_at(eye, centre + np.array([0.0, 0.3, 0.2]))[None]
    uv, _ = project(kp[0], K, R[0], eye)
    return K, kp, eye, R, uv[None], centre


def test_shot_feature_world_keypoints(shot_scene):
    K, kp, eye, R, uv, centre = shot_scene
    s = shot_features(uv, kp, "world", R, eye[None], K, (640, 480))
    expect_screen = (uv[0].mean(0) - [320, 240]) / [320, 240]
    np.testing.assert_allclose(s[0, :2], expect_screen, atol=1e-9)
    # subject frame: x forward = world +x, y left = world +y, z up: T_s = eye - centre
    np.testing.assert_allclose(s[0, 2:], eye - centre, atol=1e-9)


def test_shot_feature_camera_frame_pose_with_height_prior(shot_scene):
    K, kp, eye, R, uv, centre = shot_scene
    # a mediapipe-like pose: camera axes, root (hip) relative, metric
    kp_cam = (kp[0] - kp[0, 2]) @ R[0]
    s = shot_features(uv, kp_cam[None], "camera", R, np.zeros((1, 3)), K, (640, 480), height_prior=1.8)
    truth = eye - centre
    # the skeleton is 1.75 m head to feet, the prior 1.8 m: the distance is ~3% long, plus the
    # perspective of the extent estimate: 4.4% measured (4.3% with the former hand-made skeleton)
    assert np.linalg.norm(s[0, 2:] - truth) < 0.06 * np.linalg.norm(truth), (s[0, 2:], truth)


def test_shot_feature_rejects_unknown_frame(shot_scene):
    K, kp, eye, R, uv, _ = shot_scene
    with pytest.raises(ValueError, match="keypoints3d_frame"):
        shot_features(uv, kp, "body", R, eye[None], K, (640, 480))


def test_accuracy_report_flags_bad_clip():
    T = 20
    gt = np.zeros((T, 7))
    gt[:, 1] = -0.3
    gt[:, 5] = 1.0
    good = gt.copy()
    good[:, 1] += 0.005
    bad = gt.copy()
    ang = np.radians(10.0)
    bad[:, 3], bad[:, 5] = np.sin(ang), np.cos(ang)
    clips = [{"clip_id": f"g{i}", "style": "follow", "camera_motion": good, "camera_motion_gt": gt,
              "valid": np.ones(T, bool)} for i in range(5)]
    clips.append({"clip_id": "b", "style": "orbiting", "camera_motion": bad, "camera_motion_gt": gt,
                  "valid": np.ones(T, bool), "registered_ratio": 0.5})
    rep = label_accuracy_report(clips)
    assert rep["styles"]["follow"]["pass"] and rep["styles"]["follow"]["clips"] == 5
    assert rep["styles"]["follow"]["omega_err"] == pytest.approx(0.005)
    assert not rep["styles"]["orbiting"]["pass"]
    assert rep["styles"]["orbiting"]["dir_err_deg"] == pytest.approx(10.0)
    assert [b["clip_id"] for b in rep["beyond"]] == ["b"]
    assert "registered only 50%" in rep["beyond"][0]["why"]
    assert "| follow | 5 | 5 |" in report_markdown(rep)


def test_accuracy_report_relative_omega_error_and_pose_path():
    T = 20
    gt = np.zeros((T, 7))
    gt[:, 1] = -0.4
    gt[:, 5] = 1.0
    sfm_lab = gt.copy()
    sfm_lab[:, 1] += 0.01                     # 0.01 rad/s off: 2.5 % of |ω|
    rot_lab = gt.copy()
    rot_lab[:, 1] += 0.03                     # 0.03 rad/s off: 7.5 %, beyond 0.02
    rot_lab[:, 3:6] = [0.0, 0.0, 1.0]         # direction unknown: the rest convention
    still = gt.copy()
    still[:, :3] = 0.0                        # a camera that does not turn: no relative error
    clips = [{"clip_id": "s", "style": "follow", "camera_motion": sfm_lab, "camera_motion_gt": gt,
              "valid": np.ones(T, bool)},
             {"clip_id": "r", "style": "follow", "camera_motion": rot_lab, "camera_motion_gt": gt,
              "valid": np.ones(T, bool), "pose_source": "rotation_only", "direction_valid": np.zeros(T, bool)},
             {"clip_id": "z", "style": "fly-by", "camera_motion": still, "camera_motion_gt": still,
              "valid": np.ones(T, bool)}]
    rep = label_accuracy_report(clips)
    rows = {r["clip_id"]: r for r in rep["clips"]}
    # the existing keys stay; the relative error and the pose path are added
    assert rows["s"]["omega_err"] == pytest.approx(0.01) and rows["s"]["omega_err_rel"] == pytest.approx(0.025)
    assert rows["s"]["pose_source"] == "sfm" and rows["s"]["dir_err_deg"] == pytest.approx(0.0) and rows["s"]["within"]
    assert rows["r"]["omega_err_rel"] == pytest.approx(0.075) and rows["r"]["pose_source"] == "rotation_only"
    assert np.isnan(rows["r"]["dir_err_deg"]) and rows["r"]["direction_frames"] == 0 and not rows["r"]["within"]
    assert np.isnan(rows["z"]["omega_err_rel"])
    # per style: ω over every frame (median of 0.01 and 0.03 over 40 frames), direction only where measured
    st = rep["styles"]["follow"]
    assert st["omega_err"] == pytest.approx(0.02) and st["omega_err_rel"] == pytest.approx(0.05)
    assert st["dir_err_deg"] == pytest.approx(0.0) and st["frames"] == 2 * T
    assert rep["pose_sources"] == {"sfm": 2, "rotation_only": 1} and rep["thresholds"]["omega_err_rel"] == 0.05
    assert [b["clip_id"] for b in rep["beyond"]] == ["r"] and "rotation-only" in rep["beyond"][0]["why"]
    md = report_markdown(rep)
    assert "| r | follow | 20 | 0.0300 | – | 7.5% | rotation_only |" in md
    assert "| follow | 2 | 1 | 40 | 0.0200 | 0.00 | no | 5.0% |" in md
    assert "Pose paths: rotation_only 1, sfm 2" in md


def test_the_shot_heading_is_smoothed_over_the_strides(skeleton):
    """A walker whose shoulder line swings +-9 degrees with each stride (1.1 s), filmed from 6 m to its left
    by a camera that travels with it: each frame's own Eq. 4.1 frame swings T_s by about a metre, the
    smoothed heading (the builder's, `fps` given) holds it where the camera is; a frame without keypoints
    stays NaN."""
    from mimicam.datasets.geometry import HEADING_SMOOTH_S, camera_in_subject_frame

    fps, T = 4.0, 48
    ts = np.arange(T) / fps
    root = np.stack([1.2 * ts, np.zeros(T)], -1)
    sway = np.radians(9.0) * np.sin(2 * np.pi * ts / 1.1)
    kp = skeleton(root, sway, 1.75)
    eye = kp.mean(1) + np.array([0.0, 6.0, 3.0])
    raw = camera_in_subject_frame(kp, eye)
    smoothed = camera_in_subject_frame(kp, eye, fps)
    assert np.abs(raw[:, 0]).max() > 0.8                                     # the stride's swing, as is
    inner = slice(int(3 * HEADING_SMOOTH_S * fps), T - int(3 * HEADING_SMOOTH_S * fps))
    np.testing.assert_allclose(smoothed[inner], np.tile([0.0, 6.0, 3.0], (len(ts[inner]), 1)), atol=0.05)
    assert np.abs(smoothed[:, 0]).max() < 0.3                                # the clip ends too
    kp[10] = np.nan
    holed = camera_in_subject_frame(kp, eye, fps)
    assert np.isnan(holed[10]).all() and np.isfinite(np.delete(holed, 10, axis=0)).all()
    keep = np.zeros(T, bool)
    keep[inner] = True
    keep[10] = False
    np.testing.assert_allclose(holed[keep], smoothed[keep], atol=0.2)  # one stride sample fewer near 10
