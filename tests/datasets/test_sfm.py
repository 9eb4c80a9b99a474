"""Stage 4: gap logic, alignment, and pycolmap SfM on short rendered clips."""

import time
from dataclasses import replace

import cv2
import numpy as np
import pytest

from mimicam.datasets import sfm
from mimicam.datasets.geometry import look_at, rotation_exp, rotation_log
from mimicam.datasets.labels import label_errors
from mimicam.datasets.pipeline import ClipRejected, load_npz
from mimicam.datasets.sfm import (
    CameraStage,
    SfMResult,
    align_to_reference,
    apply_similarity,
    fill_gaps,
    gravity_align,
    interpolate_poses,
)


def _mask(s):
    return np.array([c == "1" for c in s])


def test_fill_gaps_interpolates_short_gaps():
    valid, keep, reason = fill_gaps(_mask("1110011101111"), max_gap=2, min_frames=5)
    assert keep == (0, 13) and valid.all() and reason == ""


def test_fill_gaps_cuts_at_long_gap_and_keeps_longest_run():
    valid, keep, _ = fill_gaps(_mask("11100011111111"), max_gap=2, min_frames=5)
    assert keep == (6, 14)
    assert not valid[3:6].any()
    # unregistered frames at the ends are cut, never extrapolated
    _, keep, _ = fill_gaps(_mask("00111111110"), max_gap=2, min_frames=5)
    assert keep == (2, 10)


def test_fill_gaps_rejects_with_registered_count():
    _valid, keep, reason = fill_gaps(_mask("1100011000111"), max_gap=2, min_frames=5)
    assert keep is None
    assert "registered 7 of 13" in reason and "longest valid run 3" in reason
    _, keep, reason = fill_gaps(np.zeros(6, bool))
    assert keep is None and "registered 0 of 6" in reason


def test_interpolate_poses_slerp_and_lerp():
    R = np.stack([rotation_exp(np.array([0.0, 0.0, a])) for a in (0.0, 0.0, 0.6)])
    t = np.array([[0.0, 0, 0], [9.0, 9, 9], [2.0, 0, 0]])
    reg = np.array([True, False, True])
    Ri, ti = interpolate_poses(R, t, reg, np.ones(3, bool))
    np.testing.assert_allclose(rotation_log(Ri[1]), [0, 0, 0.3], atol=1e-9)
    np.testing.assert_allclose(ti[1], [1.0, 0, 0])


def test_align_to_reference_recovers_similarity_on_a_straight_path():
    rng = np.random.default_rng(0)
    T = 10
    R_ref = np.stack([look_at(np.array([x, 0.0, 5.0]), np.array([x + 7.0, 0.0, 1.0])) for x in range(T)])
    t_ref = np.stack([[float(x), 0.0, 5.0] for x in range(T)])  # collinear centres
    Rs = rotation_exp(rng.normal(size=3))
    s = 0.37
    R_src = np.einsum("ij,tjk->tik", Rs.T, R_ref)
    t_src = ((Rs.T @ (t_ref - [3.0, 1.0, -2.0]).T) / s).T
    s2, R2, tr2 = align_to_reference(R_src, t_src, R_ref, t_ref)
    Ra, ta = apply_similarity(s2, R2, tr2, R_src, t_src)
    np.testing.assert_allclose(Ra, R_ref, atol=1e-9)
    np.testing.assert_allclose(ta, t_ref, atol=1e-9)


def test_gravity_align_maps_mean_up_to_z():
    R_level = look_at(np.zeros(3), np.array([1.0, 0.0, -0.3]))
    tilt = rotation_exp(np.array([0.4, -0.2, 0.1]))
    R = np.stack([tilt @ R_level] * 4)
    Rg, _, _ = gravity_align(R, np.zeros((4, 3)), np.ones(4, bool))
    up = -Rg[0][:, 1]
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-9)


