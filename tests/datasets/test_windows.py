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


def test_a_failed_load_names_the_dataset_and_the_full_disk(dataset_root, monkeypatch):
    import lerobot.datasets.lerobot_dataset as lr

    class FullDisk:
        def __init__(self, *a, **k):
            try:
                raise OSError(28, "No space left on device")
            except OSError as e:
                raise RuntimeError("An error occurred while generating the dataset") from e

    monkeypatch.setattr(lr, "LeRobotDataset", FullDisk)
    monkeypatch.setenv("HF_DATASETS_CACHE", "/somewhere/cache")
    with pytest.raises(W.DatasetError) as err:
        W.load_episodes(dataset_root, "mimicam/test")
    msg = str(err.value)
    assert str(dataset_root) in msg and "No space left on device" in msg and "/somewhere/cache" in msg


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


def test_snippets_are_the_style_extractors(dataset_root):
    """The windows cut with the model's cutter; a clip shorter than one snippet is a DatasetError."""
    from mimicam.models.style_extractor import cut_snippets

    ep = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])[0]
    fg, bg = W.fg_bg_snippets(ep)
    assert fg.shape == (1 + (T - 8) // 4, 8, 6) and bg.shape == (1 + (T - 8) // 4, 8, 128)
    assert fg.dtype == bg.dtype == np.float32
    assert np.array_equal(fg, cut_snippets(ep.data["observation.fg"].astype(np.float32)))
    assert fg[1, 0, 0] == 4 and fg[-1, -1, 0] == 4 * (len(fg) - 1) + 7
    short = W.Episode(0, "short", "train", [], {k: v[:5] for k, v in ep.data.items()})
    with pytest.raises(W.DatasetError, match="short: .*shorter than one snippet"):
        W.fg_bg_snippets(short)


def test_style_data_pads_and_masks(dataset_root):
    eps = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])
    data = W.StyleData(eps, flip=True, crops_per_clip=2, min_snippets=3, seed=0)
    b = data.batch(torch.arange(len(data)))
    assert b["fg_snippets"].shape[2:] == (8, 6) and b["bg_snippets"].shape[2:] == (8, 128)
    lengths = b["snippet_mask"].sum(1)
    assert lengths.max() == 1 + (T - 8) // 4 and lengths.min() >= 3
    assert len(data) == 3 * 2 * 3  # 3 clips x (orig + flip) x (whole + 2 crops)
    assert set(b["style"].tolist()) == {0, 1}


def test_style_data_takes_the_labelled_segments_of_mixed_clips():
    mixed = _motion_episode(5, 1, T_=40)
    mixed.data["style"] = np.array([1] * 14 + [3] * 20 + [2] * 6)  # the last run is under 2 snippets (12 frames)
    parts = W.segment_episodes(mixed, 12)
    assert [(p.clip_id, p.single_style, p.length) for p in parts] == [("clip5#0", 1, 14), ("clip5#1", 3, 20)]
    assert np.array_equal(parts[1].data["action.camera_motion"], mixed.data["action.camera_motion"][14:34])
    eps = [_motion_episode(0, 0), mixed]
    assert len(W.StyleData(eps, flip=False)) == 1
    data = W.StyleData(eps, flip=False, mixed_segments=True)
    assert data.tensors["style"].tolist() == [0, 1, 3]
    assert data.tensors["snippet_mask"].sum(1).tolist() == [4, 2, 4]  # 20, 14, 20 frames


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


# -- the windows read the model's window_spec ---------------------------------------------------------
def _map_episode(index: int, T_: int, split: str = "train") -> W.Episode:
    t = np.arange(T_, dtype=np.float32)
    data = {"observation.image": np.broadcast_to(t[:, None, None, None], (T_, 4, 8, 3)).astype(np.uint8),
            "observation.keypoint_maps": np.broadcast_to(t[:, None, None, None], (T_, 13, 2, 4)).copy(),
            "observation.flow": np.broadcast_to(t[:, None, None, None], (T_, 2, 2, 4)).copy(),
            "frame_valid": np.ones(T_, bool), "style": np.zeros(T_, np.int64)}
    return W.Episode(index, f"maps{index}", split, ["fly-by"], data)


