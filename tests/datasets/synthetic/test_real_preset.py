"""The wider preset configs/dataset/synthetic_real.yaml (issue #16): per-clip ranges drawn reproducibly
from the config, each style's geometry still passing the shared style tests at the new distances,
heights and speeds, and the subject at least 3 % of the frame height."""

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from mimicam.datasets.geometry import STYLE_NAMES, intrinsics, look_at
from mimicam.datasets.synthetic.errors import SynthConfigError
from mimicam.datasets.synthetic.generate import build_scene, render_clip, screen_heights
from mimicam.datasets.synthetic.motion import procedural_motion
from mimicam.datasets.synthetic.render import h264_roundtrip, random_look, render_frame
from mimicam.datasets.synthetic.style_tests import style_passes, subject_frame_path
from mimicam.datasets.synthetic.styles import subject_ref
from mimicam.datasets.synthetic.world import make_world

CONFIGS = str(Path(__file__).resolve().parents[3] / "configs")


def _spec(*overrides):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose("synth", overrides=["dataset=synthetic_real", *overrides])
    return instantiate(cfg.dataset, _convert_="all"), cfg.dataset


def _style_spec(style, n, seconds, **kw):
    size = kw.pop("size", (640, 480))
    return _spec(f"dataset.styles=[{style}]", "dataset.mixed_fraction=0", f"size.n_clips={n}",
                 f"size.clip_seconds={seconds}", f"size.width={size[0]}", f"size.height={size[1]}",
                 "dataset.world.texture_size=512", "dataset.world.n_objects=14")[0]


def test_preset_inherits_the_default_and_draws_its_ranges_per_clip():
    spec, cfg = _spec("size.n_clips=12")
    assert cfg.fps == 12 and cfg.effects.shake_deg == 0.15           # from synthetic.yaml via `defaults`
    fr, pp, comp = cfg.framing, cfg.people, cfg.effects.compression
    seen = {"grounds": set(), "codecs": set(), "people": set()}
    for clip in spec.plan(0):
        a = build_scene(spec, clip, with_world=False)
        b = build_scene(spec, clip, with_world=False)
        assert a.variation == b.variation                             # seeded per clip
        np.testing.assert_array_equal(a.trajectory.positions, b.trajectory.positions)
        v = a.variation
        assert cfg.hfov_deg[0] <= v["hfov_deg"] <= cfg.hfov_deg[1]
        assert fr.screen_height[0] <= v["screen_height_target"] <= fr.screen_height[1]
        assert v["framing"]["distance"] >= 1.0 and a.trajectory.positions[:, 2].max() <= fr.max_altitude + 1e-6
        assert pp.count[0] <= v["n_people"] <= pp.count[1]
        seen["codecs"].add(v["compression"]["codec"])
        seen["people"].add(v["n_people"])
        q = v["compression"].get("quality", comp.jpeg_quality[0])
        assert comp.jpeg_quality[0] <= q <= comp.jpeg_quality[1]
        assert np.allclose(a.K[0, 0], 0.5 * spec.width / np.tan(np.deg2rad(v["hfov_deg"]) / 2))
        assert a.variation["exposure_gain"][0] > 0
    assert len(seen["codecs"]) >= 2 and len(seen["people"]) >= 2


def test_default_preset_draws_nothing_new():
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose("synth", overrides=["size.n_clips=2"])
    spec = instantiate(cfg.dataset, _convert_="all")
    sc = build_scene(spec, spec.plan(0)[0], with_world=False)
    assert sc.variation["hfov_deg"] == 70.0 and sc.variation["n_people"] == 0
    assert sc.variation["framing"] == {"distance": 1.0, "altitude": 1.0} and sc.variation["compression"] == {"codec": "none"}
    assert np.all(sc.effects["gains"] == 1.0)


@pytest.mark.parametrize("style", STYLE_NAMES)
def test_each_style_passes_its_test_at_the_new_ranges(style):
    """Geometry only (no pixels), 12 s clips of one style: >= 85 % pass `style_passes` (the default preset
    passes 90-100 %; its follow clips fail only where a BVH subject barely walks, at both ranges), farther
    and higher than before, the subject >= 3 % of the frame height in 9 frames of 10."""
    spec = _style_spec(style, 20, 12.0)
    ok, far, small = [], [], []
    for clip in spec.plan(0):
        sc = build_scene(spec, clip, with_world=False)
        ref = subject_ref(sc.motion)
        path = subject_frame_path(sc.times, sc.trajectory.positions, sc.trajectory.R_c2w, ref)
        ok.append(style_passes(style, path)[0])
        far.append(float(np.median(np.linalg.norm(sc.trajectory.positions - ref.centre, axis=1))))
        h = screen_heights(sc.motion.keypoints3d, sc.trajectory, sc.K, sc.size)
        small.append(np.quantile(h, 0.1) < 0.03 if len(h) else True)
    assert np.mean(ok) >= 0.85, (style, ok)
    assert max(far) > 20.0, far                                       # the old ranges stay within ~12 m
    assert not any(small), small


