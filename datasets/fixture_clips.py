"""Tiny hand-made clips with known answers, for the builder's tests and benchmarks.

`make_synthetic_dataset` writes a folder in the synthetic clip format of docs/interface.md §2: a
textured background panned by a known number of pixels per frame, a stick figure walking across
(drawn from its ground-truth keypoints), and gt.npz / meta.json / manifest.json. It is not the
renderer (`mimicam.datasets.synthetic`): the GT camera is static while the background pans, which is
enough to check the stages' bookkeeping (indices, pixel maps, flow, tracks).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from mimicam.datasets.geometry import STYLE_IDS, intrinsics, look_at, project, upper_body_orientation

# keypoints in body coordinates (forward, left, up), metres, for a 1.75 m person (docs §1 order)
_BODY = np.array([
    [0.0, 0.0, 1.75], [0.10, 0.0, 1.62], [0.0, 0.0, 0.95],
    [0.0, 0.20, 1.45], [0.0, -0.20, 1.45], [0.0, 0.25, 1.15], [0.0, -0.25, 1.15],
    [0.05, 0.25, 0.90], [0.05, -0.25, 0.90], [0.05, 0.10, 0.50], [0.05, -0.10, 0.50],
    [0.0, 0.10, 0.05], [0.0, -0.10, 0.05],
])
_BONES = [(0, 1), (3, 4), (3, 5), (5, 7), (4, 6), (6, 8), (3, 2), (4, 2), (2, 9), (2, 10), (9, 11), (10, 12)]


def textured_canvas(height: int, width: int, seed: int = 0) -> np.ndarray:
    """Strongly textured RGB image (height, width, 3) uint8: multi-scale blurred noise + blobs."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.float32)
    for k, amp in ((3, 90.0), (9, 70.0), (25, 50.0)):
        n = rng.normal(0, 1, (height, width, 3)).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), k / 3.0)
        img += amp * n / (n.std() + 1e-6)
    img = img + 128
    for _ in range(width * height // 4000):
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        cv2.circle(img, (int(rng.integers(0, width)), int(rng.integers(0, height))), int(rng.integers(3, 12)), c, -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_video(path: Path, frames_rgb: list[np.ndarray] | np.ndarray, fps: float) -> Path:
    """Write RGB frames (N, H, W, 3) as an mp4v video with OpenCV."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames_rgb[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    if not vw.isOpened():
        raise OSError(f"cannot open a video writer for {path}")
    for f in frames_rgb:
        vw.write(cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2BGR))
    vw.release()
    return path


def skeleton_world(root_xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """World keypoints (T, 13, 3) of the body template at root (T, 2) with heading (T,) rad from +x."""
    c, s = np.cos(heading), np.sin(heading)
    fwd = np.stack([c, s, np.zeros_like(c)], -1)    # (T, 3)
    left = np.stack([-s, c, np.zeros_like(c)], -1)  # (T, 3)
    up = np.array([0.0, 0.0, 1.0])
    kp = _BODY[None, :, 0:1] * fwd[:, None] + _BODY[None, :, 1:2] * left[:, None] + _BODY[None, :, 2:3] * up
    return kp + np.concatenate([root_xy, np.zeros((len(root_xy), 1))], -1)[:, None]


def make_synthetic_clip(clip_dir: Path, n_frames: int = 36, fps: float = 12.0, width: int = 320,
                        height: int = 240, pan_px: tuple[float, float] = (2.0, 1.0), seed: int = 0,
                        person: bool = True, style: str = "follow") -> dict[str, np.ndarray]:
    """One synthetic clip (video.mp4, gt.npz, meta.json) in `clip_dir`; returns the gt arrays.

    The background moves on screen by -pan_px per frame (a camera panning right/down by pan_px)."""
    clip_dir = Path(clip_dir)
    clip_dir.mkdir(parents=True, exist_ok=True)
    T = n_frames
    K = intrinsics(width, height, 60.0)
    eye = np.array([0.0, -6.0, 1.0])
    R = look_at(eye, np.array([0.0, 0.0, 1.0]))
    R_c2w, t_c2w = np.repeat(R[None], T, 0), np.repeat(eye[None], T, 0)
    x = np.linspace(-1.2, 1.2, T)
    root = np.stack([x, np.zeros(T)], -1)
    heading = np.linspace(0.0, -np.pi / 2, T)  # turns from facing +x (screen right) to facing the camera
    kp3 = skeleton_world(root, heading)
    kp2, _ = project(kp3, K, R, eye)  # (T, 13, 2)
    in_frame = (kp2[..., 0] >= 0) & (kp2[..., 0] < width) & (kp2[..., 1] >= 0) & (kp2[..., 1] < height)
    lo, hi = kp2.min(1) - 6, kp2.max(1) + 6
    bbox = np.concatenate([lo, hi - lo], -1)
    bbox[:, 0:2] = np.clip(bbox[:, 0:2], 0, None)

    canvas = textured_canvas(height + int(abs(pan_px[1]) * T) + 8, width + int(abs(pan_px[0]) * T) + 8, seed)
    frames = []
    for t in range(T):
        ox, oy = 4 + pan_px[0] * t, 4 + pan_px[1] * t
        M = np.array([[1.0, 0.0, -ox], [0.0, 1.0, -oy]])
        img = cv2.warpAffine(canvas, M, (width, height), flags=cv2.INTER_LINEAR)
        if person:
            pts = np.round(kp2[t]).astype(int)
            for a, b in _BONES:
                cv2.line(img, tuple(pts[a]), tuple(pts[b]), (20, 20, 200), 4, cv2.LINE_AA)
            cv2.circle(img, tuple((pts[0] + pts[1]) // 2), 6, (230, 200, 170), -1, cv2.LINE_AA)
        frames.append(img)
    write_video(clip_dir / "video.mp4", frames, fps)
    gt = {
        "K": K, "image_size": np.array([width, height], np.int64), "fps": np.float64(fps),
        "timestamps": np.arange(T) / fps, "R_c2w": R_c2w, "t_c2w": t_c2w, "keypoints3d": kp3,
        "root3d": kp3[:, 2], "keypoints2d": kp2, "visible": in_frame.copy(), "in_frame": in_frame,
        "bbox_xywh": bbox, "orientation": upper_body_orientation(kp3, R_c2w),
        "style": np.full(T, STYLE_IDS[style], np.int64), "subject_height": np.float64(1.75),
    }
    np.savez(clip_dir / "gt.npz", **gt)
    meta = {"seed": seed, "fps": fps, "size": [width, height], "styles": [style], "version": "fixture",
            "segments": [{"style": style, "style_id": STYLE_IDS[style], "start": 0, "end": T}]}
    (clip_dir / "meta.json").write_text(json.dumps(meta))
    return gt


def make_synthetic_dataset(root: Path, n_clips: int = 1, **clip_kwargs) -> Path:
    """A synthetic dataset folder (manifest.json + clips/) of fixture clips fx000, fx001, ..."""
    root = Path(root)
    entries = []
    for i in range(n_clips):
        cid = f"fx{i:03d}"
        kw = dict(clip_kwargs)
        kw.setdefault("seed", i)
        make_synthetic_clip(root / "clips" / cid, **kw)
        entries.append({"clip_id": cid, "styles": [kw.get("style", "follow")],
                        "n_frames": kw.get("n_frames", 36), "fps": kw.get("fps", 12.0), "seed": kw["seed"]})
    (root / "manifest.json").write_text(json.dumps({"clips": entries, "config": {"fixture": True}}))
    return root
