"""Tiny hand-made clips for tests and benchmarks of the build stages 4-5.

A textured box world (ground plane z = 0 and four walls) is ray-cast for a given camera trajectory,
and the caches of stages 1-3 (ingest, perception, motion; docs/interface.md §3 and the stage contract
in datasets/pipeline.py) are written directly from the ground truth. This lets the camera-label and
write stages be tested without the real ingest/perception/motion stages or the synthetic renderer.
It is not a substitute for `mimicam.datasets.synthetic`: no subject is drawn, the motion maps are
only the resized frames (flow and keypoint maps are zeros).
"""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np

from mimicam.datasets.geometry import STYLE_NAMES, intrinsics, look_at, project
from mimicam.datasets.pipeline import atomic_save_npz

HALF_SIZE = 30.0   # the box world spans [-30, 30]^2 metres
WALL_HEIGHT = 15.0
TEX_PX = 2048      # texels per surface texture
TEX_METRES = 2 * HALF_SIZE  # one tile covers a whole surface: repeated texture would fool matching

# a standing skeleton (13 keypoints, docs/interface.md §1) facing +x, left shoulder at +y, 1.8 m tall
SKELETON = np.array([
    [0.0, 0.0, 1.80], [0.10, 0.0, 1.65], [0.0, 0.0, 0.95],
    [0.0, 0.20, 1.45], [0.0, -0.20, 1.45], [0.0, 0.25, 1.15], [0.0, -0.25, 1.15],
    [0.05, 0.25, 0.90], [0.05, -0.25, 0.90], [0.05, 0.10, 0.50], [0.05, -0.10, 0.50],
    [0.0, 0.10, 0.05], [0.0, -0.10, 0.05],
])


@functools.lru_cache(maxsize=2)
def make_textures(seed: int = 0, n: int = 3, size: int = TEX_PX) -> np.ndarray:
    """Multi-scale random textures (n, size, size, 3) uint8 with plenty of SIFT corners
    (texture 0: ground, 1-2: walls and blocks; cached, so treat the result as read-only)."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, size, size, 3), np.float32)
    for i in range(n):
        acc = np.zeros((size, size, 3), np.float32)
        for cells, w in ((8, 0.6), (32, 0.8), (128, 1.0), (512, 0.8), (1024, 0.4)):
            noise = rng.random((cells, cells, 3)).astype(np.float32)
            if cells <= size // 2:
                acc += w * cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC)
        acc = (acc - acc.min()) / (acc.max() - acc.min())
        out[i] = acc
    return (out * 255).astype(np.uint8)


_MIP_CACHE: dict = {}


def _mip(textures: np.ndarray, k: int, level: int) -> np.ndarray:
    """Level `level` of texture k's pyramid (cached per texture array)."""
    key = (id(textures), k, level)
    if key not in _MIP_CACHE:
        if len(_MIP_CACHE) > 200:
            _MIP_CACHE.clear()
        _MIP_CACHE[key] = textures[k] if level == 0 else cv2.resize(
            textures[k], (textures.shape[1] >> level, textures.shape[1] >> level), interpolation=cv2.INTER_AREA)
    return _MIP_CACHE[key]


