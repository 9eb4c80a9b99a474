"""Maps stage: flow maps, KLT grid field and keypoint maps against known answers."""

import cv2
import numpy as np
import pytest

from mimicam.datasets.maps import (
    MapsStage,
    dense_flow,
    draw_mask,
    flow_cells,
    foreground_feature,
    grid_motion_field,
    keypoint_maps,
    klt_tracks,
    make_dis,
)
from mimicam.datasets.perception import PerceptionStage
from mimicam.datasets.pipeline import ClipRejected, load_npz
from mimicam.datasets.sources import IngestStage


def _shifted_pair(textured_canvas, dx, dy, w=640, h=480, seed=0):
    canvas = textured_canvas(h + 40, w + 40, seed)
    a = canvas[20:20 + h, 20:20 + w]
    M = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])  # content moves by (+dx, +dy)
    b = cv2.warpAffine(canvas, M, (w + 40, h + 40))[20:20 + h, 20:20 + w]
    return cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), cv2.cvtColor(b, cv2.COLOR_RGB2GRAY)


@pytest.mark.parametrize("preset", ["fast", "medium"])
def test_flow_maps_of_a_translation(preset, textured_canvas):
    dx, dy = 6.0, -4.0
    a, b = _shifted_pair(textured_canvas, dx, dy)
    cells = flow_cells(dense_flow(make_dis(preset), a, b))  # (2, 20, 40)
    assert cells.shape == (2, 20, 40) and cells.dtype == np.float32
    inner = cells[:, 2:-2, 2:-2]  # borders see content entering the frame
    np.testing.assert_allclose(np.median(inner[0]), dx / 16, atol=0.02)
    np.testing.assert_allclose(np.median(inner[1]), dy / 24, atol=0.02)
    assert np.abs(inner[0] - dx / 16).mean() < 0.05


def test_klt_grid_recovers_translation(textured_canvas):
    dx, dy = -5.0, 3.0
    a, b = _shifted_pair(textured_canvas, dx, dy, seed=1)
    p0, p1 = klt_tracks(a, b, max_corners=400)
    assert len(p0) > 200
    field = grid_motion_field(p0, p1, 640, 480)  # (2, 8, 8)
    assert field.shape == (2, 8, 8)
    np.testing.assert_allclose(field[0], dx / 640, atol=0.1 / 640)
    np.testing.assert_allclose(field[1], dy / 480, atol=0.1 / 480)


def test_grid_field_binning_and_empty_cells():
    p0 = np.array([[10.0, 10.0], [12.0, 14.0], [630.0, 470.0]], np.float32)
    p1 = p0 + np.array([[6.4, 0.0], [12.8, 0.0], [0.0, -4.8]], np.float32)
    zero = grid_motion_field(p0, p1, 640, 480, empty="zero")
    np.testing.assert_allclose(zero[:, 0, 0], [0.015, 0.0], atol=1e-7)  # mean of 0.01 and 0.02
    np.testing.assert_allclose(zero[:, 7, 7], [0.0, -0.01], atol=1e-7)
    assert np.count_nonzero(zero.any(axis=0)) == 2
    near = grid_motion_field(p0, p1, 640, 480, empty="nearest")
    np.testing.assert_allclose(near[:, 1, 0], near[:, 0, 0])      # nearest filled cell
    np.testing.assert_allclose(near[:, 6, 7], near[:, 7, 7])
    assert not grid_motion_field(np.zeros((0, 2)), np.zeros((0, 2)), 640, 480).any()


def test_keypoint_maps_peak_at_the_right_cell():
    kp = np.zeros((13, 2), np.float32)
    kp[:] = [(5 + 0.5) * 16, (3 + 0.5) * 24]   # cell (i=5, j=3) centre
    kp[1] = [(39 + 0.5) * 16, (19 + 0.5) * 24]
    kp[2] = [100.0, 100.0]                      # between cells
    draw = np.ones(13, bool)
    draw[12] = False
    m = keypoint_maps(kp, draw, 640, 480)  # (13, 20, 40)
    assert m.shape == (13, 20, 40) and m.dtype == np.float32
    assert np.unravel_index(np.argmax(m[0]), (20, 40)) == (3, 5) and abs(m[0].max() - 1) < 1e-6
    assert np.unravel_index(np.argmax(m[1]), (20, 40)) == (19, 39)
    # σ = 1 cell: one cell away is exp(-1/2)
    np.testing.assert_allclose(m[0, 3, 6], np.exp(-0.5), rtol=1e-5)
    assert np.unravel_index(np.argmax(m[2]), (20, 40)) == (int(100 / 24), int(100 / 16))
    assert not m[12].any()


