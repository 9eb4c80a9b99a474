"""Rotation-only camera labels (issue #14): the stage-4 fallback when SfM fails or has no baseline.

Known answers on hand-made geometry, then the real stages on rendered clips: a camera that only
rotates, a low-parallax follow, and SfM-able clips where both paths must agree on ω."""

import time
from dataclasses import replace

import numpy as np
import pytest

from mimicam.datasets import sfm
from mimicam.datasets.geometry import intrinsics, look_at, project, rotation_exp
from mimicam.datasets.labels import label_errors, relative_error
from mimicam.datasets.pipeline import ClipRejected, load_npz
from mimicam.datasets.rotation import (
    Candidate,
    angle_deg,
    bearings,
    camera_centres_from_subject,
    choose_chain,
    longest_chain,
    pair_candidates,
    rotation_ransac,
)
from mimicam.datasets.sfm import CameraStage, SfMError

K = intrinsics(320, 240, 70.0)


# ------------------------------------------------------------------------------ known answers

def _scene(rng, n=400, depth=(8.0, 40.0)):
    """World points in front of a camera at the origin looking along +z (camera axes = world axes)."""
    z = rng.uniform(*depth, n)
    x = rng.uniform(-0.7, 0.7, n) * z
    y = rng.uniform(-0.5, 0.5, n) * z
    return np.c_[x, y, z]


def _pixels(X, R_c2w, c):
    uv, z = project(X, K, R_c2w, c)
    return uv, z


def test_rotation_ransac_recovers_rotation_despite_outliers():
    rng = np.random.default_rng(0)
    b1 = bearings(np.c_[rng.uniform(0, 320, 300), rng.uniform(0, 240, 300)], K)
    R = rotation_exp(np.array([0.05, -0.12, 0.02]))
    b2 = b1 @ R.T
    b2[:60] = bearings(np.c_[rng.uniform(0, 320, 60), rng.uniform(0, 240, 60)], K)  # 20 % outliers
    R_est, inl = rotation_ransac(b1, b2, 1.0 / K[0, 0], rng=rng)
    assert angle_deg(R_est @ R.T) < 1e-6
    assert inl[60:].all() and inl[:60].mean() < 0.1


def test_pair_candidates_rotation_when_no_parallax_essential_when_there_is():
    rng = np.random.default_rng(1)
    X = _scene(rng)
    R1 = np.eye(3)
    R2 = rotation_exp(np.array([0.02, 0.08, -0.01]))  # cam-to-world of the second camera
    p1, _ = _pixels(X, R1, np.zeros(3))
    noise = lambda: rng.normal(0, 0.15, p1.shape)  # noqa: E731
    # pure rotation: the rotation model, rotation exact
    p2, _ = _pixels(X, R2, np.zeros(3))
    c = pair_candidates(p1 + noise(), p2 + noise(), K, rng=rng)
    rel = R2.T @ R1  # x2 = R2ᵀ R1 x1
    assert c and c[0].model == "rotation" and angle_deg(c[0].R @ rel.T) < 0.05
    # a sideways step of 1 m with points 8-40 m away: the essential matrix, same rotation
    p2, _ = _pixels(X, R2, np.array([1.0, 0.0, 0.2]))
    c = pair_candidates(p1 + noise(), p2 + noise(), K, rng=rng)
    assert c and c[0].model == "essential" and angle_deg(c[0].R @ rel.T) < 0.1
    # too few tracks: no hypothesis
    assert pair_candidates(p1[:10], p2[:10], K) == []


def test_choose_chain_picks_the_hypotheses_the_skip_pairs_confirm():
    step = rotation_exp(np.array([0.0, 0.1, 0.0]))
    wrong = rotation_exp(np.array([0.0, 0.0, 0.1]))
    good, bad = Candidate(step, None, 10.0, 100, "essential"), Candidate(wrong, None, 9.0, 100, "essential")
    skip = [Candidate(step @ step, None, 10.0, 100, "essential")]
    # pair 1 is ambiguous and its wrong solution fits better; the skip pairs (0, 2) and (1, 3) decide
    pick = choose_chain([[good], [bad, good], [good]], [skip, skip])
    assert pick == [0, 1, 0]
    # without skip pairs the better fit wins; a failed pair is -1
    assert choose_chain([[good], [bad, good], []], [[], []]) == [0, 0, -1]


def test_longest_chain():
    assert longest_chain(np.array([True, True, False, True, True, True])) == (3, 7)
    assert longest_chain(np.zeros(3, bool)) == (0, 1)


def test_camera_centres_from_subject_known_pose(skeleton):
    kp = skeleton(np.array([[2.0, 1.0]]), np.array([0.3]))  # (1, 13, 3)
    eye = np.array([-4.0, -3.0, 2.5])
    R = look_at(eye, kp[0].mean(0))[None]
    uv, _ = project(kp[0], K, R[0], eye)
    c = camera_centres_from_subject(R, kp, uv[None], np.ones((1, 13)), K)
    np.testing.assert_allclose(c[0], eye, atol=1e-6)
    assert np.isnan(camera_centres_from_subject(R, kp, uv[None], np.zeros((1, 13)), K)).all()


