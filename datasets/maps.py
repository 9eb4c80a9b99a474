"""Motion stage (stage 3 of `mimicam-build`, docs/interface.md §3 "Stage caches").

Per sampled frame t (from frame t-1 to t; zero at t = 0):
- `flow` (2, 20, 40): OpenCV DIS dense flow, averaged per cell (area resize), in cells per frame
  interval: u / (W/40), v / (H/20) (thesis §4.3.2: flow maps resized to 40x20).
- `bg_motion` (2, 8, 8): KLT grid motion field (thesis §4.4, after Li et al.): Shi-Tomasi corners of
  frame t-1 tracked to t with pyramidal Lucas-Kanade, kept if the backward track returns within
  `fb_max_px`; each track is binned by its start point into an 8x8 grid and the cell value is the
  mean velocity, normalised by (W, H). Like the thesis, tracks on the whole image are used (the
  subject is small); `exclude_subject` drops tracks starting inside the subject box. Empty cells
  take the value of the nearest filled cell (`empty="nearest"`) or 0 (`empty="zero"`); no track at
  all gives 0 everywhere.
- `keypoint_maps` (13, 20, 40): one unnormalised Gaussian per keypoint (σ = 1 cell, value 1 at the
  keypoint's exact position) on the 40x20 cell grid. A keypoint filled from the previous frame
  (confidence 0) is drawn at its filled position, as the thesis copies the previous keypoints; a
  keypoint not detected in any frame up to t gets a zero map (`filled="zero"` zeroes every filled one).
- `image_small` (160, 320, 3): the RGB frame resized to 320x160.
- `fg` (6,): subject box (cx/W, cy/H, w/W, h/H) and (cos θ, sin θ) of the upper-body orientation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from mimicam.datasets.pipeline import ClipRef, ClipRejected, Stage, atomic_save_npz, load_npz
from mimicam.datasets.sources import IngestStage, ingest_frame_paths, read_ingest_frame

MAP_W, MAP_H = 40, 20        # flow and keypoint map grid (width x height)
GRID = 8                     # KLT motion field grid (GRID x GRID)
SMALL_W, SMALL_H = 320, 160  # image for the learned background encoder

_DIS_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


def make_dis(preset: str = "medium") -> cv2.DISOpticalFlow:
    """DIS optical flow object for a preset name."""
    try:
        return cv2.DISOpticalFlow_create(_DIS_PRESETS[preset])
    except KeyError:
        raise ValueError(f"unknown DIS preset {preset!r}; expected one of {sorted(_DIS_PRESETS)}") from None


def flow_cells(flow: np.ndarray, map_w: int = MAP_W, map_h: int = MAP_H) -> np.ndarray:
    """Dense flow (H, W, 2) pixels → (2, map_h, map_w) cell means in cells per frame interval."""
    H, W = flow.shape[:2]
    cells = cv2.resize(flow, (map_w, map_h), interpolation=cv2.INTER_AREA)  # (map_h, map_w, 2)
    cells = cells / np.array([W / map_w, H / map_h], np.float32)
    return np.ascontiguousarray(cells.transpose(2, 0, 1), dtype=np.float32)


def dense_flow(dis: cv2.DISOpticalFlow, prev_gray: np.ndarray, gray: np.ndarray) -> np.ndarray:
    """DIS flow (H, W, 2) from prev to current: prev(x) ≈ current(x + flow(x))."""
    return dis.calc(prev_gray, gray, None)


def klt_tracks(prev_gray: np.ndarray, gray: np.ndarray, max_corners: int = 500, quality: float = 0.01,
               min_distance: int = 8, fb_max_px: float = 1.0, mask: np.ndarray | None = None):
    """Forward-backward checked KLT tracks: start points (N, 2) in prev and end points (N, 2)."""
    p0 = cv2.goodFeaturesToTrack(prev_gray, maxCorners=max_corners, qualityLevel=quality,
                                 minDistance=min_distance, mask=mask, blockSize=7)
    if p0 is None or len(p0) == 0:
        return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
    lk = {"winSize": (21, 21), "maxLevel": 3,
              "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, p0, None, **lk)
    pb, st2, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, p1, None, **lk)
    fb = np.linalg.norm((p0 - pb).reshape(-1, 2), axis=1)
    ok = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < fb_max_px)
    return p0.reshape(-1, 2)[ok], p1.reshape(-1, 2)[ok]


def grid_motion_field(p0: np.ndarray, p1: np.ndarray, width: int, height: int, grid: int = GRID,
                      empty: str = "nearest") -> np.ndarray:
    """Mean track velocity per grid cell, normalised by (W, H): (2, grid, grid) float32.

    Tracks are binned by their start point p0 (N, 2); p1 (N, 2) are the end points."""
    out = np.zeros((2, grid, grid), np.float32)
    if len(p0) == 0:
        return out
    v = (p1 - p0) / np.array([width, height], np.float32)  # (N, 2)
    ci = np.clip((p0[:, 0] * grid / width).astype(int), 0, grid - 1)
    cj = np.clip((p0[:, 1] * grid / height).astype(int), 0, grid - 1)
    flat = cj * grid + ci
    count = np.bincount(flat, minlength=grid * grid).astype(np.float32)
    filled = count > 0
    for c in range(2):
        s = np.bincount(flat, weights=v[:, c], minlength=grid * grid)
        out[c].flat[filled] = s[filled] / count[filled]
    if empty == "nearest" and not filled.all():
        jj, ii = np.divmod(np.arange(grid * grid), grid)
        fi = np.flatnonzero(filled)
        for e in np.flatnonzero(~filled):
            d = (jj[fi] - jj[e]) ** 2 + (ii[fi] - ii[e]) ** 2
            out[:, jj[e], ii[e]] = out[:, jj[fi[np.argmin(d)]], ii[fi[np.argmin(d)]]]
    elif empty not in ("nearest", "zero"):
        raise ValueError(f"unknown empty-cell rule {empty!r}; expected 'nearest' or 'zero'")
    return out


def keypoint_maps(keypoints2d: np.ndarray, draw: np.ndarray, width: int, height: int,
                  map_w: int = MAP_W, map_h: int = MAP_H, sigma: float = 1.0) -> np.ndarray:
    """Gaussian keypoint maps (..., 13, map_h, map_w) float32 from pixels (..., 13, 2).

    Cell (i, j) has its centre at pixel ((i + 0.5) W/map_w, (j + 0.5) H/map_h); the value at a
    keypoint's exact position is 1 (σ in cells); keypoints with draw = False (..., 13) get zero maps."""
    kc = np.asarray(keypoints2d, np.float32) / np.array([width / map_w, height / map_h], np.float32) - 0.5
    ii = np.arange(map_w, dtype=np.float32)
    jj = np.arange(map_h, dtype=np.float32)
    gx = np.exp(-((ii - kc[..., 0:1]) ** 2) / (2 * sigma ** 2))  # (..., 13, map_w)
    gy = np.exp(-((jj - kc[..., 1:2]) ** 2) / (2 * sigma ** 2))  # (..., 13, map_h)
    maps = gy[..., :, None] * gx[..., None, :]  # (..., 13, map_h, map_w)
    return (maps * np.asarray(draw, np.float32)[..., None, None]).astype(np.float32)


