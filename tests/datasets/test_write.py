"""Stage 5: LeRobot write, reload with windows and pad masks, splits, shard merge."""

import json

import numpy as np
import pytest

from mimicam.datasets.geometry import STYLE_IDS
from mimicam.datasets.pipeline import load_npz
from mimicam.datasets.sfm import CameraStage
from mimicam.datasets.write import (
    WriteStage,
    assign_splits,
    merge_datasets,
    read_episodes_extra,
    segments_of,
)


def _built_clips(stage_caches, root, n=3):
    """The first n rendered clips clip0.. (follow, fly-by, super-dolly; 8 frames at 4 fps) with their
    stage 1-3 caches copied into `root`, and camera caches from the GT poses."""
    assert stage_caches.styles[:3] == ("follow", "fly-by", "super-dolly")
    clips = stage_caches.copy_to(root)[:n]
    for c in clips:
        CameraStage(pose_source="gt", min_frames=6).run(c, root)
    return clips


def test_write_reload_and_windows(tmp_path, stage_caches):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    clips = _built_clips(stage_caches, tmp_path)
    splits = {"clip0": "train", "clip1": "val", "clip2": "test"}
    w = WriteStage(progress=False)
    info = w.run(tmp_path, clips, splits)
    assert info["episodes"] == 3 and info["frames"] == 24 and not info["skipped"]
    assert w.run(tmp_path, clips, splits)["skipped"]  # unchanged caches: no rewrite

    root = tmp_path / "lerobot"
    ds = LeRobotDataset("mimicam/synthetic", root=root, video_backend="pyav",
                        delta_timestamps={"observation.shot": [-0.5, -0.25, 0.0],
                                          "action.camera_motion": [0.0, 0.25, 0.5]})
    assert ds.num_episodes == 3 and len(ds) == 24
    first = ds[0]
    assert first["observation.image"].shape == (3, 160, 320)
    assert first["observation.shot"].shape == (3, 5)
    assert first["observation.shot_is_pad"].tolist() == [True, True, False]
    assert first["action.camera_motion_is_pad"].tolist() == [False, False, False]
    last = ds[7]  # last frame of episode 0
    assert last["action.camera_motion_is_pad"].tolist() == [False, True, True]
    assert first["task"] == "follow" and int(first["style"]) == STYLE_IDS["follow"]
    assert ds[8]["task"] == "fly-by" and int(ds[8]["style"]) == STYLE_IDS["fly-by"]
    assert ds[16]["task"] == "super-dolly" and int(ds[16]["style"]) == STYLE_IDS["super-dolly"]
    # the stored label is the camera cache's
    cam = load_npz(tmp_path / "stages" / "camera" / "clip1.npz")
    np.testing.assert_allclose(ds[10]["action.camera_motion"][0].numpy(), cam["camera_motion"][2], atol=1e-6)

    extra = read_episodes_extra(root)
    assert [e["split"] for e in extra] == ["train", "val", "test"]
    assert extra[1]["segments"] == [{"style": "fly-by", "style_id": STYLE_IDS["fly-by"], "start": 0, "end": 8}]
    assert extra[0]["source"] == "synthetic:clip0" and extra[0]["fps"] == 4
    assert [e["pose_source"] for e in extra] == [str(load_npz(tmp_path / "stages" / "camera" / f"clip{i}.npz")
                                                 ["pose_source"]) for i in range(3)]
    assert not list(tmp_path.glob(".lerobot.tmp-*"))  # temp dir swapped in, nothing left


def test_write_is_atomic_when_interrupted(tmp_path, fail_writing, stage_caches):
    clips = _built_clips(stage_caches, tmp_path, n=2)
    w = WriteStage(progress=False)
    w.run(tmp_path, clips, {})
    before = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    # a clip whose motion cache is broken makes the rewrite fail half-way
    (tmp_path / "stages" / "camera" / "clip1.npz").touch()  # new mtime → rewrite needed
    fail_writing("clip1", RuntimeError("disk full"))
    with pytest.raises(RuntimeError, match="disk full"):
        w.run(tmp_path, clips, {})
    after = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    assert after == before  # the old dataset is still whole
    assert not list(tmp_path.glob(".lerobot.tmp-*"))


def test_splits_seeded_stratified_and_held_out():
    tasks = {f"f{i}": "follow" for i in range(20)}
    tasks.update({f"o{i}": "orbiting" for i in range(10)})
    tasks.update({"m0": "fly-by+super-dolly", "s0": "super-dolly"})
    a = assign_splits(tasks, 0.2, 0.2, held_out_styles=["super-dolly"], seed=1)
    assert a == assign_splits(dict(reversed(list(tasks.items()))), 0.2, 0.2, ["super-dolly"], seed=1)
    assert a["m0"] == "test" and a["s0"] == "test"
    follow = [a[f"f{i}"] for i in range(20)]
    assert follow.count("test") == 4 and follow.count("val") == 4 and follow.count("train") == 12
    orbit = [a[f"o{i}"] for i in range(10)]
    assert orbit.count("test") == 2 and orbit.count("val") == 2
    b = assign_splits(tasks, 0.2, 0.2, held_out_styles=["super-dolly"], seed=2)
    assert a != b
    # a single clip of a task stays in train
    assert assign_splits({"x": "follow"}, 0.3, 0.3) == {"x": "train"}
    with pytest.raises(ValueError, match="unknown style"):
        assign_splits(tasks, held_out_styles=["dolly"])


def test_segments_of_runs():
    assert segments_of(np.array([0, 0, 3, 3, 3])) == [
        {"style": "fly-by", "style_id": 0, "start": 0, "end": 2},
        {"style": "orbiting", "style_id": 3, "start": 2, "end": 5}]


def test_merge_shard_datasets(tmp_path, stage_caches):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    clips = _built_clips(stage_caches, tmp_path / "all", n=3)
    roots = []
    for i, part in enumerate([clips[:2], clips[2:]]):
        root = tmp_path / f"shard{i}"
        for c in part:  # each shard holds the caches of its clips
            for stage in ("ingest", "perception", "maps", "camera"):
                dst = root / "stages" / stage
                dst.mkdir(parents=True, exist_ok=True)
                (dst / f"{c.clip_id}.npz").write_bytes(
                    (tmp_path / "all" / "stages" / stage / f"{c.clip_id}.npz").read_bytes())
        WriteStage(progress=False).run(root, part, {c.clip_id: "train" for c in part})
        roots.append(root / "lerobot")
    info = merge_datasets(roots, tmp_path / "merged", "mimicam/synthetic")
    assert info["episodes"] == 3 and info["frames"] == 24
    ds = LeRobotDataset("mimicam/synthetic", root=tmp_path / "merged", video_backend="pyav")
    assert ds.num_episodes == 3 and len(ds) == 24
    assert int(ds[16]["episode_index"]) == 2
    extra = read_episodes_extra(tmp_path / "merged")
    assert [(e["episode_index"], e["clip_id"]) for e in extra] == [(0, "clip0"), (1, "clip1"), (2, "clip2")]
    # same frame content after the merge
    cam = load_npz(tmp_path / "all" / "stages" / "camera" / "clip2.npz")
    np.testing.assert_allclose(ds[17]["observation.shot"].numpy(), cam["shot"][1], atol=1e-6)