def test_relative_error():
    assert relative_error(np.array([0.01, 0.02, 0.03]), np.array([0.4, 0.5, 0.6])) == pytest.approx(0.04)
    assert np.isnan(relative_error(np.array([0.01]), np.array([0.0])))


# -------------------------------------------------------------------------- rendered clips

def _cache(clip, size, root, run_stages):
    """Stage 1-2 caches (ingest at 4 fps, gt perception) of a rendered clip, renamed c0."""
    c0 = replace(clip, clip_id="c0")
    run_stages([c0], root, size=size, maps=False)
    return c0


def _omega_errors(z):
    w, _ = label_errors(z["camera_motion"], z["camera_motion_gt"], z["valid"])
    g = z["camera_motion_gt"][z["valid"], :3]
    return w, np.linalg.norm(g, axis=1)


def _within(w, g_norm, label):
    med, rel = float(np.median(w)), relative_error(w, g_norm)
    print(f"{label}: median |Δω| {med:.4f} rad/s, median |ω_gt| {np.median(g_norm):.3f} rad/s, relative {rel:.1%}")
    assert med <= 0.02 or rel <= 0.05, (med, rel)
    return med, rel


def test_pan_on_the_spot_takes_the_rotation_path(tmp_path, pan_clip, run_stages, monkeypatch):
    clip = _cache(pan_clip.clip, pan_clip.size, tmp_path, run_stages)

    def no_sfm(*a, **k):
        raise AssertionError("SfM must not run on a clip without baseline")

    monkeypatch.setattr(sfm, "run_sfm", no_sfm)
    t0 = time.perf_counter()
    info = CameraStage(num_threads=1).run(clip, tmp_path)  # the default config: pose_source sfm
    secs = time.perf_counter() - t0
    z = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    assert info["pose_source"] == str(z["pose_source"]) == "rotation_only"
    assert "baseline too small" in str(z["fallback_reason"]) and (z["parallax"] < 0.002).all()
    assert z["valid"].all() and info["frames"] == 16 and int(z["sfm_n_registered"]) == 0
    w, g = _omega_errors(z)
    _within(w, g, f"pan, rotation-only ({secs:.1f} s)")
    assert np.median(w) < 0.005  # measured 0.0006
    # the direction is unknown: the rest convention (forward), flagged per frame
    np.testing.assert_allclose(z["camera_motion"][:, 3:6], np.tile([0.0, 0.0, 1.0], (16, 1)))
    assert not z["direction_valid"].any() and np.allclose(z["t_c2w"], 0.0)
    # height from perception as on every path; the shot from the subject-placed camera (GT keypoints)
    per = load_npz(tmp_path / "stages" / "perception" / "c0.npz")
    np.testing.assert_allclose(z["camera_motion"][:, 6], per["bbox_xywh"][:, 3] / 240, rtol=1e-6)
    assert np.isfinite(z["shot"]).all()
    np.testing.assert_allclose(z["shot"], z["shot_gt"], atol=0.05)


def test_low_parallax_follow_takes_the_rotation_path(tmp_path, far_follow_clip, run_stages, monkeypatch):
    clip = _cache(far_follow_clip.clip, far_follow_clip.size, tmp_path, run_stages)
    monkeypatch.setattr(sfm, "run_sfm", lambda *a, **k: (_ for _ in ()).throw(AssertionError("no SfM")))
    CameraStage(num_threads=1).run(clip, tmp_path)
    z = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    assert str(z["pose_source"]) == "rotation_only" and z["valid"].all()
    w, g = _omega_errors(z)
    _within(w, g, "far follow (25 m, drifting 0.1 m/s), rotation-only")


def test_sfm_failure_falls_back_and_fallback_off_rejects(tmp_path, far_follow_clip, run_stages, monkeypatch):
    clip = _cache(far_follow_clip.clip, far_follow_clip.size, tmp_path, run_stages)

    def fail(*a, **k):
        raise SfMError("no model")

    monkeypatch.setattr(sfm, "run_sfm", fail)
    # no parallax test (max_parallax null): SfM runs, fails, the rotation path labels the clip
    CameraStage(max_parallax=None).run(clip, tmp_path)
    z = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    assert str(z["pose_source"]) == "rotation_only" and str(z["fallback_reason"]) == "SfM failed: no model"
    with pytest.raises(ClipRejected, match="no model"):
        CameraStage(rotation_fallback=False).run(clip, tmp_path)


