"""Clip discovery and the ingest stage on hand-made frames and videos with known answers, and on
rendered synthetic clips."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from mimicam.datasets.geometry import intrinsics
from mimicam.datasets.pipeline import ClipRef, ClipRejected, load_npz
from mimicam.datasets.sources import (
    IngestStage,
    discover_clips,
    fit_frame,
    fit_intrinsics,
    pixel_affine,
    read_ingest_frame,
)


def _counter_frames(n, w=160, h=120):
    """Frames whose index i is encoded by a white block at columns [4 i, 4 i + 4)."""
    frames = []
    for i in range(n):
        f = np.full((h, w, 3), 40, np.uint8)
        f[40:80, 4 * i:4 * i + 4] = 255
        frames.append(f)
    return frames


def _frame_code(img):
    """Index encoded by _counter_frames."""
    return round((np.argmax(img[40:80].mean(axis=(0, 2))) - 1.5) / 4)


def _write_frames(folder: Path, frames, ext=".png", gray=False):
    folder.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        img = cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if gray else cv2.cvtColor(f, cv2.COLOR_RGB2BGR)
        cv2.imwrite(str(folder / f"{i + 1:06d}{ext}"), img)


def test_discover_mixed_folder(tmp_path, write_video):
    write_video(tmp_path / "a b.MP4", _counter_frames(3), 12)
    write_video(tmp_path / "a_b.avi", _counter_frames(3), 12)
    _write_frames(tmp_path / "shot1", _counter_frames(2))
    _write_frames(tmp_path / "uav" / "frames", _counter_frames(2), ".jpg")
    (tmp_path / "uav" / "fps.txt").write_text("10\n")
    (tmp_path / "notes.txt").write_text("not a clip")
    (tmp_path / "empty").mkdir()
    refs = {r.clip_id: r for r in discover_clips(tmp_path)}
    assert set(refs) == {"a_b", "a_b_2", "shot1", "uav"}
    assert refs["a_b"].kind == "video" and refs["shot1"].kind == "frames"
    assert refs["uav"].path.endswith("frames") and refs["uav"].meta["source_fps"] == 10.0
    # a single frames folder and a single video work too
    assert [r.clip_id for r in discover_clips(tmp_path / "uav")] == ["uav"]
    assert [r.kind for r in discover_clips(tmp_path / "a_b.avi")] == ["video"]


def test_discover_synthetic(person_clips):
    root = Path(person_clips[0].path).parents[1]  # the rendered dataset: manifest.json, clips/
    refs = discover_clips(root)
    assert [r.clip_id for r in refs] == ["clip_0000", "clip_0001"]
    assert all(r.kind == "synthetic" and Path(r.gt_path).is_file() for r in refs)
    assert all(Path(r.path) == root / "clips" / r.clip_id for r in refs)
    assert refs[0].meta["segments"][0]["style"] == "follow" and refs[0].meta["n_frames"] == 48


def test_resample_12_to_4_fps_video(tmp_path, write_video):
    write_video(tmp_path / "c.mp4", _counter_frames(36), 12)
    clip = discover_clips(tmp_path / "c.mp4")[0]
    out = IngestStage(fps=4, width=160, height=120).run(clip, tmp_path / "b")
    assert out["frames"] == 12
    z = load_npz(tmp_path / "b/stages/ingest/c.npz")
    np.testing.assert_array_equal(z["source_index"], np.arange(0, 36, 3))
    np.testing.assert_allclose(z["timestamps"], np.arange(12) * 0.25, atol=1e-6)
    np.testing.assert_array_equal(z["gt_index"], -1)
    np.testing.assert_array_equal(z["image_size"], [160, 120])
    # the written frame k is the source frame 3k
    codes = [_frame_code(read_ingest_frame(tmp_path / f"b/stages/ingest/c/{k:06d}.jpg")) for k in range(12)]
    assert codes == list(range(0, 36, 3))


def test_resample_frames_folder_10_fps(tmp_path):
    _write_frames(tmp_path / "f", _counter_frames(21))
    clip = discover_clips(tmp_path / "f")[0]
    IngestStage(fps=4, width=160, height=120, frames_fps=10, min_frames=2).run(clip, tmp_path / "b")
    z = load_npz(tmp_path / "b/stages/ingest/f.npz")
    # targets 0, .25, .5, .75, 1, ...: nearest source time, ties (.25 between .2 and .3) → earlier
    np.testing.assert_array_equal(z["source_index"], [0, 2, 5, 7, 10, 12, 15, 17, 20])
    np.testing.assert_allclose(z["timestamps"], z["source_index"] / 10.0)
    # fps.txt overrides the configured rate
    (tmp_path / "f" / "fps.txt").write_text("4")
    clip = discover_clips(tmp_path / "f")[0]
    IngestStage(fps=4, width=160, height=120, frames_fps=10, min_frames=2).run(clip, tmp_path / "b2")
    np.testing.assert_array_equal(load_npz(tmp_path / "b2/stages/ingest/f.npz")["source_index"], np.arange(21))


def test_fit_cover_and_letterbox_adjust_K():
    K = intrinsics(640, 360, 70.0)
    X = np.array([[0.3, -0.2, 4.0], [-1.0, 0.5, 6.0]])  # camera-frame points

    def proj(K, X):
        p = X @ K.T
        return p[:, :2] / p[:, 2:]

    for fit, expect in (("cover", [[4 / 3, 0, -106.0], [0, 4 / 3, 0]]), ("letterbox", [[1, 0, 0], [0, 1, 60]])):
        A = pixel_affine(640, 360, 640, 480, fit)
        np.testing.assert_allclose(A, expect, atol=2e-3)
        K2 = fit_intrinsics(K, A)
        np.testing.assert_allclose(proj(K2, X), proj(K, X) @ A[:, :2].T + A[:, 2], atol=1e-9)
        assert abs(K2[0, 0] - K2[1, 1]) / K2[0, 0] < 3e-3  # square pixels kept
    # the pixel map is the image map: a dot at source (400, 100) lands at A @ (400, 100, 1)
    img = np.zeros((360, 640, 3), np.uint8)
    cv2.circle(img, (400, 100), 4, (255, 255, 255), -1)
    for fit in ("cover", "letterbox"):
        out = fit_frame(img, 640, 480, fit)
        assert out.shape == (480, 640, 3)
        ys, xs = np.nonzero(out[..., 0] > 128)
        A = pixel_affine(640, 360, 640, 480, fit)
        u, v = A @ np.array([400.5, 100.5, 1.0])
        assert abs(xs.mean() + 0.5 - u) < 1.0 and abs(ys.mean() + 0.5 - v) < 1.0


def test_synthetic_ingest_rescales_gt_K(tmp_path, person_clips):
    clip = person_clips[0]  # 48 frames at 12 fps, 320x240
    IngestStage(fps=4, width=640, height=480).run(clip, tmp_path / "b")
    z = load_npz(tmp_path / f"b/stages/ingest/{clip.clip_id}.npz")
    gt = load_npz(Path(clip.gt_path))
    np.testing.assert_array_equal(z["gt_index"], np.arange(0, 48, 3))
    np.testing.assert_allclose(z["timestamps"], gt["timestamps"][z["gt_index"]], atol=1e-3)
    np.testing.assert_allclose(z["K"][:2], 2 * gt["K"][:2])  # 320x240 → 640x480, same aspect
    assert len(list((tmp_path / f"b/stages/ingest/{clip.clip_id}").glob("*.jpg"))) == 16


def test_grayscale_frames_work(tmp_path, textured_canvas):
    _write_frames(tmp_path / "g", [textured_canvas(120, 160, s) for s in range(10)], ".png", gray=True)
    clip = discover_clips(tmp_path / "g")[0]
    assert IngestStage(fps=10, width=160, height=120, frames_fps=10).run(clip, tmp_path / "b")["frames"] == 10
    img = read_ingest_frame(tmp_path / "b/stages/ingest/g/000003.jpg")
    assert img.shape == (120, 160, 3)
    assert np.abs(img[..., 0].astype(int) - img[..., 2]).mean() < 2  # grey stays grey, as RGB


def test_4k_frames_resized(tmp_path):
    big = np.zeros((2160, 3840, 3), np.uint8)
    big[:, :, 0] = np.linspace(0, 255, 3840, dtype=np.uint8)[None]
    cv2.circle(big, (1920, 1080), 200, (255, 255, 255), -1)
    _write_frames(tmp_path / "k", [big] * 2, ".jpg")
    clip = discover_clips(tmp_path / "k")[0]
    IngestStage(fps=10, width=640, height=480, frames_fps=10, min_frames=2).run(clip, tmp_path / "b")
    z = load_npz(tmp_path / "b/stages/ingest/k.npz")
    np.testing.assert_array_equal(z["source_size"], [3840, 2160])
    small = read_ingest_frame(tmp_path / "b/stages/ingest/k/000000.jpg")
    assert small.shape == (480, 640, 3)
    ys, xs = np.nonzero(small[..., 2] > 128)  # the disc, radius 200 * 480/2160 ≈ 44 px, stays centred
    assert abs(xs.mean() - 320) < 1.5 and abs(ys.mean() - 240) < 1.5 and abs(np.ptp(xs) / 2 - 44.4) < 2
    # 16:9 covering 4:3: scale 480/2160, so fx = 1920/tan(35°) * 480/2160
    np.testing.assert_allclose(z["K"][0, 0], 1920 / np.tan(np.deg2rad(35)) * 480 / 2160, rtol=1e-3)
    np.testing.assert_allclose(z["K"][:2, 2], [320, 240], atol=0.5)


@pytest.mark.parametrize("case", ["truncated", "zero_frames", "not_video", "short"])
def test_bad_videos_rejected_naming_the_file(tmp_path, case, textured_canvas, write_video):
    path = tmp_path / f"{case}.mp4"
    if case == "truncated":
        write_video(tmp_path / "full.mp4", [textured_canvas(120, 160, i) for i in range(24)], 12)
        data = (tmp_path / "full.mp4").read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif case == "zero_frames":
        path.write_bytes(b"")
    elif case == "not_video":
        path.write_text("this is a text file, not a video\n" * 50)
    else:
        write_video(path, _counter_frames(12), 12)  # 1 s at 12 fps → 4 frames at 4 fps < 8
    clip = ClipRef(case, str(path), "video")
    with pytest.raises(ClipRejected) as e:
        IngestStage(fps=4, width=160, height=120, min_frames=8).run(clip, tmp_path / "b")
    assert str(path) in e.value.reason and e.value.stage == "ingest"
    if case == "short":
        assert "min_frames" in e.value.reason
    # nothing half-written is left behind
    assert not (tmp_path / f"b/stages/ingest/{case}.npz").exists()
    assert not (tmp_path / f"b/stages/ingest/{case}").exists()


def test_corrupt_frame_file_rejected(tmp_path):
    _write_frames(tmp_path / "c", _counter_frames(9))
    (tmp_path / "c" / "000004.png").write_bytes(b"garbage")
    with pytest.raises(ClipRejected, match="000004.png"):
        IngestStage(fps=10, width=160, height=120).run(discover_clips(tmp_path / "c")[0], tmp_path / "b")


def test_ingest_config_composes_and_debug_shrinks():
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    cfg_dir = str(Path(__file__).resolve().parents[2] / "configs")
    with initialize_config_dir(config_dir=cfg_dir, version_base="1.3"):
        for overrides, size in (([], (640, 480)), (["debug=default"], (320, 240))):
            cfg = compose("build", overrides=["+dataset/stages@stage=ingest"] + overrides)
            st = instantiate(cfg.stage)
            assert isinstance(st, IngestStage) and (st.width, st.height) == size and st.fps == 4


def test_rerun_after_interrupted_ingest(tmp_path, write_video):
    """A stale temp folder and a frames folder without its npz (killed before the npz) are redone."""
    write_video(tmp_path / "v.mp4", _counter_frames(36), 12)
    clip = discover_clips(tmp_path / "v.mp4")[0]
    st = IngestStage(fps=4, width=160, height=120)
    d = tmp_path / "b/stages/ingest"
    (d / ".v.tmp").mkdir(parents=True)
    (d / ".v.tmp" / "000000.jpg").write_bytes(b"partial")
    (d / "v").mkdir()
    (d / "v" / "000099.jpg").write_bytes(b"stale")
    assert not st.done(tmp_path / "b", "v")
    st.run(clip, tmp_path / "b")
    assert st.done(tmp_path / "b", "v") and not (d / ".v.tmp").exists()
    assert sorted(p.name for p in (d / "v").iterdir()) == [f"{k:06d}.jpg" for k in range(12)]
