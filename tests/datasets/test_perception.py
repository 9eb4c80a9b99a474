"""Perception stage, gt backend and the shared helpers (fill, orientation, landmark mapping)."""

from pathlib import Path

import numpy as np
import pytest

from mimicam.datasets.geometry import KEYPOINT_NAMES, look_at, upper_body_orientation
from mimicam.datasets.perception import (
    PerceptionStage,
    camera_frame_orientation,
    fill_from_previous,
    landmark_confidence,
    landmarks_to_keypoints,
)
from mimicam.datasets.pipeline import ClipRejected, load_npz
from mimicam.datasets.sources import IngestStage


@pytest.fixture(scope="module")
def ingested(tmp_path_factory, person_clips):
    """A rendered follow clip (48 frames at 12 fps, 320x240, every keypoint visible) ingested at
    4 fps, 640x480 → 16 frames."""
    tmp = tmp_path_factory.mktemp("perc")
    clip = person_clips[0]
    assert load_npz(Path(clip.gt_path))["visible"].all()  # the known answer below: all detected
    IngestStage(fps=4, width=640, height=480).run(clip, tmp / "build")
    return clip, tmp / "build"


def _run(clip, build, **kw):
    out = build.parent / f"b_{abs(hash(tuple(sorted(kw.items()))))}"
    (out / "stages").mkdir(parents=True, exist_ok=True)
    src = build / "stages" / "ingest"
    if not (out / "stages" / "ingest").exists():
        (out / "stages" / "ingest").symlink_to(src)
    PerceptionStage(**kw).run(clip, out)
    return load_npz(out / "stages" / "perception" / f"{clip.clip_id}.npz")


def test_gt_reproduces_ground_truth(ingested):
    clip, build = ingested
    z = _run(clip, build, backend="gt")
    gt = load_npz(Path(clip.gt_path))
    gi = load_npz(build / f"stages/ingest/{clip.clip_id}.npz")["gt_index"]
    np.testing.assert_allclose(z["keypoints2d"], 2 * gt["keypoints2d"][gi], atol=1e-3)  # 320x240 → 640x480
    np.testing.assert_allclose(z["bbox_xywh"], 2 * gt["bbox_xywh"][gi], atol=1e-3)
    np.testing.assert_allclose(z["keypoints3d"], gt["keypoints3d"][gi], atol=1e-5)
    np.testing.assert_allclose(z["orientation"], gt["orientation"][gi], atol=1e-5)
    assert z["detected"].all() and float(z["detect_ratio"]) == 1.0 and (z["confidence"] == 1).all()
    assert str(z["keypoints3d_frame"]) == "world"
    assert z["keypoints2d"].dtype == np.float32 and z["keypoints2d"].shape == (16, 13, 2)


def test_gt_noise_dropout_and_misses_as_configured(ingested):
    clip, build = ingested
    clean = _run(clip, build, backend="gt")
    noisy = _run(clip, build, backend="gt", noise_px=3.0, seed=1)
    d = (noisy["keypoints2d"] - clean["keypoints2d"]).ravel()
    assert abs(d.std() - 3.0) < 0.4 and abs(d.mean()) < 0.4  # 416 draws
    drop = _run(clip, build, backend="gt", dropout=0.3, seed=1)
    assert 0.2 < (drop["confidence"] == 0).mean() < 0.4
    again = _run(clip, build, backend="gt", dropout=0.3, seed=1, min_detect_ratio=0.5)
    np.testing.assert_array_equal(drop["confidence"], again["confidence"])  # seeded per clip
    miss = _run(clip, build, backend="gt", miss_prob=0.25, seed=3, min_detect_ratio=0.0)
    n_miss = int((~miss["detected"]).sum())
    assert 1 <= n_miss <= 9 and abs(float(miss["detect_ratio"]) - (16 - n_miss) / 16) < 1e-9
    # a missed frame copies the previous frame's keypoints with confidence 0
    t = int(np.flatnonzero(~miss["detected"] & (np.arange(16) > 0))[0])
    assert (miss["confidence"][t] == 0).all()
    np.testing.assert_array_equal(miss["keypoints2d"][t], miss["keypoints2d"][t - 1])
    np.testing.assert_array_equal(miss["orientation"][t], miss["orientation"][t - 1])


