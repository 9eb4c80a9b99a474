"""Clips on disk follow docs/interface.md §2; same seed → same bytes; interrupted runs resume."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.datasets.synthetic.errors import BvhError, SynthConfigError
from mimicam.datasets.synthetic.generate import generate_clip, read_video

CONFIGS = str(Path(__file__).resolve().parents[3] / "configs")
GT_KEYS = {  # key: (dtype kind, shape with T as None)
    "K": ("f", (3, 3)), "image_size": ("i", (2,)), "fps": ("f", ()), "timestamps": ("f", (None,)),
    "R_c2w": ("f", (None, 3, 3)), "t_c2w": ("f", (None, 3)), "keypoints3d": ("f", (None, 13, 3)),
    "root3d": ("f", (None, 3)), "keypoints2d": ("f", (None, 13, 2)), "visible": ("b", (None, 13)),
    "in_frame": ("b", (None, 13)), "bbox_xywh": ("f", (None, 4)), "orientation": ("f", (None,)),
    "style": ("i", (None,)), "subject_height": ("f", ()), "lens_k1": ("f", ()),
}


def test_clip_files_follow_the_interface(tiny_dataset):
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    assert len(manifest["clips"]) == 3 and manifest["config"]["seed"] == 3
    assert sum(len(c["styles"]) > 1 for c in manifest["clips"]) == 1          # mixed_fraction 0.34 of 3
    for entry in manifest["clips"]:
        d = tiny_dataset / "clips" / entry["clip_id"]
        gt = np.load(d / "gt.npz")
        assert set(gt.files) == set(GT_KEYS)
        T = entry["n_frames"]
        assert T == 48
        for k, (kind, shape) in GT_KEYS.items():
            assert gt[k].dtype.kind == kind and gt[k].dtype.itemsize in (1, 8), k
            assert gt[k].shape == tuple(T if s is None else s for s in shape), k
        assert gt["image_size"].tolist() == [320, 240] and float(gt["fps"]) == 12.0
        np.testing.assert_allclose(np.linalg.det(gt["R_c2w"]), 1.0, atol=1e-9)
        assert 1.6 <= float(gt["subject_height"]) <= 1.9
        meta = json.loads((d / "meta.json").read_text())
        assert meta["seed"] == entry["seed"] and meta["config"]["width"] == 320
        segs = meta["segments"]
        assert segs[0]["start"] == 0 and segs[-1]["end"] == T
        for s in segs:
            assert s["style"] in STYLE_NAMES and (gt["style"][s["start"]:s["end"]] == s["style_id"]).all()
        frames = read_video(d / "video.mp4")
        assert frames.shape == (T, 240, 320, 3)
        assert frames.std() > 10                                                 # textured, not blank
        # the subject is seen in a good share of the frames (a fly-through leaves it behind: ~50 %
        # of a 4 s clip) and its box is inside the frame
        assert gt["visible"].any(1).mean() > 0.3
        b = gt["bbox_xywh"]
        assert (b[:, 0] >= 0).all() and (b[:, 0] + b[:, 2] <= 320).all() and (b[:, 1] + b[:, 3] <= 240).all()


def test_same_seed_same_bytes(tmp_path, tiny_spec):
    spec = tiny_spec(n_clips=1)
    clip = spec.plan(seed=11)[0]
    a = generate_clip(spec, clip, tmp_path / "a")
    b = generate_clip(spec, clip, tmp_path / "b")
    assert (a / "gt.npz").read_bytes() == (b / "gt.npz").read_bytes()
    np.testing.assert_array_equal(read_video(a / "video.mp4"), read_video(b / "video.mp4"))
    other = generate_clip(spec, spec.plan(seed=12)[0], tmp_path / "c")
    assert (other / "gt.npz").read_bytes() != (a / "gt.npz").read_bytes()


def test_interrupted_run_resumes(tmp_path, tiny_spec):
    spec = tiny_spec(n_clips=3)
    spec.generate(tmp_path, seed=5, progress=False)
    clips = sorted((tmp_path / "clips").iterdir())
    stamps = {c.name: (c / "gt.npz").stat().st_mtime_ns for c in clips}
    # simulate a crash: one clip missing, a half-written temp folder left behind
    shutil.rmtree(clips[1])
    stale = tmp_path / "clips" / f".tmp-{clips[1].name}-99999"
    stale.mkdir()
    (stale / "gt.npz").write_bytes(b"partial")
    spec.generate(tmp_path, seed=5, progress=False)
    assert not stale.exists()
    for c in clips:
        assert (c / "gt.npz").is_file() and (c / "video.mp4").is_file()
    assert (clips[0] / "gt.npz").stat().st_mtime_ns == stamps[clips[0].name]
    assert (clips[2] / "gt.npz").stat().st_mtime_ns == stamps[clips[2].name]
    assert len(json.loads((tmp_path / "manifest.json").read_text())["clips"]) == 3


def test_hydra_config_debug_generates(tmp_path):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose("synth", overrides=["debug=default", "size.n_clips=2", "size.clip_seconds=1.0",
                                          "dataset.world.texture_size=1024"])
    assert cfg.dataset.width == 320 and cfg.dataset.n_clips == 2
    spec = instantiate(cfg.dataset, _convert_="all")
    out = spec.generate(tmp_path / "ds", seed=cfg.seed, progress=False)
    assert len(list((out / "clips").iterdir())) == 2
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        rnd = compose("synth", overrides=["dataset=synthetic_random", "debug=default"])
    spec = instantiate(rnd.dataset, _convert_="all")
    assert all(c["styles"] == ["random"] for c in spec.plan(0))
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        oth = compose("synth", overrides=["dataset=synthetic_other", "debug=default", "size.n_clips=4"])
    spec = instantiate(oth.dataset, _convert_="all")
    assert sorted(c["styles"][0] for c in spec.plan(0)) == ["hover", "hover", "random", "random"]
    assert spec.hfov_deg == [50.0, 95.0]  # synthetic_real's world


def test_console_entry_debug(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "mimicam.datasets.synthetic.main", "debug=default", f"out_dir={tmp_path / 'out'}",
           "size.n_clips=2", "size.clip_seconds=1.0", "progress=false", f"hydra.run.dir={tmp_path / 'h'}"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == str((tmp_path / "out").resolve())
    assert len(json.loads((tmp_path / "out" / "manifest.json").read_text())["clips"]) == 2
    bad = subprocess.run(cmd[:3] + [f"out_dir={tmp_path / 'bad'}", "dataset.styles=[fly-by,moonwalk]",
                                    f"hydra.run.dir={tmp_path / 'h2'}"], capture_output=True, text=True, env=env, timeout=60, check=False)
    assert bad.returncode == 2 and "unknown style 'moonwalk'" in bad.stderr


def test_bad_configuration_is_reported(tmp_path, tiny_spec):
    with pytest.raises(SynthConfigError, match="unknown style 'orbit'"):
        tiny_spec(styles=["orbit"])
    with pytest.raises(SynthConfigError, match="impossible drone limits"):
        tiny_spec(limits={"a_max": -1.0})
    with pytest.raises(SynthConfigError, match="camera must be"):
        tiny_spec(camera="handheld")
    with pytest.raises(SynthConfigError, match="unknown style 'hover'"):  # a camera of no style, not a style
        tiny_spec(styles=["follow", "hover"])
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Wrotation\n}\n")
    with pytest.raises(BvhError, match="broken.bvh"):
        tiny_spec(motions={"bvh_files": [str(bad)]})
    with pytest.raises(SynthConfigError, match="does not exist"):
        tiny_spec(motions={"bvh_files": [str(tmp_path / "missing.bvh")]})


def test_bvh_clips_render(tmp_path, tiny_spec, mocap_dir):
    spec = tiny_spec(n_clips=1, motions={"bvh_fraction": 1.0})
    d = generate_clip(spec, spec.plan(seed=2)[0], tmp_path)
    meta = json.loads((d / "meta.json").read_text())
    assert meta["motion"].startswith("bvh:cmu_131")


def test_parallel_workers_match_sequential(tmp_path, tiny_spec):
    spec = tiny_spec(n_clips=2)
    spec.generate(tmp_path / "seq", seed=8, workers=1, progress=False)
    spec.generate(tmp_path / "par", seed=8, workers=2, progress=False)
    for c in spec.plan(8):
        a = (tmp_path / "seq" / "clips" / c["clip_id"] / "gt.npz").read_bytes()
        b = (tmp_path / "par" / "clips" / c["clip_id"] / "gt.npz").read_bytes()
        assert a == b


def test_a_clip_that_cannot_be_drawn_is_reported_and_left_out(tmp_path, tiny_spec, monkeypatch):
    """One clip whose camera path cannot be drawn does not stop the dataset: it is warned about, left out
    of the manifest's clips and listed under `failed`; when no clip can be drawn, that is an error."""
    from mimicam.datasets.synthetic import generate as G
    from mimicam.datasets.synthetic.errors import TrajectoryError

    real = G.generate_clip

    def flaky(spec, clip, out_dir):
        if clip["clip_id"] == "clip_0001":
            raise TrajectoryError(f"clip {clip['clip_id']}: subject below 3% of the frame height")
        return real(spec, clip, out_dir)

    monkeypatch.setattr(G, "generate_clip", flaky)
    with pytest.warns(UserWarning, match="clip clip_0001 left out of .*: clip clip_0001: subject below 3%"):
        tiny_spec(n_clips=3).generate(tmp_path / "a", seed=5, progress=False)
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert [c["clip_id"] for c in manifest["clips"]] == ["clip_0000", "clip_0002"]
    assert manifest["failed"] == [{"clip_id": "clip_0001", "error": "clip clip_0001: subject below 3% of the frame height"}]
    assert not (tmp_path / "a" / "clips" / "clip_0001").exists()
    monkeypatch.setattr(G, "generate_clip", real)
    impossible = tiny_spec(n_clips=2, framing={"screen_height": [0.1, 0.1], "min_screen_height": 0.95})
    with pytest.raises(TrajectoryError, match="no clip of .* could be drawn"):
        impossible.generate(tmp_path / "b", seed=5, progress=False)


def test_manifest_names_the_subject_motions_source(tmp_path, tiny_spec):
    """Without BVH files every motion is procedural, and the manifest says so (the same seed renders
    other clips with them); a clip that drew a BVH motion is counted as one."""
    empty = tmp_path / "no_mocap"
    empty.mkdir()
    spec = tiny_spec(n_clips=2, motions={"bvh_dir": str(empty)})
    with pytest.warns(UserWarning, match="no BVH files found"):
        spec.generate(tmp_path / "a", seed=1, progress=False)
    sm = json.loads((tmp_path / "a" / "manifest.json").read_text())["subject_motions"]
    assert sm == {"bvh_dir": str(empty.resolve()), "bvh_files": [], "bvh_clips": 0, "procedural_clips": 2}
    from types import SimpleNamespace

    from mimicam.datasets.synthetic.generate import subject_motions
    listed = SimpleNamespace(motions={"bvh_files": ["/x/cmu_1.bvh"]}, bvh_files=lambda: ["/x/cmu_1.bvh"])
    got = subject_motions(listed, ["bvh:cmu_1/straight", "walk", None])
    assert got == {"bvh_dir": None, "bvh_files": ["cmu_1.bvh"], "bvh_clips": 1, "procedural_clips": 2}