def test_camera_stage_gt_poses_and_shape(tmp_path, stage_caches):
    clip = stage_caches.copy_to(tmp_path)[0]  # follow, 8 frames at 4 fps, 320x240
    assert clip.meta["styles"] == ["follow"]
    info = CameraStage(pose_source="gt", min_frames=8).run(clip, tmp_path)
    z = load_npz(tmp_path / "stages" / "camera" / "clip0.npz")
    assert info["frames"] == 8
    assert z["camera_motion"].shape == (8, 7) and z["shot"].shape == (8, 5)
    np.testing.assert_allclose(z["camera_motion"], z["camera_motion_gt"], atol=1e-6)
    # the label is the GT camera's motion in its own frame: central differences of the GT centres at
    # the sampled frames, and a follow camera flies at a constant height, so its velocity is level
    gi = load_npz(tmp_path / "stages" / "ingest" / "clip0.npz")["gt_index"]
    gt = load_npz(clip.gt_path)
    R, c = gt["R_c2w"][gi], gt["t_c2w"][gi]
    v = np.gradient(c, axis=0)
    d = np.einsum("tji,tj->ti", R, v / np.linalg.norm(v, axis=1, keepdims=True))
    np.testing.assert_allclose(z["camera_motion"][:, 3:6], d, atol=1e-5)
    np.testing.assert_allclose(np.einsum("tij,tj->ti", R, z["camera_motion"][:, 3:6])[:, 2], 0.0, atol=1e-5)


def _cached(clip, root, run_stages, size, max_source_frames=None):
    """Ingest (4 fps) + gt perception caches of `clip` renamed c0 in `root`."""
    c0 = replace(clip, clip_id="c0")
    run_stages([c0], root, size=size, maps=False, max_source_frames=max_source_frames)
    return c0


def test_camera_stage_interpolates_and_rejects(tmp_path, monkeypatch, orbit_clip, run_stages):
    # the first 42 source frames (3.5 s) at 320x240 → 14 frames
    clip = _cached(orbit_clip, tmp_path, run_stages, (320, 240), max_source_frames=42)
    gi = load_npz(tmp_path / "stages" / "ingest" / "c0.npz")["gt_index"]
    assert len(gi) == 14
    gt = load_npz(clip.gt_path)
    R_gt, t_gt = gt["R_c2w"][gi], gt["t_c2w"][gi]

    def fake(mask):
        def run(image_dir, names, K, size, **kw):
            m = _mask(mask)
            R = np.where(m[:, None, None], R_gt, np.eye(3))
            t = np.where(m[:, None], 2.0 * t_gt + 1.0, 0.0)
            return SfMResult(R, t, m, 100, 0.3, 1, {"total": 0.0}, 5.0)
        return run

    monkeypatch.setattr(sfm, "run_sfm", fake("11101111111111"))
    CameraStage(min_frames=8).run(clip, tmp_path)
    z = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    assert z["valid"].all() and not z["registered"][3]
    np.testing.assert_allclose(z["t_c2w"][[0, 5, 13]], t_gt[[0, 5, 13]], atol=1e-6)  # aligned to GT
    # the interpolated centre: half-way between its neighbours (lerp), near the true one (measured 0.03 m)
    np.testing.assert_allclose(z["t_c2w"][3], 0.5 * (t_gt[2] + t_gt[4]), atol=1e-6)
    assert np.linalg.norm(z["t_c2w"][3] - t_gt[3]) < 0.2

    monkeypatch.setattr(sfm, "run_sfm", fake("11100011100111"))
    with pytest.raises(ClipRejected, match="registered 9 of 14.*longest valid run 8 < min_frames 9"):
        CameraStage(min_frames=9, rotation_fallback=False).run(clip, tmp_path)
    # with the rotation-only fallback (default) the clip is labelled instead (issue #14)
    CameraStage(min_frames=9).run(clip, tmp_path)
    z = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    assert str(z["pose_source"]) == "rotation_only" and "registered 9 of 14" in str(z["fallback_reason"])
    assert int(z["sfm_n_registered"]) == 9 and not z["direction_valid"].any()
    w, _ = label_errors(z["camera_motion"], z["camera_motion_gt"], z["valid"])
    assert z["valid"].sum() >= 9 and np.median(w) < 0.05


