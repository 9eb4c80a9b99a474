"""Radial lens distortion (issue #14): the lens model's round trips, the renderer's distorted frames and
GT, and the ingest lens option (k1 estimated by pycolmap on a rendered clip, frames and GT pixels
undistorted back to the pinhole ones). The done-when ratio of the labels' error is the slow test."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from mimicam.datasets.geometry import intrinsics, look_at, rotation_exp
from mimicam.datasets.lens import (
    distort_image,
    distort_pixels,
    fold_radius,
    map_boxes,
    pinhole_canvas,
    undistort_image,
    undistort_pixels,
)
from mimicam.datasets.pipeline import load_npz
from mimicam.datasets.sources import (
    LENS_DEFAULTS,
    IngestStage,
    discover_clips,
    lens_options,
    source_to_ingest_pixels,
)
from mimicam.datasets.synthetic.errors import SynthConfigError
from mimicam.datasets.synthetic.generate import SyntheticDataset

SIZE = (320, 240)
K = intrinsics(*SIZE, 70.0)
K1 = -0.2


def test_pixels_round_trip_and_fold():
    rng = np.random.default_rng(0)
    uv = np.c_[rng.uniform(-40, 360, 2000), rng.uniform(-40, 280, 2000)]
    for k1 in (K1, -0.05, 0.1):
        d, ok = distort_pixels(uv, K, k1)
        np.testing.assert_allclose(undistort_pixels(d[ok], K, k1), uv[ok], atol=1e-6)
    # the barrel model folds back at |x| = 1/sqrt(0.6): a point beyond it is outside the lens's image
    x = np.array([[K[0, 2] + 1.05 * fold_radius(K1) * K[0, 0], K[1, 2]]])
    assert not distort_pixels(x, K, K1)[1][0]
    assert distort_pixels(x, K, 0.1)[1][0]


def test_image_round_trip_restores_the_pinhole_image():
    Kc, size_c, off = pinhole_canvas(K, SIZE, K1)
    assert size_c[0] > SIZE[0] and size_c[1] > SIZE[1]  # barrel: the lens sees more than the pinhole
    u, v = np.meshgrid(np.arange(size_c[0]) + 0.5 - off[0], np.arange(size_c[1]) + 0.5 - off[1])
    pattern = lambda u, v: 128 + 60 * np.sin(u / 9.0) * np.cos(v / 7.0)  # noqa: E731
    canvas = pattern(u, v).astype(np.float32)
    distorted = distort_image(canvas, K, SIZE, K1)
    # a distorted pixel shows the pinhole ray it undistorts to
    p = np.array([[20.5, 30.5], [300.5, 200.5]])
    q = undistort_pixels(p, K, K1)
    np.testing.assert_allclose(distorted[(p[:, 1] - 0.5).astype(int), (p[:, 0] - 0.5).astype(int)],
                               pattern(q[:, 0], q[:, 1]), atol=1.5)
    back = undistort_image(distorted, K, K1)
    u0, v0 = np.meshgrid(np.arange(SIZE[0]) + 0.5, np.arange(SIZE[1]) + 0.5)
    assert np.abs(back - pattern(u0, v0))[4:-4, 4:-4].max() < 3.0


def test_map_boxes_bounds_the_mapped_outline():
    box = np.array([[250.0, 150.0, 40.0, 60.0], [0, 0, 0, 0]])
    out = map_boxes(box, lambda p: distort_pixels(p, K, K1)[0], SIZE)
    u, v = np.meshgrid(np.linspace(250, 290, 200), np.linspace(150, 210, 200))  # the whole box, densely
    d = distort_pixels(np.c_[u.ravel(), v.ravel()], K, K1)[0]
    np.testing.assert_allclose(out[0, :2], d.min(0), atol=0.2)
    np.testing.assert_allclose(out[0, :2] + out[0, 2:], d.max(0), atol=0.2)
    assert (out[1] == 0).all()


def test_lens_options_are_checked():
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(Path(__file__).resolve().parents[2] / "configs" / "dataset" / "stages" / "ingest.yaml")
    assert OmegaConf.to_container(cfg.lens) == lens_options(None) == LENS_DEFAULTS  # the config is the default
    with pytest.raises(ValueError, match="ingest.yaml.*unknown model"):
        lens_options({"model": "fisheye"})
    with pytest.raises(ValueError, match="pinhole takes no k1"):
        lens_options({"model": "pinhole", "k1": -0.1})
    with pytest.raises(ValueError, match="unknown keys"):
        lens_options({"k2": 0.1})
    with pytest.raises(SynthConfigError, match="dataset.lens"):
        SyntheticDataset(n_clips=1, lens={"k1": 2.0})


def test_distorted_render_keeps_its_ground_truth(tmp_path):
    """A frame through the lens: the GT keypoints are the distorted pinhole ones and the pixels there
    show what the pinhole render shows at the pinhole keypoints."""
    from mimicam.datasets.synthetic.lens import render_frame_lens
    from mimicam.datasets.synthetic.motion import procedural_motion
    from mimicam.datasets.synthetic.world import make_world

    rng = np.random.default_rng(3)
    m = procedural_motion(rng, np.array([0.0]), 1.8, "stand_turn")
    world = make_world(np.random.default_rng(1), keep_out=[(m.root[:, :2], 1.0)], n_objects=0, texture_size=512)
    eye = m.root[0] + np.array([4.0, 2.0, 1.5])
    R = look_at(eye, m.root[0]) @ rotation_exp(np.array([0.0, 0.45, 0.0]))  # the subject near the left edge
    img0, g0 = render_frame_lens(world, m.body[0], K, R, eye, None, SIZE, 0.0)
    img1, g1 = render_frame_lens(world, m.body[0], K, R, eye, None, SIZE, K1)
    expect, _ = distort_pixels(g0.keypoints2d, K, K1)
    np.testing.assert_allclose(g1.keypoints2d, expect, atol=1e-9)
    assert g1.visible.all() and np.abs(g1.keypoints2d - g0.keypoints2d).max() > 5.0  # the lens moved them
    c0 = g0.bbox_xywh[:2] + g0.bbox_xywh[2:] / 2
    c1 = g1.bbox_xywh[:2] + g1.bbox_xywh[2:] / 2
    np.testing.assert_allclose(c1, distort_pixels(c0, K, K1)[0], atol=2.0)
    back = undistort_image(img1, K, K1).astype(float)
    x0, y0, w, h = g0.bbox_xywh.astype(int)
    assert np.abs(back[y0:y0 + h, x0:x0 + w] - img0[y0:y0 + h, x0:x0 + w]).mean() < 12.0


@pytest.fixture(scope="module")
def lens_clips(tmp_path_factory):
    """One follow clip, rendered with a pinhole and through the lens K1 (the same scene)."""
    root = tmp_path_factory.mktemp("lens")
    (root / "no-bvh").mkdir()
    out = {}
    for k1 in (0.0, K1):
        spec = SyntheticDataset(n_clips=1, clip_seconds=8.0, fps=12.0, width=SIZE[0], height=SIZE[1],
                                styles=["follow"], mixed_fraction=0.0, lens={"k1": k1},
                                motions={"bvh_dir": str(root / "no-bvh"), "bvh_fraction": 0.0},
                                world={"texture_size": 1024, "n_objects": 14})
        spec.generate(root / f"k1_{k1:g}", seed=2, progress=False)
        out[k1] = discover_clips(root / f"k1_{k1:g}")[0]
    return out


def test_ingest_estimates_k1_and_undistorts_frames_and_gt(lens_clips, tmp_path):
    from mimicam.datasets.perception import PerceptionStage

    pin, dist = lens_clips[0.0], lens_clips[K1]
    assert float(np.load(Path(dist.gt_path))["lens_k1"]) == K1
    kw = {"fps": 4, "width": SIZE[0], "height": SIZE[1], "min_frames": 6}
    IngestStage(**kw).run(pin, tmp_path / "pinhole")
    info = IngestStage(**kw, lens={"model": "simple_radial", "num_threads": 1}).run(dist, tmp_path / "est")
    ing = load_npz(tmp_path / "est" / "stages" / "ingest" / f"{dist.clip_id}.npz")
    assert str(ing["lens_model"]) == "simple_radial" and str(ing["lens_status"]).startswith("estimated")
    assert abs(float(ing["lens_k1"]) - K1) < 0.01, info
    IngestStage(**kw, lens={"model": "simple_radial", "k1": K1}).run(dist, tmp_path / "given")
    for name in ("pinhole", "est", "given"):
        PerceptionStage(backend="gt", min_detect_ratio=0.0).run(pin if name == "pinhole" else dist, tmp_path / name)
    per = {n: load_npz(tmp_path / n / "stages" / "perception" / f"{pin.clip_id}.npz") for n in ("pinhole", "est", "given")}
    conf = per["pinhole"]["confidence"] > 0
    # GT pixels through the given lens come back to the pinhole ones; with the estimate, to within ~1 px
    np.testing.assert_allclose(per["given"]["keypoints2d"][conf], per["pinhole"]["keypoints2d"][conf], atol=1e-3)
    assert np.abs(per["est"]["keypoints2d"][conf] - per["pinhole"]["keypoints2d"][conf]).max() < 1.5
    given = load_npz(tmp_path / "given" / "stages" / "ingest" / f"{dist.clip_id}.npz")
    pinhole = load_npz(tmp_path / "pinhole" / "stages" / "ingest" / f"{pin.clip_id}.npz")
    g_dist, g_pin = np.load(dist.gt_path), np.load(pin.gt_path)
    inside = g_dist["in_frame"]
    np.testing.assert_allclose(source_to_ingest_pixels(given, g_dist["keypoints2d"])[inside],
                               source_to_ingest_pixels(pinhole, g_pin["keypoints2d"])[inside], atol=1e-6)
    # and so do the frames (sensor noise, JPEG and resampling apart; blurred to compare the scene)
    IngestStage(**kw).run(dist, tmp_path / "raw")

    def frame(name, clip):
        img = cv2.imread(str(IngestStage(**kw).frames_dir(tmp_path / name, clip.clip_id) / "000004.jpg"))
        return cv2.GaussianBlur(img, (0, 0), 2.0).astype(float)[8:-8, 8:-8]

    ref = frame("pinhole", pin)
    assert np.abs(frame("given", dist) - ref).mean() < 0.3 * np.abs(frame("raw", dist) - ref).mean()


@pytest.mark.slow
def test_lens_option_brings_label_error_back_to_pinhole(tmp_path):
    """Issue #14 done-when: with k1 = -0.2 added to rendered clips, the labels with the lens option are
    within the pinhole clips' ω errors x 1.5 (per style and over all clips).

    Measured 2026-12-16 (15 min on a loaded 2-core machine): median ω error per style pinhole
    follow / fly-by / orbiting 0.0024 / 0.0072 / 0.0019 rad/s, lens option 0.0019 / 0.0052 / 0.0017,
    no option 0.060 / 0.033 / 0.022."""
    from mimicam.datasets.build import build
    from mimicam.datasets.maps import MapsStage
    from mimicam.datasets.perception import PerceptionStage
    from mimicam.datasets.sfm import CameraStage

    styles = ["follow", "orbiting", "fly-by"]
    (tmp_path / "no-bvh").mkdir()
    reps = {}
    for k1, model in ((0.0, "pinhole"), (K1, "simple_radial"), (K1, "pinhole")):
        src = tmp_path / f"k1_{k1:g}"
        SyntheticDataset(n_clips=2 * len(styles), clip_seconds=12.0, fps=12.0, width=SIZE[0], height=SIZE[1],
                         styles=styles, mixed_fraction=0.0, lens={"k1": k1},
                         motions={"bvh_dir": str(tmp_path / "no-bvh"), "bvh_fraction": 0.0},
                         world={"texture_size": 1024, "n_objects": 14}).generate(src, seed=5, progress=False)
        stages = [IngestStage(fps=4, width=SIZE[0], height=SIZE[1], lens={"model": model}),
                  PerceptionStage(backend="gt", min_detect_ratio=0.0), MapsStage(),
                  CameraStage(num_threads=1, seed=0, first_octave=-1)]
        s = build(discover_clips(src), stages, None, tmp_path / f"built_{k1:g}_{model}", {}, workers=1, progress=False)
        reps[(k1, model)] = s["label_accuracy"]
    print(json.dumps({f"{k}": {st: v["omega_err"] for st, v in r["styles"].items()} for k, r in reps.items()}))
    pin, opt, raw = reps[(0.0, "pinhole")], reps[(K1, "simple_radial")], reps[(K1, "pinhole")]
    assert len(opt["clips"]) == len(pin["clips"]) == 2 * len(styles)
    for st in styles:
        assert opt["styles"][st]["omega_err"] <= 1.5 * pin["styles"][st]["omega_err"], (st, opt["styles"], pin["styles"])
    med = {k: np.median([c["omega_err"] for c in r["clips"]]) for k, r in (("pin", pin), ("opt", opt), ("raw", raw))}
    assert med["opt"] <= 1.5 * med["pin"] and med["raw"] > 3 * med["pin"], med