def test_viewpoint_windows_follow_the_model_spec(dataset_root):
    from mimicam.models.viewpoint_lstm import ViewpointLSTM
    from mimicam.train import data as D

    for history, min_window in ((5, 20), (3, 12)):
        spec = ViewpointLSTM(hidden_size=8, history=history, min_window=min_window).window_spec
        sets = D.viewpoint(str(dataset_root), "mimicam/test", window_spec=spec, flip=False)
        b = sets["train"].batch(torch.arange(len(sets["train"])))
        assert b["shot_past"].shape[1:] == (history, 5)
        # one tuple per (window length >= min_window, start) in each of the 3 train clips (one invalid frame)
        start = b["shot_past"][:, 0, 0] % 100
        assert torch.equal(b["shot_next"][:, 0] % 100, start + history)
        assert ((b["shot_desired"][:, 0] % 100) - start >= min_window - 1).all()
        direct = W.ViewpointData(W.load_episodes(dataset_root, "mimicam/test", splits=["train"]), history,
                                 min_window, flip=False)
        assert torch.equal(direct.tensors["shot_past"], sets["train"].tensors["shot_past"])


def test_planner_windows_follow_the_model_spec():
    from mimicam.models.convlstm_planner import ConvLSTMPlanner

    eps = [_map_episode(0, 12), _map_episode(1, 9)]
    for m, n in ((5, 5), (3, 2)):
        data = W.PlannerData.from_spec(eps, ConvLSTMPlanner(n_input=m, n_output=n).window_spec, flip=False)
        assert len(data) == sum(T_ - m - n + 1 for T_ in (12, 9))
        b = data.batch(torch.arange(len(data)))
        assert b["image"].shape[1] == m and b["keypoint_maps"].shape[1] == m and b["flow"].shape[1] == m
        assert b["future_keypoint_maps"].shape[1] == n and b["future_flow"].shape[1] == n
        last = b["keypoint_maps"][:, -1, 0, 0, 0]
        assert torch.equal(b["future_flow"][:, 0, 0, 0, 0], last + 1)
        assert torch.equal(b["keypoint_maps"][:, 0, 0, 0, 0], last - (m - 1))


def test_planner_normalization_sees_each_frame_once():
    from mimicam.models.convlstm_planner import ConvLSTMPlanner

    eps = [_map_episode(0, 12), _map_episode(1, 9)]
    data = W.PlannerData.from_spec(eps, ConvLSTMPlanner(n_input=3, n_output=2).window_spec, flip=True)
    batches = list(data.normalization_batches())
    assert [b["flow"].shape[1] for b in batches] == [12, 9]  # the source clips, not their mirrored copies
    img = torch.cat([b["image"][0] for b in batches])
    assert img.shape[1] == 3 and img.min() >= 0.0 and img.max() <= 1.0
    flow = torch.cat([b["flow"][0] for b in batches])
    stats = ConvLSTMPlanner(n_input=3, n_output=2).compute_normalization(batches)
    assert torch.allclose(stats["flow_scale"], flow.movedim(1, -1).reshape(-1, 2).pow(2).mean(0).sqrt(), atol=1e-5)


