"""The clips of tests/datasets/conftest.py are consistent with the renderer: the known answers the
stage tests rely on (a skeleton facing its heading, a ground translation of stated pixels, every
keypoint visible, the synthetic clip format) hold."""

import json
from pathlib import Path

import cv2
import numpy as np

from mimicam.datasets.geometry import project, subject_frame, upper_body_orientation
from mimicam.datasets.pipeline import load_npz
from mimicam.datasets.synthetic.generate import read_video
from mimicam.datasets.synthetic.motion import procedural_motion


def test_skeleton_is_the_renderers_subject_facing_its_heading(skeleton):
    kp = skeleton(np.zeros((1, 2)), np.array([np.pi / 2]), height=1.7)  # facing world +y
    R_s2w, _ = subject_frame(kp)
    np.testing.assert_allclose(R_s2w[0, :, 0], [0, 1, 0], atol=1e-12)  # x_s = forward
    assert kp[0, 0, 2] > kp[0, 2, 2] > kp[0, 11, 2]  # head above hip above feet
    assert abs(kp[0, 0, 2] - 1.7) < 0.01  # the head keypoint is the top of the head
    # the same body as a procedural motion of the renderer, up to the placement on the ground
    m = procedural_motion(np.random.default_rng(0), np.zeros(1), 1.7, "stand_turn", path="straight")
    body = m.keypoints3d[0]
    d = lambda p: np.linalg.norm(p[:, None] - p[None], axis=-1)  # noqa: E731
    np.testing.assert_allclose(d(kp[0]), d(body), atol=1e-9)


def test_nadir_clip_ground_moves_by_the_stated_pixels(nadir_clip):
    d = nadir_clip.root / "clips" / "nadir"
    frames = read_video(d / "video.mp4")
    assert frames.shape == (36, 240, 320, 3)
    grey = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY).astype(np.float32) for f in frames]
    shifts = np.array([cv2.phaseCorrelate(a, b)[0] for a, b in zip(grey[:-1], grey[1:])])  # (35, 2)
    # measured: median (-2.98, -1.47), every pair within 0.06 px of it (mp4v compression, the subject)
    np.testing.assert_allclose(np.median(shifts, 0), nadir_clip.shift_px, atol=0.1)
    np.testing.assert_allclose(shifts, np.broadcast_to(nadir_clip.shift_px, shifts.shape), atol=0.2)
    gt = load_npz(d / "gt.npz")
    for i in (0, 17, 35):
        uv, z = project(gt["keypoints3d"][i], gt["K"], gt["R_c2w"][i], gt["t_c2w"][i])
        np.testing.assert_allclose(uv, gt["keypoints2d"][i], atol=1e-9)
        assert (z > 0).all()
    assert gt["visible"].all() and (gt["bbox_xywh"][:, 2:] > 0).all()
    np.testing.assert_allclose(gt["orientation"], upper_body_orientation(gt["keypoints3d"], gt["R_c2w"]))


def test_nadir_clip_has_the_generators_format(nadir_clip, person_clips):
    """Same gt.npz keys, dtypes and shapes (up to T) and meta.json segments as `generate_clip`'s."""
    mine = load_npz(nadir_clip.root / "clips" / "nadir" / "gt.npz")
    ref = load_npz(Path(person_clips[0].gt_path))
    assert set(mine) == set(ref)
    for k in ref:
        per_frame = ref[k].ndim > 0 and len(ref[k]) == 48
        assert mine[k].dtype == ref[k].dtype, k
        assert mine[k].shape == ((36,) + ref[k].shape[1:] if per_frame else ref[k].shape), k
    meta = json.loads((nadir_clip.root / "clips" / "nadir" / "meta.json").read_text())
    ref_meta = person_clips[0].meta
    assert set(meta) <= set(ref_meta) and meta["segments"][0].keys() == ref_meta["segments"][0].keys()
    assert nadir_clip.clip.kind == "synthetic" and nadir_clip.clip.meta["styles"] == ["follow"]


def test_person_clips_show_every_keypoint(person_clips):
    for c in person_clips:
        gt = load_npz(Path(c.gt_path))
        assert c.meta["styles"] == ["follow"] and len(gt["timestamps"]) == 48
        assert gt["visible"].all() and gt["in_frame"].all()
        b = gt["bbox_xywh"]
        assert (b[:, 2:] > 0).all() and (b[:, 0] + b[:, 2] <= 320).all() and (b[:, 1] + b[:, 3] <= 240).all()


def test_stage_caches_are_the_stages_output(stage_caches):
    clips = stage_caches.clips()
    assert [c.clip_id for c in clips] == ["clip0", "clip1", "clip2"]
    assert [c.meta["styles"] for c in clips] == [[s] for s in stage_caches.styles]
    for c in clips:
        ing = load_npz(stage_caches.root / "stages" / "ingest" / f"{c.clip_id}.npz")
        per = load_npz(stage_caches.root / "stages" / "perception" / f"{c.clip_id}.npz")
        maps = load_npz(stage_caches.root / "stages" / "maps" / f"{c.clip_id}.npz")
        gt = load_npz(Path(c.gt_path))
        np.testing.assert_array_equal(ing["gt_index"], np.arange(0, 24, 3))  # 2 s at 12 fps → 4 fps
        np.testing.assert_allclose(per["keypoints3d"], gt["keypoints3d"][ing["gt_index"]], atol=1e-5)
        assert maps["flow"].shape == (8, 2, 20, 40) and maps["image_small"].shape == (8, 160, 320, 3)