def test_too_few_detections_rejected_with_ratio(ingested):
    clip, build = ingested
    with pytest.raises(ClipRejected) as e:
        _run(clip, build, backend="gt", miss_prob=0.6, seed=0, min_detect_ratio=0.8)
    assert e.value.stage == "perception" and "detect ratio" in e.value.reason
    assert "min_detect_ratio 0.8" in e.value.reason and clip.path in e.value.reason


def test_fill_from_previous():
    T = 5
    det = np.array([False, True, False, True, True])
    kp2 = np.arange(T * 13 * 2, dtype=np.float32).reshape(T, 13, 2)
    conf = np.ones((T, 13), np.float32)
    conf[3, 4] = 0.0   # keypoint 4 missed in a detected frame
    conf[:, 7] = 0.0   # keypoint 7 never found
    box = np.arange(T * 4, dtype=np.float32).reshape(T, 4)
    kp3 = np.arange(T * 39, dtype=np.float32).reshape(T, 13, 3)
    ori = np.arange(T, dtype=np.float32)
    k2, c, b, k3, o = fill_from_previous(det, kp2, conf, box, kp3, ori)
    np.testing.assert_array_equal(k2[0], kp2[1])          # before the first detection: the first one
    np.testing.assert_array_equal(k2[2], kp2[1])          # a missed frame: the previous one
    np.testing.assert_array_equal(b[2], box[1])
    np.testing.assert_array_equal(k3[2], kp3[1])
    assert o[2] == ori[1] and o[3] == ori[3]
    np.testing.assert_array_equal(k2[3, 4], kp2[1, 4])    # missed keypoint: its previous position
    np.testing.assert_array_equal(k2[3, 5], kp2[3, 5])    # the others are kept
    np.testing.assert_array_equal(k2[:, 7], kp2[[1, 1, 1, 3, 4], 7])  # never found: frame-level copy only
    assert (c[[0, 2]] == 0).all() and c[3, 4] == 0 and c[3, 5] == 1 and (c[:, 7] == 0).all()


def test_camera_frame_orientation_matches_world_definition(skeleton):
    # the renderer's subject at the origin turning; a level camera 5 m away along -y looking at it
    eye = np.array([0.0, -5.0, 1.0])
    R = look_at(eye, np.array([0.0, 0.0, 1.0]))
    for heading in (0.0, 0.7, -np.pi / 2, 2.5):
        kp = skeleton(np.zeros((1, 2)), np.array([heading]))[0]
        world = upper_body_orientation(kp, R)
        cam = (kp - eye) @ R  # camera-frame skeleton
        assert abs(np.angle(np.exp(1j * (camera_frame_orientation(cam) - world)))) < 1e-6
    # facing the camera (-y) is 0, facing screen right (+x) is +π/2
    kp = skeleton(np.zeros((1, 2)), np.array([-np.pi / 2]))[0]
    assert abs(camera_frame_orientation((kp - eye) @ R)) < 1e-6
    kp = skeleton(np.zeros((1, 2)), np.array([0.0]))[0]
    assert abs(camera_frame_orientation((kp - eye) @ R) - np.pi / 2) < 1e-6


def test_landmark_mapping():
    lm = np.zeros((33, 2))
    lm[0] = [0, -10]                       # nose
    lm[7], lm[8] = [5, -10], [-5, -10]     # ears
    lm[11], lm[12] = [10, 0], [-10, 0]     # shoulders
    lm[15], lm[16] = [12, 20], [-12, 20]   # wrists
    lm[23], lm[24] = [6, 30], [-6, 30]     # hips
    lm[27], lm[28] = [6, 80], [-6, 80]     # ankles
    kp = landmarks_to_keypoints(lm)
    name = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
    np.testing.assert_allclose(kp[name["head"]], [0, -15])   # mid-ear + half the neck upwards
    np.testing.assert_allclose(kp[name["hip"]], [0, 30])
    np.testing.assert_allclose(kp[name["l_hand"]], [12, 20])
    np.testing.assert_allclose(kp[name["r_foot"]], [-6, 80])
    vis = np.full(33, 0.9)
    vis[8] = 0.1
    c = landmark_confidence(vis)
    assert c.shape == (13,) and abs(c[name["head"]] - 0.9) < 1e-9


