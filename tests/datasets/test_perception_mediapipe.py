"""Perception stage, mediapipe backend (HOG + tracker + crop + pose) on real images."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from mimicam.datasets.geometry import KEYPOINT_NAMES
from mimicam.datasets.maps import MapsStage
from mimicam.datasets.perception import (
    FOUND_NONE,
    PerceptionStage,
    PersonPoseDetector,
    camera_frame_orientation,
)
from mimicam.datasets.pipeline import ClipRef, ClipRejected, load_npz
from mimicam.datasets.sources import IngestStage, discover_clips

pytest.importorskip("mediapipe", reason="mediapipe 0.10.21 not installed (pip install --no-deps mediapipe==0.10.21)")

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / "uav123_person12"
I = {n: i for i, n in enumerate(KEYPOINT_NAMES)}


def test_grace_hopper_keypoints_plausible():
    from matplotlib import cbook

    path = cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)
    img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)  # (600, 512, 3), head and shoulders
    det = PersonPoseDetector()
    try:
        r = det(img)
    finally:
        det.close()
    assert r["detected"] and r["has_pose"]
    kp, conf = r["keypoints2d"], r["confidence"]
    for name in ("head", "nose", "l_shoulder", "r_shoulder"):
        assert conf[I[name]] > 0.5, name
    y = kp[:, 1]
    assert y[I["head"]] < y[I["nose"]] < min(y[I["l_shoulder"]], y[I["r_shoulder"]]) < y[I["hip"]]
    assert kp[I["l_shoulder"], 0] > kp[I["nose"], 0] > kp[I["r_shoulder"], 0]  # she faces the camera
    assert 150 < kp[I["l_shoulder"], 0] - kp[I["r_shoulder"], 0] < 500
    assert abs(kp[I["nose"], 0] - 256) < 60  # centred portrait
    # 3D in camera axes: nose above (-y) and in front of (-z) the hip centre; faces the camera (θ ≈ 0)
    k3 = r["keypoints3d"]
    assert k3[I["nose"], 1] < k3[I["hip"], 1] - 0.3 and k3[I["nose"], 2] < k3[I["hip"], 2]
    assert abs(camera_frame_orientation(k3)) < 0.5
    x, _y0, w, _h = r["box"]
    assert x < kp[I["nose"], 0] < x + w and w > 200


def test_clip_without_person_rejected(tmp_path, textured_canvas, write_video):
    frames = [textured_canvas(240, 320, s) for s in range(8)]
    write_video(tmp_path / "empty_scene.mp4", frames, 4)
    clip = ClipRef("empty_scene", str(tmp_path / "empty_scene.mp4"), "video")
    IngestStage(fps=4, width=320, height=240).run(clip, tmp_path / "b")
    with pytest.raises(ClipRejected) as e:
        PerceptionStage(backend="mediapipe").run(clip, tmp_path / "b")
    assert e.value.stage == "perception" and "empty_scene.mp4" in e.value.reason
    ratio = float(e.value.reason.split("detect ratio ")[1].split()[0])
    assert ratio <= 0.25  # measured: 1/8 (one spurious box on pure texture)
    assert not (tmp_path / "b/stages/perception/empty_scene.npz").exists()


def _annotated_centres(ingest):
    """Annotated box centres (frames 1-201) mapped into the stored frames, by sampled frame."""
    boxes = np.loadtxt(REAL / "person_boxes_xywh.txt", delimiter=",")  # (201, 4) in 640x360
    A = ingest["pixel_affine"]
    out = {}
    for k, si in enumerate(ingest["source_index"]):
        if si < len(boxes):
            x, y, w, h = boxes[si]
            out[k] = (A @ np.array([x + w / 2, y + h / 2, 1.0]), h * A[1, 1])
    return out


def _score(per, ingest):
    """Fraction of found frames whose box centre is within half the annotated height of the annotation."""
    good = n = 0
    for k, (c, h) in _annotated_centres(ingest).items():
        if per["detected"][k]:
            b = per["bbox_xywh"][k]
            n += 1
            good += np.linalg.norm(b[:2] + b[2:] / 2 - c) < 0.5 * h
    return good / max(n, 1), n


def _real_clip():
    if not REAL.is_dir():
        pytest.skip(f"shared real clip not found at {REAL}")
    return discover_clips(REAL)[0]


def test_real_clip_first_10s_passes_perception_and_motion(tmp_path):
    clip = _real_clip()
    assert clip.kind == "frames" and clip.clip_id == "uav123_person12"
    b = tmp_path / "b"
    IngestStage(fps=4, width=640, height=480, frames_fps=10, max_source_frames=40).run(clip, b)  # 16 frames
    ingest = load_npz(b / "stages/ingest/uav123_person12.npz")
    assert len(ingest["source_index"]) == 16
    out = PerceptionStage(backend="mediapipe").run(clip, b)
    per = load_npz(b / "stages/perception/uav123_person12.npz")
    ratio = float(per["detect_ratio"])
    print(f"uav123_person12 first 40 source frames: detect ratio {ratio:.3f}, pose in "
          f"{int(per['has_pose'].sum())}/16, found_by {np.bincount(per['found_by'], minlength=4).tolist()}")
    assert out["detect_ratio"] == round(ratio, 3) and ratio >= 0.8
    frac_good, n = _score(per, ingest)
    assert n >= 13 and frac_good >= 0.9, (frac_good, n)
    assert str(per["keypoints3d_frame"]) == "camera"
    assert (per["found_by"][per["detected"]] != FOUND_NONE).all()
    # the subject is small: its box is ~26x61 px at 640x480 (annotation 17-26 x 42-47 px at 640x360)
    found = per["bbox_xywh"][per["detected"]]
    assert 40 < np.median(found[:, 3]) < 90
    MapsStage().run(clip, b)
    mo = load_npz(b / "stages/maps/uav123_person12.npz")
    assert mo["flow"].shape == (16, 2, 20, 40) and np.isfinite(mo["flow"]).all()
    assert (mo["n_tracks"][1:] > 100).all()  # the plaza is well textured


@pytest.mark.slow
def test_real_clip_full_passes_perception():
    """All 541 frames (217 at 4 fps, ~35-60 s): measured detect ratio 0.829 ≥ 0.8 → not rejected;
    the clip goes through ingest, perception and motion."""
    import tempfile

    clip = _real_clip()
    with tempfile.TemporaryDirectory() as d:
        b = Path(d)
        IngestStage(fps=4, width=640, height=480, frames_fps=10).run(clip, b)
        ingest = load_npz(b / "stages/ingest/uav123_person12.npz")
        PerceptionStage(backend="mediapipe").run(clip, b)
        per = load_npz(b / "stages/perception/uav123_person12.npz")
        MapsStage().run(clip, b)
        mo = load_npz(b / "stages/maps/uav123_person12.npz")
    assert mo["keypoint_maps"].shape == (217, 13, 20, 40) and np.isfinite(mo["bg_motion"]).all()
    ratio = float(per["detect_ratio"])
    frac_good, n = _score(per, ingest)
    print(f"uav123_person12 full: detect ratio {ratio:.3f}; on annotated frames {frac_good:.3f} of {n} found boxes correct")
    assert ratio >= 0.8 and frac_good >= 0.9