def foreground_feature(bbox_xywh: np.ndarray, orientation: np.ndarray, width: int, height: int) -> np.ndarray:
    """fg (..., 6): box (cx/W, cy/H, w/W, h/H) + (cos θ, sin θ)."""
    b = np.asarray(bbox_xywh, np.float64)
    th = np.asarray(orientation, np.float64)
    return np.concatenate([
        ((b[..., 0] + b[..., 2] / 2) / width)[..., None], ((b[..., 1] + b[..., 3] / 2) / height)[..., None],
        (b[..., 2] / width)[..., None], (b[..., 3] / height)[..., None],
        np.cos(th)[..., None], np.sin(th)[..., None]], -1).astype(np.float32)


def draw_mask(confidence: np.ndarray, filled: str = "draw") -> np.ndarray:
    """Which keypoints get a map (T, 13): detected ones, plus filled ones once seen (filled="draw")."""
    have = np.asarray(confidence) > 0
    if filled == "draw":
        return np.logical_or.accumulate(have, axis=0)
    if filled == "zero":
        return have
    raise ValueError(f"unknown filled-keypoint rule {filled!r}; expected 'draw' or 'zero'")


class MapsStage(Stage):
    """Stage 3: flow maps, KLT grid motion field, keypoint maps, small RGB frames, fg feature."""

    name = "maps"

    def __init__(self, dis_preset: str = "fast", grid: int = GRID, max_corners: int = 400,
                 min_distance: int = 8, fb_max_px: float = 1.0, empty: str = "nearest",
                 exclude_subject: bool = False, sigma: float = 1.0, filled: str = "draw",
                 progress: bool = False):
        make_dis(dis_preset)  # validate early
        if empty not in ("nearest", "zero") or filled not in ("draw", "zero"):
            raise ValueError(f"MapsStage: empty={empty!r} (nearest|zero), filled={filled!r} (draw|zero)")
        self.dis_preset, self.grid, self.max_corners = dis_preset, int(grid), int(max_corners)
        self.min_distance, self.fb_max_px, self.empty = int(min_distance), float(fb_max_px), empty
        self.exclude_subject, self.sigma, self.filled, self.progress = exclude_subject, float(sigma), filled, progress

    def run(self, clip: ClipRef, build_root: Path) -> dict[str, Any]:
        build_root = Path(build_root)
        ing_path = IngestStage().output_path(build_root, clip.clip_id)
        per_path = build_root / "stages" / "perception" / f"{clip.clip_id}.npz"
        for p, stage in ((ing_path, "ingest"), (per_path, "perception")):
            if not p.is_file():
                raise ClipRejected(clip.clip_id, self.name, f"{stage} cache {p} missing: run {stage} first")
        ingest, per = load_npz(ing_path), load_npz(per_path)
        W, H = (int(v) for v in ingest["image_size"])
        T = len(ingest["timestamps"])
        if len(per["detected"]) != T:
            raise ClipRejected(clip.clip_id, self.name, f"{per_path} has {len(per['detected'])} frames, "
                                                        f"{ing_path} {T}: stale cache, rebuild perception")
        frames = ingest_frame_paths(build_root, clip.clip_id, T)
        dis = make_dis(self.dis_preset)
        flow = np.zeros((T, 2, MAP_H, MAP_W), np.float32)
        bg = np.zeros((T, 2, self.grid, self.grid), np.float32)
        small = np.zeros((T, SMALL_H, SMALL_W, 3), np.uint8)
        n_tracks = np.zeros(T, np.int64)
        boxes = per["bbox_xywh"]
        prev_gray = None
        for t, f in enumerate(tqdm(frames, desc=f"motion {clip.clip_id}", disable=not self.progress, leave=False)):
            rgb = read_ingest_frame(f, clip.clip_id)  # (H, W, 3)
            small[t] = cv2.resize(rgb, (SMALL_W, SMALL_H), interpolation=cv2.INTER_AREA)
            gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            if prev_gray is not None:
                flow[t] = flow_cells(dense_flow(dis, prev_gray, gray))
                mask = None
                if self.exclude_subject:
                    mask = np.full((H, W), 255, np.uint8)
                    x, y, w, h = (round(v) for v in boxes[t - 1])
                    mask[max(0, y):y + h, max(0, x):x + w] = 0
                p0, p1 = klt_tracks(prev_gray, gray, self.max_corners, min_distance=self.min_distance,
                                    fb_max_px=self.fb_max_px, mask=mask)
                bg[t] = grid_motion_field(p0, p1, W, H, self.grid, self.empty)
                n_tracks[t] = len(p0)
            prev_gray = gray
        maps = keypoint_maps(per["keypoints2d"], draw_mask(per["confidence"], self.filled), W, H,
                             sigma=self.sigma)
        fg = foreground_feature(boxes, per["orientation"], W, H)
        atomic_save_npz(
            self.output_path(build_root, clip.clip_id),
            flow=flow,                 # (T, 2, 20, 40) float32 cells per interval
            bg_motion=bg,              # (T, 2, 8, 8) float32 fraction of (W, H) per interval
            keypoint_maps=maps,        # (T, 13, 20, 40) float32
            image_small=small,         # (T, 160, 320, 3) uint8 RGB
            fg=fg,                     # (T, 6) float32
            n_tracks=n_tracks,         # (T,) KLT tracks kept per frame (0 at t = 0)
        )
        return {"frames": T, "median_tracks": int(np.median(n_tracks[1:])) if T > 1 else 0}
