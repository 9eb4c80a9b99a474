"""The real aerial clip (UAV123 person12) through `mimicam-build` with the mediapipe preset."""

import json
from pathlib import Path

import numpy as np
import pytest

from mimicam.datasets.pipeline import load_npz

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / "uav123_person12"


def test_real_clip_builds_end_to_end(tmp_path):
    """First 40 source frames (16 at 4 fps): ingest → mediapipe → motion → SfM → LeRobot."""
    if not REAL.is_dir():
        pytest.skip(f"shared real clip not found at {REAL}")
    from hydra import compose, initialize_config_dir

    from mimicam.datasets.build import run_from_config

    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose("build", overrides=[
            "dataset=build_folder", f"source={REAL}", f"build_root={tmp_path}", "workers=1", "progress=false",
            "dataset.stages.ingest.max_source_frames=40", "dataset.stages.perception.progress=false",
            "dataset.stages.camera.num_threads=1", "dataset.write.progress=false",
            "dataset.write.default_styles=[follow]"])
    summary = run_from_config(cfg)
    r = summary["clips"][0]
    assert r["status"] == "built", r
    cam = load_npz(tmp_path / "stages" / "camera" / "uav123_person12.npz")
    a, b = cam["keep"]
    print(f"uav123_person12: registered {int(cam['registered'].sum())}/{len(cam['registered'])}, "
          f"points {int(cam['sfm_n_points'])}, reproj {float(cam['sfm_reproj_error']):.2f} px, "
          f"SfM {float(cam['sfm_seconds']):.1f} s, kept [{a}, {b})")
    assert cam["registered"].mean() >= 0.9
    m = cam["camera_motion"][a:b]
    assert np.isfinite(m).all() and np.isnan(cam["camera_motion_gt"]).all()
    np.testing.assert_allclose(np.linalg.norm(m[:, 3:6], axis=1), 1.0, atol=1e-5)
    # a slow follow shot: the camera turns slowly; the person is small (~61 of 480 px)
    assert np.median(np.linalg.norm(m[:, :3], axis=1)) < 0.5
    assert 0.05 < np.median(m[:, 6]) < 0.25
    shot = cam["shot"][a:b]
    assert np.isfinite(shot).all()
    # distance from the 1.8 m height prior: a ~61 px person at f ≈ 600 px is 15-25 m away. (The height
    # part of T_s depends on the gravity estimate, the mediapipe body axis, which on this small
    # person implies a nearly level camera: measured T_s ≈ (-5.4, 23.0, 0.6) m, not pinned.)
    dist = np.linalg.norm(shot[:, 2:], axis=1)
    print(f"median T_s {np.round(np.median(shot[:, 2:], axis=0), 2)}, distance {np.median(dist):.1f} m")
    assert 10.0 < np.median(dist) < 40.0
    extra = [json.loads(line) for line in (tmp_path / "lerobot" / "meta" / "episodes_extra.jsonl").open()]
    assert extra[0]["styles"] == ["follow"] and extra[0]["kind"] == "frames"
    assert summary["write"]["frames"] == b - a