@pytest.mark.parametrize("style", STYLE_NAMES)
def test_rendered_clips_of_each_style_show_the_subject(style):
    """Two tiny rendered clips per style: the drawn silhouette is >= 3 % of the frame height in most
    frames where it is seen (occluders and other people may cut it), and the style test passes."""
    spec = _style_spec(style, 2, 6.0, size=(256, 192))
    for clip in spec.plan(1):
        out = render_clip(spec, clip)
        gt, meta = out["gt"], out["meta"]
        h = gt["bbox_xywh"][:, 3] / spec.height
        seen = h > 0
        assert seen.mean() > 0.3, (style, meta["variation"])
        assert np.median(h[seen]) >= 0.03, (style, meta["variation"], np.median(h[seen]))
        assert np.mean(h[seen] >= 0.03) >= 0.7, (style, meta["variation"])
        sc = build_scene(spec, clip, with_world=False)
        path = subject_frame_path(sc.times, gt["t_c2w"], gt["R_c2w"], subject_ref(sc.motion))
        assert style_passes(style, path)[0], (style, style_passes(style, path)[1])
        assert out["frames"].shape == (len(gt["timestamps"]), 192, 256, 3) and out["frames"].std() > 5


def test_water_clips_are_towed_riders_among_boats():
    spec, _ = _spec("size.n_clips=3", "size.clip_seconds=4.0", "dataset.world.texture_size=512")
    spec.world["materials"] = ["water"]
    for clip in spec.plan(0):
        sc = build_scene(spec, clip)
        assert sc.motion.kind.startswith("ride/") and sc.world.material == "water" and not sc.others
        assert {o.kind for o in sc.world.objects} <= {"box", "pole"}
        speed = np.linalg.norm(np.diff(sc.motion.root[:, :2], axis=0), axis=1) * spec.fps
        assert 3.5 <= np.median(speed) <= 15.5


def test_nearer_people_hide_the_subject_and_compression_round_trips():
    w = make_world(np.random.default_rng(0), n_objects=0, texture_size=256)
    t = np.arange(2) / 12
    m = procedural_motion(np.random.default_rng(1), t, 1.75, "stand_turn", path="straight")
    c = m.centre()[0]
    eye = c + np.array([8.0, 0.0, 0.0])
    K, R = intrinsics(320, 240, 70), look_at(eye, c)
    _, alone = render_frame(w, m.body[0], K, R, eye, random_look(np.random.default_rng(2), 1.75), (320, 240))
    other = m.body[0].copy()
    other[:, 0] += 4.0                                                  # between the camera and the subject
    looks = [random_look(np.random.default_rng(k), 1.75) for k in (2, 3)]
    img, hidden = render_frame(w, np.stack([m.body[0], other]), K, R, eye, looks, (320, 240))
    assert alone.visible.all() and not hidden.visible.any() and hidden.in_frame.all()
    assert hidden.silhouette_pixels < 0.2 * alone.silhouette_pixels
    behind = m.body[0].copy()
    behind[:, 0] -= 4.0
    _, still = render_frame(w, np.stack([m.body[0], behind]), K, R, eye, looks, (320, 240))
    assert still.visible.all() and still.silhouette_pixels == alone.silhouette_pixels
    frames = np.repeat(img[None], 4, 0)
    out = h264_roundtrip(frames, 30, 12.0)
    assert out.shape == frames.shape and 0 < np.abs(out.astype(int) - frames).mean() < 20
    np.testing.assert_array_equal(out, h264_roundtrip(frames, 30, 12.0))   # deterministic


def test_bad_ranges_are_reported(tiny_spec):
    with pytest.raises(SynthConfigError, match="unknown codec 'av1'"):
        tiny_spec(effects={"compression": {"codecs": ["av1"]}})
    with pytest.raises(SynthConfigError, match="needs a speed range: dataset.motions.speeds.ride"):
        tiny_spec(motions={"procedural": ["walk", "ride"]})
    with pytest.raises(SynthConfigError, match="framing needs screen_height"):
        tiny_spec(framing={"max_distance": 30.0})
    with pytest.raises(SynthConfigError, match="unknown dataset.framing keys"):
        tiny_spec(framing={"screen_height": [0.05, 0.2], "distance": 9})
    with pytest.raises(SynthConfigError, match=r"hfov_deg=\[95, 50\]"):
        tiny_spec(hfov_deg=[95, 50])
    with pytest.raises(SynthConfigError, match="unknown ground material 'snow'"):
        tiny_spec(world={"materials": {"snow": 1.0}})
    with pytest.raises(SynthConfigError, match="must be >= 0 with a positive sum"):
        tiny_spec(world={"materials": {"water": 0.0}})
