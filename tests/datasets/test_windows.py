"""Training windows: loading a LeRobot split, the thesis' tuples and snippets, and flip signs."""

import json

import numpy as np
import pytest
import torch

from mimicam.datasets import windows as W
from mimicam.datasets.geometry import FLIP_PERM, KEYPOINT_NAMES

T = 30


def _write_dataset(root, n_eps=4):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    feats = {
        "observation.shot": {"dtype": "float32", "shape": (5,), "names": None},
        "observation.fg": {"dtype": "float32", "shape": (6,), "names": None},
        "observation.bg_motion": {"dtype": "float32", "shape": (2, 8, 8), "names": None},
        "action.camera_motion": {"dtype": "float32", "shape": (7,), "names": None},
        "style": {"dtype": "int64", "shape": (1,), "names": None},
        "frame_valid": {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("mimicam/test", fps=4, root=root, features=feats, use_videos=False)
    extra = []
    for e in range(n_eps):
        style = e % 2
        for t in range(T):
            ds.add_frame({
                "observation.shot": np.full(5, e * 100 + t, np.float32),
                "observation.fg": np.full(6, t, np.float32),
                "observation.bg_motion": np.full((2, 8, 8), e, np.float32),
                "action.camera_motion": np.full(7, t, np.float32),
                "style": np.array([style]), "frame_valid": np.array([t != 25 or e != 1]),
                "task": ["fly-by", "fly-through"][style],
            })
        ds.save_episode()
        extra.append({"episode_index": e, "clip_id": f"clip{e}", "split": "train" if e < 3 else "val",
                      "styles": [["fly-by", "fly-through"][style]], "segments": [], "fps": 4})
    ds.finalize()
    (root / "meta" / "episodes_extra.jsonl").write_text("\n".join(json.dumps(x) for x in extra) + "\n")


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("lr") / "ds"
    _write_dataset(root)
    return root


def test_load_episodes_by_split(dataset_root):
    eps = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])
    assert [e.clip_id for e in eps] == ["clip0", "clip1", "clip2"]
    assert eps[1].data["observation.shot"].shape == (T, 5)
    assert eps[1].data["observation.shot"][7, 0] == 107
    assert eps[1].single_style == 1 and not eps[1].data["frame_valid"][25]
    val = W.load_episodes(dataset_root, "mimicam/test", splits=["val"])
    assert [e.clip_id for e in val] == ["clip3"]


def test_missing_dataset_and_feature_are_clear(tmp_path, dataset_root):
    with pytest.raises(W.DatasetError, match="no LeRobot dataset"):
        W.load_episodes(tmp_path / "nope")
    with pytest.raises(W.DatasetError, match="lacks features"):
        W.load_episodes(dataset_root, "mimicam/test", keys=["observation.image"])


def test_viewpoint_tuples_follow_the_thesis(dataset_root):
    eps = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])[:1]
    data = W.ViewpointData(eps, k=5, min_window=20, flip=False)
    # windows of N = 20..30 frames at every start: sum_{N=20}^{30} (T - N + 1)
    assert len(data) == sum(T - n + 1 for n in range(20, T + 1))
    b = data.batch(torch.arange(len(data)))
    start = b["shot_past"][:, 0, 0]
    assert torch.equal(b["shot_next"][:, 0], start + 5)
    assert (b["shot_desired"][:, 0] - start >= 19).all()


def test_invalid_frames_are_not_in_windows(dataset_root):
    eps = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])
    starts = W.valid_starts(eps[1], [-2, -1, 0, 1])
    assert all(not (t - 2 <= 25 <= t + 1) for t in starts)
    assert len(W.valid_starts(eps[0], [-2, -1, 0, 1])) == T - 3