def test_style_windows_read_the_snippet_spec(dataset_root):
    from mimicam.models.style_extractor import StyleExtractor

    eps = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])
    data = W.StyleData.from_spec(eps, StyleExtractor.window_spec, flip=False)
    assert data.tensors["fg_snippets"].shape[1:] == (1 + (T - 8) // 4, 8, 6)
    other = W.StyleData.from_spec(eps, {"unit": "episode", "snippet_length": 6, "snippet_stride": 3}, flip=False)
    assert other.tensors["fg_snippets"].shape[1:] == (1 + (T - 6) // 3, 6, 6)


def test_a_spec_of_the_wrong_model_is_refused():
    from mimicam.models.style_extractor import StyleExtractor

    with pytest.raises(W.DatasetError, match="unit 'shot_tuple'"):
        W.ViewpointData.from_spec([], StyleExtractor.window_spec)
    with pytest.raises(W.DatasetError, match="lacks"):
        W.PlannerData.from_spec([], {"unit": "frame_window", "n_input": 3})


def test_recipe_configs_leave_the_window_shape_to_the_model(tmp_path, dataset_root):
    """`configs/recipe/*` repeat no K / min_window / M / N: a model override alone changes the windows."""
    from hydra.utils import instantiate

    from mimicam.core.checkpoint import build_model
    from mimicam.eval.debug_data import compose

    cfg = compose("train", ["recipe=viewpoint", f"dataset.root={dataset_root}", "dataset.repo_id=mimicam/test",
                            "model.history=3", "model.min_window=10", "model.hidden_size=8"])
    assert not {"k", "min_window"} & set(cfg.recipe.data)
    model = build_model(dict(cfg.model))
    sets = instantiate(cfg.recipe.data, _convert_="all", window_spec=model.window_spec)
    assert sets["train"].tensors["shot_past"].shape[1] == 3
    planner = compose("train", ["recipe=planner"])
    assert not {"m", "n"} & set(planner.recipe.data)


# -- motion pairs: embeddings in, slices out ----------------------------------------------------------
def _motion_episode(index: int, style: int, T_: int = 20, split: str = "train") -> W.Episode:
    t = np.arange(T_, dtype=np.float32)
    data = {"observation.fg": np.tile(t[:, None], (1, 6)) * 0.01, "observation.bg_motion": np.zeros((T_, 2, 8, 8)),
            "action.camera_motion": np.tile(t[:, None], (1, 7)) + 100 * index, "style": np.full(T_, style)}
    return W.Episode(index, f"clip{index}", split, [], data)


def _embeddings(eps, flip):
    """Hand-made embeddings: snippet s of every clip = [s, 0, ...], so DTW pairs snippet s with s."""
    out = {}
    for e in eps:
        S = 1 + (e.length - 8) // 4
        emb = {"fg": np.tile(np.arange(S, dtype=np.float32)[:, None], (1, 2)), "bg": np.zeros((S, 0), np.float32),
               "style": np.full(4, e.index, np.float32)}
        out[e.clip_id] = emb
        if flip:
            out[e.clip_id + "~flip"] = {k: v + 0.5 for k, v in emb.items()}
    return out


def _add_dense(eps, emb):
    """Hand-made dense windows: the window ending at frame t of every clip = [1000 + t - 7, ...]."""
    for e in eps:
        n = e.length - 7
        emb[e.clip_id] |= {"fg_dense": np.tile(1000 + np.arange(n, dtype=np.float32)[:, None], (1, 2)),
                           "bg_dense": np.zeros((n, 0), np.float32)}


def test_motion_pairs_slice_the_given_embeddings():
    from mimicam.models.motion_predictor import MotionPredictor

    eps = [_motion_episode(0, 1), _motion_episode(1, 1), _motion_episode(2, 2)]  # style 2 has no partner
    data = W.MotionData.from_spec(eps, _embeddings(eps, False), MotionPredictor.window_spec, pairs_per_clip=3,
                                  flip=False)
    b = data.tensors
    # clips 0 and 1 pair with each other; snippets 0..2 end at frames 7, 11, 15 (snippet 3 ends at 19 = last)
    assert len(data) == 2 * 3
    t = b["motion"][:, 0] % 100
    assert sorted(t.tolist()) == [7, 7, 11, 11, 15, 15]
    assert torch.equal(b["motion_next"][:, 0] % 100, t + 1) and torch.equal(b["motion_prev"][:, 0] % 100, t - 1)
    assert torch.equal(b["style_motion"][:, 0] % 100, t)                    # diagonal DTW: same snippet
    own = b["motion"][:, 0] // 100
    assert torch.equal(b["style_motion"][:, 0] // 100, 1 - own)             # the other clip is the demo
    assert torch.equal(b["style_feature"][:, 0], 1 - own)                    # the demo's style feature
    assert torch.equal(b["fg_embed"][:, 0], (t - 7) / 4)                     # content snippet's embedding


def test_motion_pairs_need_embeddings_of_the_mirrored_copies():
    eps = [_motion_episode(0, 1), _motion_episode(1, 1)]
    with pytest.raises(W.MissingEmbeddings, match="clip0~flip"):
        W.MotionData(eps, _embeddings(eps, False), flip=True)
    data = W.MotionData(eps, _embeddings(eps, True), pairs_per_clip=1, flip=True)
    b = data.tensors
    assert len(data) == 4 * 3  # 4 contents (2 clips + mirrors) x 1 demo x 3 snippets
    content_mirrored, demo_mirrored = b["motion"][:, 1] < 0, b["style_motion"][:, 1] < 0  # ω_y flips sign
    assert content_mirrored.sum() == 6
    assert torch.equal(b["fg_embed"][:, 0] % 1 == 0.5, content_mirrored)     # each copy with its own embeddings
    assert torch.equal(b["style_feature"][:, 0] % 1 == 0.5, demo_mirrored)


def test_turn_aligned_demos_turn_the_way_their_content_does():
    eps = [_motion_episode(0, 1), _motion_episode(1, 1), _motion_episode(2, 2), _motion_episode(3, 2)]
    emb = _embeddings(eps, True)
    # every content draws both copies of its partner (pairs_per_clip=2): half the demos turn the other way
    b = W.MotionData(eps, emb, pairs_per_clip=2, flip=True).tensors
    agree = torch.sign(b["style_motion"][:, 1]) == torch.sign(b["motion"][:, 1])
    assert agree.float().mean() == 0.5
    b = W.MotionData(eps, emb, pairs_per_clip=2, flip=True, turn_aligned=[1]).tensors
    agree = torch.sign(b["style_motion"][:, 1]) == torch.sign(b["motion"][:, 1])
    assert agree[b["style_id"] == 1].all()                        # style 1: the copy that turns the same way
    assert agree[b["style_id"] == 2].float().mean() == 0.5        # style 2 is not aligned
    assert torch.equal(b["style_feature"][:, 0] % 1 == 0.5, b["style_motion"][:, 1] < 0)  # with that copy's embeddings


def test_mixed_content_pairs_each_style_run_with_demos_of_its_style():
    mixed = _motion_episode(2, 1)
    mixed.data["style"] = np.array([1] * 12 + [2] * 8)  # snippets end at 7, 11 (style 1), 15, 19 (style 2)
    eps = [_motion_episode(0, 1), _motion_episode(1, 2), mixed]  # no single style has a partner
    with pytest.raises(W.DatasetError, match="no motion-predictor pairs"):
        W.MotionData(eps, _embeddings(eps, False), pairs_per_clip=3, flip=False)
    b = W.MotionData(eps, _embeddings(eps, False), pairs_per_clip=3, flip=False, mixed_content=True).tensors
    t = b["motion"][:, 0] % 100
    assert sorted(t.tolist()) == [7, 11, 15] and torch.all(b["motion"][:, 0] // 100 == 2)  # the mixed clip only
    by_t = {int(a): (int(f), int(s)) for a, f, s in zip(t, b["style_feature"][:, 0], b["style_id"])}
    assert by_t == {7: (0, 1), 11: (0, 1), 15: (1, 2)}  # each run's demo: the clip of its style


def _dense_pairs(missing: str, **kw):
    """Pairs of two style-1 clips that need dense windows: refused without them (`missing` in the error),
    then built with `_add_dense`'s."""
    eps = [_motion_episode(0, 1), _motion_episode(1, 1)]
    emb = _embeddings(eps, False)
    with pytest.raises(W.MissingEmbeddings, match=missing):
        W.MotionData(eps, emb, pairs_per_clip=1, flip=False, **kw)
    _add_dense(eps, emb)
    return W.MotionData(eps, emb, pairs_per_clip=1, flip=False, **kw).tensors


def test_content_stride_one_gives_a_state_per_frame_from_the_dense_windows():
    b = _dense_pairs("dense", content_stride=1)
    t = b["motion"][:, 0] % 100
    assert sorted(t.tolist()) == sorted(list(range(7, 19)) * 2)  # every frame with a next motion
    assert torch.equal(b["motion_next"][:, 0] % 100, t + 1)
    at_snippet = (t - 7) % 4 == 0
    # a snippet's own last frame keeps its snippet embedding; the others take the window ending there
    assert torch.equal(b["fg_embed"][at_snippet, 0], (t[at_snippet] - 7) / 4)
    assert torch.equal(b["fg_embed"][~at_snippet, 0], 1000 + t[~at_snippet] - 7)
    assert torch.equal(b["style_motion"][:, 0] % 100, t)  # the matched style snippet shifted as far


def test_unrolled_pairs_hold_the_next_decisions_a_frame_apart():
    b = _dense_pairs("unroll 3", unroll=3)
    t = b["motion"][:, 0] % 100
    assert sorted(t.tolist()) == [7, 7, 11, 11, 15, 15]  # snippets ending at 7, 11, 15 have two more decisions
    assert b["unroll_target"].shape == (6, 2, 7)
    assert torch.equal(b["unroll_target"][:, :, 0] % 100, t[:, None] + torch.tensor([2.0, 3.0]))  # a_{t+2}, a_{t+3}
    assert torch.equal(b["unroll_size"] % 100, t[:, None] + torch.tensor([1.0, 2.0]))      # measured at t+1, t+2
    assert torch.equal(b["unroll_demo_motion"][:, :, 0] % 100, t[:, None] + torch.tensor([1.0, 2.0]))
    assert torch.equal(b["unroll_fg_embed"][:, :, 0], 1000 + t[:, None] - 7 + torch.tensor([1.0, 2.0]))


def test_style_embeddings_step_gives_what_motion_data_slices(dataset_root):
    """`train.data.style_embeddings`: one entry per single-style clip and its mirror, = embed_clip."""
    from mimicam.models.style_extractor import StyleExtractor
    from mimicam.train import data as D

    torch.manual_seed(0)
    model = StyleExtractor(fg_hidden=8, bg_hidden=8, video_hidden=8)
    eps = W.load_episodes(dataset_root, "mimicam/test", splits=["train"])
    emb = D.style_embeddings(model, eps, flip=True)
    assert sorted(emb) == sorted([e.clip_id for e in eps] + [e.clip_id + "~flip" for e in eps])
    S = 1 + (T - 8) // 4
    assert emb["clip0"]["fg"].shape == (S, 8) and emb["clip0"]["bg"].shape == (S, 8)
    assert emb["clip0"]["style"].shape == (16,)
    mirrored = W.flip_episode(eps[1])
    again = model.embed_clip(mirrored.data["observation.fg"], mirrored.data["observation.bg_motion"])
    assert all(np.array_equal(again[k], emb["clip1~flip"][k]) for k in again)
    data = W.MotionData(eps, emb, pairs_per_clip=2, flip=True)
    assert len(data) > 0 and data.tensors["fg_embed"].shape[1] == 8
    dense = D.style_embeddings(model, eps[:1], flip=False, dense=True)["clip0"]
    assert dense["fg_dense"].shape == (T - 7, 8) and dense["bg_dense"].shape == (T - 7, 8)
    # the window ending at frame 7 + 4 s is snippet s
    assert np.allclose(dense["fg_dense"][::4][:S], emb["clip0"]["fg"], atol=1e-6)
