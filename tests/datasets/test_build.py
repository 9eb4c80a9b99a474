"""The stage runner `mimicam-build`: bad clips skipped, shards + merge, kill-and-resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mimicam.datasets.build import build, parse_shard, run_clip_chain, save_clip_list
from mimicam.datasets.pipeline import Stage, load_npz
from mimicam.datasets.sfm import CameraStage
from mimicam.datasets.write import WriteStage, read_episodes_extra

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture
def rendered(stage_caches):
    """Stage 1-3 caches of 3 rendered clips clip0-2 (8 frames at 4 fps, 320x240), made once per session."""
    return stage_caches


def _fixture(rendered, root, n=3):
    """Copy the rendered clips and caches into `root`; the ClipRefs of the first n clips there."""
    return rendered.copy_to(root)[:n]


class Explode(Stage):
    """A stage that fails on one clip with an unexpected exception."""

    name = "explode"

    def __init__(self, victim: str):
        self.victim = victim

    def done(self, build_root, clip_id):
        return False

    def run(self, clip, build_root):
        if clip.clip_id == self.victim:
            raise ZeroDivisionError("boom")
        return {}


def test_parse_shard():
    assert parse_shard("1/4") == (1, 4) and parse_shard(None) is None
    for bad in ("4/4", "x", "1-4"):
        with pytest.raises(ValueError):
            parse_shard(bad)


def test_bad_clips_are_reported_and_skipped(rendered, tmp_path):
    clips = _fixture(rendered, tmp_path, n=3)
    (tmp_path / "stages" / "perception" / "clip1.npz").unlink()  # → ClipRejected at camera
    stages = [Explode("clip2"), CameraStage(pose_source="gt", min_frames=6)]
    summary = build(clips, stages, WriteStage(progress=False), tmp_path, {}, workers=1, progress=False)
    status = {r["clip_id"]: (r["status"], r["stage"], r["reason"]) for r in summary["clips"]}
    assert status["clip0"][0] == "built"
    assert status["clip1"][:2] == ("rejected", "camera") and "perception cache" in status["clip1"][2]
    assert status["clip2"][:2] == ("error", "explode") and "ZeroDivisionError: boom" in status["clip2"][2]
    assert summary["n_built"] == 1 and summary["frames"] == 8
    assert summary["write"]["episodes"] == 1
    md = (tmp_path / "build_summary.md").read_text()
    assert "| clip1 | rejected | camera |" in md
    assert json.loads((tmp_path / "build_summary.json").read_text())["n_rejected"] == 1


def test_chain_skips_done_stages(rendered, tmp_path):
    clips = _fixture(rendered, tmp_path, n=1)
    cam = CameraStage(pose_source="gt", min_frames=6)
    first = run_clip_chain(clips[0], [cam], tmp_path)
    again = run_clip_chain(clips[0], [cam], tmp_path)
    assert first["info"]["camera"]["frames"] == 8 and again["info"]["camera"] == "cached"


def _compose(overrides):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return compose("build", overrides=overrides)


def test_shards_then_merge_from_config(rendered, tmp_path):
    from mimicam.datasets.build import run_from_config

    clips = _fixture(rendered, tmp_path / "src_build", n=3)
    save_clip_list(tmp_path / "src_build", clips)
    # shards re-use the fixture caches: copy them into each shard's root
    base = ["dataset=build_cached", f"dataset.source={tmp_path / 'src_build'}", f"build_root={tmp_path / 'out'}",
            "dataset.stages.camera.pose_source=gt", "dataset.stages.camera.min_frames=6",
            "dataset.write.progress=false", "progress=false", "workers=1"]
    for i in range(2):
        sub = tmp_path / "out" / "shards" / f"{i}-of-2" / "stages"
        for c in clips[i::2]:
            for stage in ("ingest", "perception", "maps"):
                (sub / stage).mkdir(parents=True, exist_ok=True)
                src = tmp_path / "src_build" / "stages" / stage / f"{c.clip_id}.npz"
                (sub / stage / src.name).write_bytes(src.read_bytes())
        s = run_from_config(_compose(base + [f"shard={i}/2"]))
        assert s["n_built"] == len(clips[i::2])
    merged = run_from_config(_compose(base + ["mode=merge", "shards=2"]))
    assert merged["write"]["episodes"] == 3 and merged["frames"] == 24
    extra = read_episodes_extra(tmp_path / "out" / "lerobot")
    assert sorted(e["clip_id"] for e in extra) == ["clip0", "clip1", "clip2"]
    assert [e["episode_index"] for e in extra] == [0, 1, 2]


def _cli(build_root, extra=()):
    # 320x240 frames want SIFT's upsampled octave (-1, configs/dataset/stages/camera.yaml): at octave 0
    # the rendered fly-by clip registers 3 of 8 frames
    return [sys.executable, "-m", "mimicam.datasets.build", "dataset=build_cached",
            f"dataset.source={build_root}", f"build_root={build_root}", "workers=1", "progress=false",
            "dataset.write.progress=false", "dataset.stages.camera.num_threads=1",
            "dataset.stages.camera.first_octave=-1", "dataset.stages.camera.max_num_features=2048",
            "dataset.stages.camera.min_frames=6", f"hydra.run.dir={build_root}/hydra", *extra]


def test_kill_and_resume_matches_uninterrupted(rendered, tmp_path):
    n = 2
    roots = {}
    for name in ("straight", "killed"):
        root = tmp_path / name
        save_clip_list(root, _fixture(rendered, root, n=n))
        roots[name] = root
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    from mimicam.datasets.build import run_from_config

    straight = run_from_config(_compose(_cli(roots["straight"])[3:-1]))  # same overrides, in-process
    assert straight["n_built"] == n, straight["clips"]

    # kill the second build once the first camera cache is written
    proc = subprocess.Popen(_cli(roots["killed"]), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cam_dir = roots["killed"] / "stages" / "camera"
    t0 = time.time()
    while time.time() - t0 < 120 and len(list(cam_dir.glob("*.npz"))) < 1:
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = sorted(p.name for p in cam_dir.glob("*.npz"))
    assert 1 <= len(done_before) < n, done_before
    assert not (roots["killed"] / "lerobot").exists()  # no half-written dataset in place
    mtimes = {p: (cam_dir / p).stat().st_mtime_ns for p in done_before}

    out = subprocess.run(_cli(roots["killed"]), check=True, env=env, capture_output=True, text=True, timeout=300)
    assert "dataset:" in out.stdout and f"({n} clips, {8 * n} frames)" in out.stdout
    assert {p: (cam_dir / p).stat().st_mtime_ns for p in done_before} == mtimes  # not recomputed
    for c in range(n):
        a = load_npz(roots["straight"] / "stages" / "camera" / f"clip{c}.npz")
        b = load_npz(roots["killed"] / "stages" / "camera" / f"clip{c}.npz")
        assert (a["keep"] == b["keep"]).all() and (a["registered"] == b["registered"]).all()
        np.testing.assert_allclose(a["camera_motion"], b["camera_motion"], atol=1e-4, equal_nan=True)
    ia = json.loads((roots["straight"] / "lerobot" / "meta" / "info.json").read_text())
    ib = json.loads((roots["killed"] / "lerobot" / "meta" / "info.json").read_text())
    assert ia["total_frames"] == ib["total_frames"] == 8 * n and ia["total_episodes"] == ib["total_episodes"] == n


def _episodes(root):
    import pandas as pd

    files = sorted((Path(root) / "lerobot" / "data").rglob("*.parquet"))
    df = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
    return df.drop(columns=["observation.image"]), [d["bytes"] for d in df["observation.image"]]


def test_write_streams_during_the_build_and_a_rerun_keeps_it(rendered, tmp_path):
    """Episodes written while the other clips' chains run (2 workers) are the dataset a write from the
    finished caches gives; a rerun with every stage cached keeps that dataset."""
    clips = _fixture(rendered, tmp_path / "a", n=3)
    cam = CameraStage(pose_source="gt", min_frames=6)
    s = build(clips, [cam], WriteStage(progress=False), tmp_path / "a", {}, workers=2, progress=False)
    assert s["write"]["episodes"] == 3 and s["write"]["skipped"] is False
    _fixture(rendered, tmp_path / "b", n=3)
    for c in clips:  # the same caches, written in one go afterwards
        src = tmp_path / "a" / "stages" / "camera" / f"{c.clip_id}.npz"
        (tmp_path / "b" / "stages" / "camera").mkdir(parents=True, exist_ok=True)
        (tmp_path / "b" / "stages" / "camera" / src.name).write_bytes(src.read_bytes())
    WriteStage(progress=False).run(tmp_path / "b", clips, {})
    (da, ia), (db, ib) = _episodes(tmp_path / "a"), _episodes(tmp_path / "b")
    assert len(da) == 24 and ia == ib
    for col in da.columns:
        assert [np.asarray(v).tolist() for v in da[col]] == [np.asarray(v).tolist() for v in db[col]], col
    info = tmp_path / "a" / "lerobot" / "meta" / "info.json"
    before = info.stat().st_mtime_ns
    again = build(clips, [cam], WriteStage(progress=False), tmp_path / "a", {}, workers=1, progress=False)
    assert again["write"]["skipped"] is True and info.stat().st_mtime_ns == before


def test_a_failed_streamed_write_is_reported_and_leaves_nothing(rendered, tmp_path, fail_writing):
    clips = _fixture(rendered, tmp_path, n=3)
    fail_writing("clip1", OSError("disk full"))
    s = build(clips, [CameraStage(pose_source="gt", min_frames=6)], WriteStage(progress=False), tmp_path, {},
              workers=1, progress=False)
    assert s["n_built"] == 3 and "OSError: disk full" in s["write"]["error"]
    assert not (tmp_path / "lerobot").exists() and not list(tmp_path.glob(".lerobot.tmp-*"))
    assert len(list((tmp_path / "stages" / "camera").glob("*.npz"))) == 3  # the caches stay