def test_draw_mask_filled_rule():
    conf = np.array([[0, 1], [1, 0], [0, 0]], np.float32)  # (T=3, 2 keypoints)
    np.testing.assert_array_equal(draw_mask(conf, "draw"), [[False, True], [True, True], [True, True]])
    np.testing.assert_array_equal(draw_mask(conf, "zero"), conf > 0)


def test_foreground_feature():
    fg = foreground_feature(np.array([[100.0, 200.0, 40.0, 80.0]]), np.array([np.pi / 2]), 640, 480)
    np.testing.assert_allclose(fg[0], [120 / 640, 240 / 480, 40 / 640, 80 / 480, 0.0, 1.0], atol=1e-6)


def test_maps_stage_on_rendered_clip(tmp_path, nadir_clip):
    # the renderer's camera looks straight down at flat ground and flies at constant velocity: the
    # ground moves (-3, -1.5) px per source frame at 12 fps, 320x240; sampled every 3rd frame and
    # scaled 2x → the content moves (-18, -9) px per sampled interval at 640x480
    assert nadir_clip.shift_px == (-3.0, -1.5) and nadir_clip.size == (320, 240) and nadir_clip.fps == 12
    clip = nadir_clip.clip
    b = tmp_path / "b"
    IngestStage(fps=4, width=640, height=480).run(clip, b)
    PerceptionStage(backend="gt").run(clip, b)
    out = MapsStage().run(clip, b)
    z = load_npz(b / f"stages/maps/{clip.clip_id}.npz")
    per = load_npz(b / f"stages/perception/{clip.clip_id}.npz")
    T = out["frames"]
    assert T == 12
    shapes = {k: v.shape for k, v in z.items()}
    assert shapes["flow"] == (T, 2, 20, 40) and shapes["bg_motion"] == (T, 2, 8, 8)
    assert shapes["keypoint_maps"] == (T, 13, 20, 40) and shapes["image_small"] == (T, 160, 320, 3)
    assert shapes["fg"] == (T, 6) and z["image_small"].dtype == np.uint8
    assert not z["flow"][0].any() and not z["bg_motion"][0].any()
    np.testing.assert_allclose(np.median(z["flow"][1:, 0]), -18 / 16, atol=0.05)
    np.testing.assert_allclose(np.median(z["flow"][1:, 1]), -9 / 24, atol=0.05)
    np.testing.assert_allclose(np.median(z["bg_motion"][1:, 0]), -18 / 640, atol=0.002)
    np.testing.assert_allclose(np.median(z["bg_motion"][1:, 1]), -9 / 480, atol=0.002)
    # keypoint maps peak at the perceived keypoint's cell; fg matches the box and orientation
    t, j = 5, 2
    u, v = per["keypoints2d"][t, j]
    assert np.unravel_index(np.argmax(z["keypoint_maps"][t, j]), (20, 40)) == (int(v / 24), int(u / 16))
    box = per["bbox_xywh"]
    np.testing.assert_allclose(z["fg"][:, :4], np.concatenate([box[:, :2] + box[:, 2:] / 2, box[:, 2:]], 1)
                               / [640, 480, 640, 480], atol=1e-6)
    np.testing.assert_allclose(z["fg"][:, 4], np.cos(per["orientation"]), atol=1e-6)
    np.testing.assert_allclose(z["fg"][:, 5], np.sin(per["orientation"]), atol=1e-6)
    # rerunning a stage needs its inputs
    with pytest.raises(ClipRejected, match="cache .* missing"):
        MapsStage().run(clip, tmp_path / "empty")


def test_maps_config_instantiates():
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    cfg_dir = str(Path(__file__).resolve().parents[2] / "configs")
    with initialize_config_dir(config_dir=cfg_dir, version_base="1.3"):
        st = instantiate(compose("build", overrides=["+dataset/stages@m=maps"]).m)
    assert isinstance(st, MapsStage) and st.dis_preset == "fast" and st.grid == 8 and st.empty == "nearest"