def test_snippets_shape_and_stride():
    x = np.arange(30)[:, None].repeat(6, 1)
    s = W.snippets(x)
    assert s.shape == (1 + (30 - 8) // 4, 8, 6)
    assert s[1, 0, 0] == 4 and s[-1, -1, 0] == 4 * (len(s) - 1) + 7
    with pytest.raises(W.DatasetError, match="shorter than one snippet"):
        W.snippets(x[:5])


def test_style_data_pads_and_masks(dataset_root):
    eps = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])
    data = W.StyleData(eps, flip=True, crops_per_clip=2, min_snippets=3, seed=0)
    b = data.batch(torch.arange(len(data)))
    assert b["fg_snippets"].shape[2:] == (8, 6) and b["bg_snippets"].shape[2:] == (8, 128)
    lengths = b["snippet_mask"].sum(1)
    assert lengths.max() == 1 + (T - 8) // 4 and lengths.min() >= 3
    assert len(data) == 3 * 2 * 3  # 3 clips x (orig + flip) x (whole + 2 crops)
    assert set(b["style"].tolist()) == {0, 1}


def test_flip_sign_changes():
    rng = np.random.default_rng(0)
    fg = rng.random((3, 6))
    f = W.flip_frames("observation.fg", fg)
    assert np.allclose(f[:, 0], 1 - fg[:, 0]) and np.allclose(f[:, 5], -fg[:, 5])
    assert np.allclose(f[:, 1:5], fg[:, 1:5])
    flow = rng.random((2, 2, 20, 40))
    ff = W.flip_frames("observation.flow", flow)
    assert np.allclose(ff[:, 0], -flow[:, 0, :, ::-1]) and np.allclose(ff[:, 1], flow[:, 1, :, ::-1])
    km = np.zeros((1, 13, 20, 40))
    km[0, KEYPOINT_NAMES.index("l_hand"), 3, 5] = 1
    fk = W.flip_frames("observation.keypoint_maps", km)
    assert fk[0, KEYPOINT_NAMES.index("r_hand"), 3, 40 - 1 - 5] == 1
    m = rng.random((2, 7))
    fm = W.flip_frames("action.camera_motion", m)
    assert np.allclose(fm[:, [0, 4, 5, 6]], m[:, [0, 4, 5, 6]])
    assert np.allclose(fm[:, [1, 2, 3]], -m[:, [1, 2, 3]])
    shot = rng.random((2, 5))
    fs = W.flip_frames("observation.shot", shot)
    assert np.allclose(fs[:, [0, 3]], -shot[:, [0, 3]]) and np.allclose(fs[:, [1, 2, 4]], shot[:, [1, 2, 4]])
    for key, x in [("observation.fg", fg), ("observation.flow", flow), ("action.camera_motion", m),
                   ("observation.shot", shot), ("observation.keypoint_maps", km)]:
        assert np.allclose(W.flip_frames(key, W.flip_frames(key, x)), x), key
    assert sorted(FLIP_PERM) == list(range(13))


def test_flip_matches_mirrored_geometry():
    """Mirroring the world across the camera's x=0 plane must give the flipped labels."""
    from mimicam.datasets.geometry import camera_in_subject_frame, rotation_log, upper_body_orientation

    rng = np.random.default_rng(1)
    kp = rng.normal(size=(13, 3)) * 0.2 + np.array([0, 0, 1.0])
    kp[3], kp[4] = [0.3, 0.2, 1.5], [-0.3, -0.1, 1.5]      # left and right shoulder
    R = np.stack([[1, 0, 0], [0, 0, 1], [0, -1, 0]], 1).astype(float)
    cam = np.array([0.5, -6.0, 2.0])
    M = np.diag([-1.0, 1.0, 1.0])  # world mirror x → -x  == camera-frame x → -x for this camera
    kp_m = kp @ M
    kp_m[list(range(13))] = kp_m[list(FLIP_PERM)]          # mirrored left is the new right
    Ts, Ts_m = camera_in_subject_frame(kp, cam), camera_in_subject_frame(kp_m, M @ cam)
    assert np.allclose(Ts_m, Ts * np.array([1, -1, 1]), atol=1e-9)
    th, th_m = upper_body_orientation(kp, R), upper_body_orientation(kp_m, M @ R @ M)
    assert np.isclose(th_m, -th, atol=1e-9)
    # angular velocity of a rotation about the camera's y and z axes flips sign, x stays
    w = np.array([0.1, 0.2, 0.3])
    from mimicam.datasets.geometry import rotation_exp
    Rw = rotation_exp(w)
    Mc = np.diag([-1.0, 1.0, 1.0])
    assert np.allclose(rotation_log(Mc @ Rw @ Mc), w * np.array([1, -1, -1]))