def test_rotation_path_too_short_rejects_with_both_reasons(tmp_path, far_follow_clip, run_stages):
    clip = _cache(far_follow_clip.clip, far_follow_clip.size, tmp_path, run_stages)
    with pytest.raises(ClipRejected, match="baseline too small.*rotation-only fallback: longest chain"):
        CameraStage(min_frames=17).run(clip, tmp_path)


def test_rotation_path_agrees_with_sfm_where_sfm_works(tmp_path, stage_caches, run_stages):
    """A follow clip SfM reconstructs (8 frames, 320x240): both paths against GT and each other."""
    root = tmp_path / "b"
    clip = stage_caches.copy_to(root)[0]
    assert clip.meta["styles"] == ["follow"]
    t0 = time.perf_counter()
    info = CameraStage(num_threads=1, first_octave=-1, max_num_features=2048, min_frames=6).run(clip, root)
    t_sfm = time.perf_counter() - t0
    assert info["pose_source"] == "sfm"  # parallax: the fallback does not trigger
    a = load_npz(root / "stages" / "camera" / "clip0.npz")
    t0 = time.perf_counter()
    CameraStage(pose_source="rotation_only", min_frames=6).run(clip, root)
    t_rot = time.perf_counter() - t0
    b = load_npz(root / "stages" / "camera" / "clip0.npz")
    assert str(b["pose_source"]) == "rotation_only" and b["valid"].all()
    both = a["valid"] & b["valid"]
    gap = np.linalg.norm(a["camera_motion"][both, :3] - b["camera_motion"][both, :3], axis=1)
    g = np.linalg.norm(a["camera_motion_gt"][both, :3], axis=1)
    print(f"\nfollow 320x240: SfM {t_sfm:.1f} s, rotation path {t_rot:.1f} s")
    _within(*_omega_errors(a), "follow, SfM vs GT")
    _within(*_omega_errors(b), "follow, rotation path vs GT")
    _within(gap, g, "follow, SfM vs rotation path")


@pytest.mark.slow
def test_rotation_path_agrees_with_sfm_on_orbit(tmp_path, orbit_clip, run_stages):
    """The SfM fixture of test_sfm (orbiting, 16 frames, 640x480): ω of both paths."""
    clip = _cache(orbit_clip, (640, 480), tmp_path, run_stages)
    CameraStage(num_threads=2, max_num_features=2048).run(clip, tmp_path)
    a = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    assert str(a["pose_source"]) == "sfm"
    CameraStage(pose_source="rotation_only").run(clip, tmp_path)
    b = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    both = a["valid"] & b["valid"]
    gap = np.linalg.norm(a["camera_motion"][both, :3] - b["camera_motion"][both, :3], axis=1)
    _within(*_omega_errors(a), "orbit, SfM vs GT")
    _within(*_omega_errors(b), "orbit, rotation path vs GT")
    _within(gap, np.linalg.norm(a["camera_motion_gt"][both, :3], axis=1), "orbit, SfM vs rotation path")


def test_build_summary_and_report_name_the_pose_path(tmp_path, pan_clip, stage_caches, run_stages):
    from mimicam.datasets.build import build

    root = tmp_path / "b"
    clips = stage_caches.copy_to(root)[:1]  # clip0 (follow): GT poses
    pan = replace(pan_clip.clip, clip_id="pan")
    run_stages([pan], root, size=pan_clip.size, maps=False)
    stages = [CameraStage(min_frames=6, pose_source="gt")]
    build(clips, stages, None, root, {}, progress=False)
    summary = build([pan], [CameraStage(num_threads=1)], None, root, {}, progress=False)
    md = (root / "build_summary.md").read_text()
    assert "Pose paths: rotation_only 1" in md and "| pan | built |  | 16 |  | rotation_only |" in md
    assert summary["clips"][0]["pose_source"] == "rotation_only"
    rep = summary["label_accuracy"]
    row = rep["clips"][0]
    assert row["pose_source"] == "rotation_only" and row["direction_frames"] == 0 and np.isnan(row["dir_err_deg"])
    assert row["within"] and row["omega_err_rel"] < 0.05 and rep["pose_sources"] == {"rotation_only": 1}
    assert "| pan | follow | 16 |" in (root / "label_accuracy.md").read_text()
    # a gt clip is not in the accuracy report (its labels are GT), but the summary names its path
    s2 = build(clips, stages, None, root, {}, progress=False)
    assert s2["clips"][0]["pose_source"] == "gt"


def test_clip_parallax_survives_losing_every_track():
    """A frame pair whose tracks all vanish (texture gone after the first frame) is NaN, not a crash."""
    from mimicam.datasets.geometry import intrinsics
    from mimicam.datasets.rotation import clip_parallax

    rng = np.random.default_rng(0)
    textured = (rng.random((120, 160)) * 255).astype(np.uint8)
    blank = np.zeros((120, 160), np.uint8)
    out = clip_parallax([textured] + [blank] * 8, intrinsics(160, 120, 70.0), stride=4, min_tracks=5)
    assert np.isnan(out).all()