def test_sfm_on_short_rendered_clip(tmp_path, orbit_clip, run_stages):
    clip = _cached(orbit_clip, tmp_path, run_stages, (640, 480))  # 16 frames at 4 fps
    t0 = time.perf_counter()
    # 2048 features at octave 0 suffice at 640x480 (the stage's default is 4096)
    CameraStage(num_threads=2, first_octave=0, max_num_features=2048).run(clip, tmp_path)
    secs = time.perf_counter() - t0
    z = load_npz(tmp_path / "stages" / "camera" / "c0.npz")
    assert len(z["registered"]) == 16
    ratio = z["registered"].mean()
    w, d = label_errors(z["camera_motion"], z["camera_motion_gt"], z["valid"])
    print(f"SfM 16 frames 640x480: {secs:.1f} s, registered {ratio:.0%}, points {int(z['sfm_n_points'])}, "
          f"reproj {float(z['sfm_reproj_error']):.2f} px, median ω err {np.median(w):.4f} rad/s, "
          f"median dir err {np.median(d):.2f} deg")
    assert ratio >= 0.9
    assert np.median(w) < 0.02 and np.median(d) < 5.0


def test_incremental_mapper_on_forward_flight(tmp_path):
    """mapper=incremental seeds from an essential-matrix pair: colmap's own homography-based seed
    turned fly-through clips by ~6 deg per frame (35 % centre error on 40 frames, issue #3)."""
    from mimicam.datasets.synthetic.generate import SyntheticDataset, render_clip
    from mimicam.datasets.synthetic.sfm_check import similarity_align

    spec = SyntheticDataset(n_clips=1, clip_seconds=16 / 12, fps=12, width=320, height=240,
                            styles=["fly-through"], mixed_fraction=0.0)
    out = render_clip(spec, spec.plan(0)[0])
    gt = out["gt"]
    names = []
    for i, f in enumerate(out["frames"]):
        names.append(f"{i:05d}.png")
        cv2.imwrite(str(tmp_path / names[-1]), f)
    # 320x240 frames are small for SIFT's octave 0: the upsampled octave (-1) finds enough features
    r = sfm.run_sfm(tmp_path, names, gt["K"], (320, 240), mapper="incremental", num_threads=2,
                    first_octave=-1, max_num_features=1500, work_dir=tmp_path)
    assert r.registered.mean() >= 0.9
    g = np.asarray(gt["t_c2w"])[r.registered]
    err = np.linalg.norm(similarity_align(r.t_c2w[r.registered], g) - g, axis=1).max()
    length = np.linalg.norm(np.diff(np.asarray(gt["t_c2w"]), axis=0), axis=1).sum()
    assert err < 0.02 * length, (err, length)


def test_ground_normal_is_up_for_a_pitched_down_camera():
    rng = np.random.default_rng(0)
    tilt = rotation_exp(np.array([0.3, -0.5, 0.2]))  # unknown SfM frame
    ground = np.c_[rng.uniform(-20, 20, (400, 2)), rng.normal(0, 0.05, 400)]
    clutter = np.c_[rng.uniform(-20, 20, (60, 2)), rng.uniform(0, 5, 60)]  # walls, trees
    pts = np.vstack([ground, clutter]) @ tilt.T
    cams = np.array([[0.0, -5.0, 12.0], [1.0, -5.0, 12.0]]) @ tilt.T
    n = sfm.ground_normal(pts, cams)
    np.testing.assert_allclose(n, tilt @ [0, 0, 1], atol=0.01)
    # a camera pitched down 60°: its -y axis is 60° from gravity, the ground normal is not
    R = look_at(np.array([0.0, -5.0, 12.0]), np.array([0.0, 2.0, 0.0]))
    Rg, _, _ = gravity_align(np.stack([tilt @ R] * 2), cams, np.ones(2, bool), n)
    assert np.degrees(np.arcsin(-Rg[0][2, 2])) == pytest.approx(np.degrees(np.arcsin(-R[2, 2])), abs=1.0)
    Rm, _, _ = gravity_align(np.stack([tilt @ R] * 2), cams, np.ones(2, bool))  # mean camera up
    assert abs(np.degrees(np.arcsin(-Rm[0][2, 2]))) < 5.0  # looks level: the pitch is lost
