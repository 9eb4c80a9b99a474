"""The hand-made fixture clips are self-consistent (their GT is what the stage tests rely on)."""

import json

import numpy as np

from mimicam.datasets.fixture_clips import make_synthetic_dataset, skeleton_world
from mimicam.datasets.geometry import project, subject_frame
from mimicam.datasets.pipeline import load_npz


def test_skeleton_template_faces_its_heading():
    kp = skeleton_world(np.zeros((1, 2)), np.array([np.pi / 2]))  # facing world +y
    R_s2w, _ = subject_frame(kp)
    np.testing.assert_allclose(R_s2w[0, :, 0], [0, 1, 0], atol=1e-12)  # x_s = forward
    assert kp[0, 0, 2] > kp[0, 2, 2] > kp[0, 11, 2]  # head above hip above feet


def test_fixture_dataset_follows_the_synthetic_format(tmp_path):
    root = make_synthetic_dataset(tmp_path, n_clips=1, n_frames=12)
    man = json.loads((root / "manifest.json").read_text())
    assert man["clips"][0]["clip_id"] == "fx000" and man["clips"][0]["n_frames"] == 12
    gt = load_npz(root / "clips/fx000/gt.npz")
    assert gt["keypoints3d"].shape == (12, 13, 3) and gt["R_c2w"].shape == (12, 3, 3)
    uv, z = project(gt["keypoints3d"][5], gt["K"], gt["R_c2w"][5], gt["t_c2w"][5])
    np.testing.assert_allclose(uv, gt["keypoints2d"][5], atol=1e-9)
    assert (z > 0).all() and gt["visible"].all()
    # walks from facing screen right (θ = +π/2) to facing the camera (θ = 0)
    assert abs(gt["orientation"][0] - np.pi / 2) < 1e-6 and abs(gt["orientation"][-1]) < 1e-6