def test_gt_backend_on_the_synthetic_renderer(tmp_path, stage_caches):
    """A rendered clip among objects (occlusions): stored keypoints = GT 3D reprojected with the
    stored K and GT pose."""
    from mimicam.datasets.geometry import project

    clip = stage_caches.clips()[0]  # follow, 2 s at 12 fps, 320x240 → 8 frames at 4 fps
    b = tmp_path / "b"
    IngestStage(fps=4, width=640, height=480, min_frames=8).run(clip, b)
    PerceptionStage(backend="gt").run(clip, b)
    ing = load_npz(b / f"stages/ingest/{clip.clip_id}.npz")
    per = load_npz(b / f"stages/perception/{clip.clip_id}.npz")
    gt = load_npz(Path(clip.gt_path))
    gi = ing["gt_index"]
    np.testing.assert_allclose(ing["timestamps"], gt["timestamps"][gi], atol=1e-3)
    uv = np.stack([project(gt["keypoints3d"][i], ing["K"], gt["R_c2w"][i], gt["t_c2w"][i])[0] for i in gi])
    seen = per["confidence"] > 0
    assert seen.mean() > 0.5
    np.testing.assert_allclose(per["keypoints2d"][seen], uv[seen], atol=1e-2)
    np.testing.assert_allclose(per["orientation"], gt["orientation"][gi], atol=1e-5)


def test_perception_configs_instantiate():
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    cfg_dir = str(Path(__file__).resolve().parents[2] / "configs")
    with initialize_config_dir(config_dir=cfg_dir, version_base="1.3"):
        cfg = compose("build", overrides=["+dataset/stages@gt=perception_gt",
                                          "+dataset/stages@mp=perception_mediapipe", "seed=7"])
        gt, mp = instantiate(cfg.gt), instantiate(cfg.mp)
    assert isinstance(gt, PerceptionStage) and gt.backend == "gt" and gt.seed == 7
    assert mp.backend == "mediapipe" and mp.min_detect_ratio == 0.8
    assert mp.mediapipe_options["crop_margin"] == 1.2 and mp.mediapipe_options["hog_upscale"] == 2.0


def test_gt_lifted_orientation_is_the_2d_lift_of_the_noisy_keypoints(ingested):
    """`orientation: lifted` gives rendered clips the real clips' estimator (issue #16): the yolo backend's
    2D lift of the (noisy) keypoints; `noise_rel` is keypoint noise in units of the box height."""
    from mimicam.datasets.perception import lifted_orientation

    clip, build = ingested
    clean = _run(clip, build, backend="gt")
    lifted = _run(clip, build, backend="gt", orientation="lifted")
    np.testing.assert_array_equal(lifted["keypoints2d"], clean["keypoints2d"])  # only the yaw changes
    np.testing.assert_allclose(lifted["orientation"], lifted_orientation(clean["keypoints2d"], clean["confidence"])[2],
                               atol=1e-6)
    err = np.abs(np.angle(np.exp(1j * (lifted["orientation"] - clean["orientation"]))))
    assert np.median(err) < 0.35  # exact keypoints: the lift recovers the yaw roughly (front / back right)
    noisy = _run(clip, build, backend="gt", noise_rel=0.05, seed=2, orientation="lifted")
    d = (noisy["keypoints2d"] - clean["keypoints2d"]) / clean["bbox_xywh"][:, 3][:, None, None]
    assert abs(d.std() - 0.05) < 0.008
    jitter = lambda z: np.abs(np.diff(np.cos(z["orientation"]))).mean() + np.abs(np.diff(np.sin(z["orientation"]))).mean()  # noqa: E731
    assert jitter(noisy) > 2 * jitter(lifted)  # the frame-to-frame jitter real clips show
    with pytest.raises(ValueError, match="orientation"):
        PerceptionStage(backend="gt", orientation="mediapipe")