def _sample(tex: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples (N, 3) of `tex` at texel coordinates xy (N, 2) (cv2.remap on a padded grid)."""
    n = len(xy)
    cols = 1024
    rows = -(-n // cols)
    grid = np.zeros((rows * cols, 2), np.float32)
    grid[:n] = xy
    grid = grid.reshape(rows, cols, 2)
    out = cv2.remap(tex, grid[..., 0], grid[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1, 3)[:n]


def _block_window(lo, hi, K, R_c2w, c, W, H):
    """Screen window (row slice, col slice) that can show a block, None if it is behind the camera."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pc = (corners - c) @ R_c2w  # (8, 3) camera coordinates
    if (pc[:, 2] <= 0.05).all():
        return None
    if (pc[:, 2] <= 0.05).any():  # straddles the camera plane: test the whole frame
        return slice(0, H), slice(0, W)
    uv = pc[:, :2] / pc[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    x0, y0 = np.floor(uv.min(0)).astype(int) - 1
    x1, y1 = np.ceil(uv.max(0)).astype(int) + 1
    x0, x1, y0, y1 = max(x0, 0), min(x1, W), max(y0, 0), min(y1, H)
    if x0 >= x1 or y0 >= y1:
        return None
    return slice(y0, y1), slice(x0, x1)


def make_blocks(seed: int = 0, n: int = 14) -> np.ndarray:
    """Random axis-aligned blocks (n, 2, 3) (min, max corners) standing on the ground, away from the
    subject's path (|y| > 3 m): 3D structure so that SfM is not left with a single plane."""
    rng = np.random.default_rng(seed + 1000)
    out = []
    while len(out) < n:
        cx, cy = rng.uniform(-HALF_SIZE + 3, HALF_SIZE - 3, 2)
        if abs(cy) < 3.5:
            continue
        sx, sy = rng.uniform(0.8, 3.0, 2)
        h = rng.uniform(1.0, 6.0)
        out.append([[cx - sx / 2, cy - sy / 2, 0.0], [cx + sx / 2, cy + sy / 2, h]])
    return np.array(out)


def render_box_world(K: np.ndarray, size: tuple[int, int], R_c2w: np.ndarray, t_c2w: np.ndarray,
                     textures: np.ndarray, blocks: np.ndarray | None = None) -> np.ndarray:
    """Ray-cast one RGB frame (H, W, 3) uint8 of the box world seen by the camera (R_c2w, t_c2w)."""
    W, H = size
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    rays_c = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)  # (H, W, 3)
    d = rays_c @ R_c2w.T  # (H, W, 3) world directions
    c = np.asarray(t_c2w, float)
    best_t = np.full((H, W), np.inf)
    surf = np.full((H, W), -1, np.int64)
    tex_uv = np.zeros((H, W, 2))
    cos_in = np.ones((H, W))  # |cos| of the incidence angle, for the texture level of detail
    dn = d / np.linalg.norm(d, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        # ground z = 0 (surface 0)
        t = -c[2] / d[..., 2]
        p = c + t[..., None] * d
        ok = (t > 0) & (np.abs(p[..., 0]) <= HALF_SIZE) & (np.abs(p[..., 1]) <= HALF_SIZE)
        sel = ok & (t < best_t)
        best_t[sel], surf[sel] = t[sel], 0
        tex_uv[sel] = p[sel][:, :2]
        cos_in[sel] = np.abs(dn[..., 2][sel])
        # walls x = ±L (surfaces 1, 2) and y = ±L (surfaces 3, 4)
        for k, (axis, sign) in enumerate(((0, 1), (0, -1), (1, 1), (1, -1)), start=1):
            t = (sign * HALF_SIZE - c[axis]) / d[..., axis]
            p = c + t[..., None] * d
            other = 1 - axis
            ok = (t > 0) & (np.abs(p[..., other]) <= HALF_SIZE) & (p[..., 2] >= 0) & (p[..., 2] <= WALL_HEIGHT)
            sel = ok & (t < best_t)
            best_t[sel], surf[sel] = t[sel], 1 + k % 2
            tex_uv[sel] = np.stack([p[sel][:, other], p[sel][:, 2]], -1) + 13.7 * k  # walls share 2 textures
            cos_in[sel] = np.abs(dn[..., axis][sel])
        # blocks (slab test); faces reuse the wall textures, offset per block so none repeat nearby
        for j, (lo, hi) in enumerate(np.zeros((0, 2, 3)) if blocks is None else blocks):
            win = _block_window(lo, hi, K, R_c2w, c, W, H)
            if win is None:
                continue
            ys, xs = win
            dd, bt = d[ys, xs], best_t[ys, xs]  # views of the block's screen window
            t1, t2 = (lo - c) / dd, (hi - c) / dd  # (h, w, 3)
            tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
            t_near, t_far = tn.max(-1), tf.min(-1)
            sel = (t_near < t_far) & (t_near > 0) & (t_near < bt)
            if not sel.any():
                continue
            axis = tn.argmax(-1)[sel]  # (n,) which slab the ray entered through
            p = c + t_near[sel][:, None] * dd[sel]
            uv = np.where(axis[:, None] == 2, p[:, :2], np.where(axis[:, None] == 0, p[:, [1, 2]], p[:, [0, 2]]))
            bt[sel] = t_near[sel]
            surf[ys, xs][sel] = 1 + (j % 2)
            tex_uv[ys, xs][sel] = uv + 7.3 * (j + 1)
            cos_in[ys, xs][sel] = np.abs(np.take_along_axis(dn[ys, xs][sel], axis[:, None], 1)[:, 0])
    img = np.full((H, W, 3), 135, np.uint8)  # sky
    tex_px = textures.shape[1]
    tx = (np.mod(tex_uv + HALF_SIZE, TEX_METRES) / TEX_METRES * tex_px).astype(np.float32)  # (H, W, 2) texels
    # mip-mapping: without it far surfaces alias into moiré that moves like points at infinity
    ray_len = np.linalg.norm(d, axis=-1)
    footprint = best_t * ray_len / K[0, 0] / np.maximum(cos_in, 0.05) * tex_px / TEX_METRES  # texels/px
    level = np.clip(np.log2(np.maximum(footprint, 1.0)), 0, 7)  # continuous level of detail
    lo_lv = np.floor(level).astype(np.int64)
    frac = (level - lo_lv)[..., None]
    out = np.zeros((H, W, 3), np.float32)
    for k in range(textures.shape[0]):
        m_k = surf == k
        if not m_k.any():
            continue
        # trilinear: blend the two nearest pyramid levels, so no seams move with the camera
        for lv in np.unique(lo_lv[m_k]):
            m = m_k & (lo_lv == lv)
            pts = tx[m]  # (N, 2) only the pixels of this surface and level
            f = frac[m]  # (N, 1)
            blend = np.zeros((len(pts), 3), np.float32)
            for j in (0, 1):
                lv_j = min(lv + j, 7)
                scale = np.float32(1.0 / (1 << lv_j))
                smp = _sample(_mip(textures, k, lv_j), pts * scale)
                blend += smp.astype(np.float32) * (f if j else 1 - f)
            out[m] = blend
    img[surf >= 0] = np.clip(out[surf >= 0] + 0.5, 0, 255).astype(np.uint8)
    return img


def style_trajectory(style: str, n_frames: int, fps: float, seed: int = 0):
    """Subject path and a camera trajectory of one filming style, sampled at `fps`.

    Returns (R_c2w (T,3,3), t_c2w (T,3), keypoints3d (T,13,3)); the subject walks along +x at 1.2 m/s.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    speed = 1.2 + 0.3 * rng.random()
    x0 = -0.5 * speed * t[-1]
    subj = np.stack([x0 + speed * t, np.zeros_like(t), np.zeros_like(t)], -1)  # (T, 3) feet centre
    kp = subj[:, None, :] + SKELETON[None]  # (T, 13, 3)
    target = subj + np.array([0.0, 0.0, 1.0])
    h = 5.0 + 2.0 * rng.random()
    if style == "follow":
        eyes = subj + np.array([-7.0, 1.0, h])
    elif style == "fly-by":
        vx = 2.5 * speed
        eyes = np.stack([-0.5 * vx * t[-1] + vx * t, np.full_like(t, 8.0), np.full_like(t, h)], -1)
    elif style == "fly-through":
        # flies forward along the path, overtaking the subject, looking ahead and down
        vx = 1.8 * speed
        eyes = np.stack([-0.5 * vx * t[-1] - 4.0 + vx * t, np.full_like(t, 0.5), np.full_like(t, h)], -1)
        target = eyes + np.array([10.0, 0.0, -h])
    elif style == "orbiting":
        ang = -0.6 + 0.35 * t
        r = 8.0
        eyes = subj + np.stack([r * np.cos(ang), r * np.sin(ang), np.full_like(t, h)], -1)
    elif style == "super-dolly":
        # moves straight back along the path while the subject walks towards it, rising slowly
        eyes = subj + np.stack([6.0 + 0.8 * t, np.full_like(t, 0.5), h + 0.3 * t], -1)
    else:
        raise ValueError(f"unknown style {style!r}; known styles: {', '.join(STYLE_NAMES)}")
    R = np.stack([look_at(e, g) for e, g in zip(eyes, target)])
    return R, eyes, kp


def write_fixture_clip(build_root: Path, clip_id: str, style: str = "follow", n_frames: int = 24,
                       fps: float = 4.0, size: tuple[int, int] = (640, 480), hfov_deg: float = 70.0,
                       seed: int = 0, textures: np.ndarray | None = None, gt_dir: Path | None = None) -> dict:
    """Write ingest/perception/motion caches of one toy clip (and a gt.npz in `gt_dir` if given).

    Returns a dict with the GT arrays (R_c2w, t_c2w, keypoints3d, K, timestamps).
    """
    build_root = Path(build_root)
    W, H = size
    K = intrinsics(W, H, hfov_deg)
    R, tc, kp3 = style_trajectory(style, n_frames, fps, seed)
    if textures is None:  # small frames do not need the finest texels
        textures = make_textures(0, size=TEX_PX if W > 400 else TEX_PX // 2)
    blocks = make_blocks(seed)
    frame_dir = build_root / "stages" / "ingest" / clip_id
    frame_dir.mkdir(parents=True, exist_ok=True)
    small = np.zeros((n_frames, 160, 320, 3), np.uint8)
    for i in range(n_frames):
        img = render_box_world(K, size, R[i], tc[i], textures, blocks)
        cv2.imwrite(str(frame_dir / f"{i:06d}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
        small[i] = cv2.resize(img, (320, 160), interpolation=cv2.INTER_AREA)
    ts = np.arange(n_frames) / fps
    atomic_save_npz(build_root / "stages" / "ingest" / f"{clip_id}.npz", timestamps=ts,
                    source_index=np.arange(n_frames, dtype=np.int64), image_size=np.array([W, H], np.int64),
                    K=K, gt_index=np.arange(n_frames, dtype=np.int64))
    kp2 = np.stack([project(kp3[i], K, R[i], tc[i])[0] for i in range(n_frames)])  # (T, 13, 2)
    lo, hi = kp2.min(1), kp2.max(1)
    bbox = np.concatenate([lo, hi - lo], -1)  # (T, 4)
    from mimicam.datasets.geometry import upper_body_orientation
    orient = upper_body_orientation(kp3, R)
    atomic_save_npz(build_root / "stages" / "perception" / f"{clip_id}.npz",
                    keypoints2d=kp2.astype(np.float32), confidence=np.ones((n_frames, 13), np.float32),
                    detected=np.ones(n_frames, bool), bbox_xywh=bbox.astype(np.float32),
                    keypoints3d=kp3.astype(np.float32), keypoints3d_frame=np.array("world"),
                    orientation=orient.astype(np.float32), detect_ratio=np.array(1.0))
    fg = np.concatenate([(lo + hi) / 2 / [W, H], (hi - lo) / [W, H], np.cos(orient)[:, None],
                         np.sin(orient)[:, None]], -1).astype(np.float32)
    atomic_save_npz(build_root / "stages" / "motion" / f"{clip_id}.npz",
                    flow=np.zeros((n_frames, 2, 20, 40), np.float32),
                    bg_motion=np.zeros((n_frames, 2, 8, 8), np.float32),
                    keypoint_maps=np.zeros((n_frames, 13, 20, 40), np.float32), image_small=small, fg=fg)
    gt = {"K": K, "image_size": np.array([W, H], np.int64), "fps": np.float64(fps), "timestamps": ts, "R_c2w": R,
              "t_c2w": tc, "keypoints3d": kp3, "keypoints2d": kp2, "bbox_xywh": bbox, "orientation": orient,
              "style": np.full(n_frames, STYLE_NAMES.index(style), np.int64), "subject_height": np.float64(1.8)}
    if gt_dir is not None:
        atomic_save_npz(Path(gt_dir) / "gt.npz", **gt)
    return gt
