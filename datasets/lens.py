"""Radial lens distortion: the one-parameter model of colmap's SIMPLE_RADIAL (OpenCV k1 alone).

A pinhole ray with normalised image coordinates x = (u - cx) / f (pixels in the corner convention,
docs/interface.md §3) appears at x_d = x (1 + k1 |x|²). k1 is relative to the focal length, so it does
not change when a frame is scaled, cropped or padded with its K (the ingest fit). k1 < 0 is barrel
distortion (wide-angle lenses): the model folds back beyond |x| = 1 / sqrt(-3 k1) (|x_d| = 2/3 of it),
where the polynomial stops describing a lens; points beyond count as outside the image and pixels
beyond the fold sample the fold radius.

`distort_pixels` / `undistort_pixels` are the one place pixel coordinates go through the lens; the
image remaps (`undistort_image`, `distort_image`) and box mapping (`map_boxes`) use them.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

LENS_MODELS = ("pinhole", "simple_radial")


def fold_radius(k1: float) -> float:
    """Undistorted radius |x| where the barrel model folds back (inf for k1 >= 0)."""
    return 1.0 / np.sqrt(-3.0 * k1) if k1 < 0 else np.inf


def _normalised(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, float)
    return (uv - (K[0, 2], K[1, 2])) / (K[0, 0], K[1, 1])


def _pixels(xy: np.ndarray, K: np.ndarray) -> np.ndarray:
    return xy * (K[0, 0], K[1, 1]) + (K[0, 2], K[1, 2])


def distort_pixels(uv: np.ndarray, K: np.ndarray, k1: float) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole pixels (..., 2) → pixels of the distorting lens, and (...,) bool: inside the model's
    domain (before the fold)."""
    xy = _normalised(uv, K)
    r2 = (xy ** 2).sum(-1)
    ok = r2 < fold_radius(k1) ** 2
    return _pixels(xy * (1.0 + k1 * r2)[..., None], K), ok


def undistort_pixels(uv: np.ndarray, K: np.ndarray, k1: float, iterations: int = 30) -> np.ndarray:
    """Pixels of the distorting lens (..., 2) → pinhole pixels (beyond the fold: the fold radius).

    Newton on the radius r + k1 r³ = r_d from r = r_d converges monotonically (the cubic is concave
    for k1 < 0 and convex for k1 > 0 on r > 0)."""
    if k1 == 0:
        return np.asarray(uv, float).copy()
    xy = _normalised(uv, K)
    rd = np.sqrt((xy ** 2).sum(-1))
    r = rd.copy()
    r_max = fold_radius(k1)
    for _ in range(iterations):
        d = 1.0 + 3.0 * k1 * r * r
        r = np.minimum(r - (r + k1 * r ** 3 - rd) / np.maximum(d, 1e-9), r_max)
    scale = np.where(rd > 1e-12, r / np.maximum(rd, 1e-12), 1.0)
    return _pixels(xy * scale[..., None], K)


def _pixel_centres(size: tuple[int, int]) -> np.ndarray:
    W, H = size
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    return np.stack([u, v], -1)  # (H, W, 2), corner convention


def _cv_maps(src_uv: np.ndarray):
    """cv2.remap maps from corner-convention source coordinates (cv2 puts pixel centres at integers)."""
    m = (src_uv - 0.5).astype(np.float32)
    return cv2.convertMaps(m[..., 0], m[..., 1], cv2.CV_16SC2)


@lru_cache(maxsize=8)
def _undistort_maps(K_key: tuple, size: tuple[int, int], k1: float):
    K = np.array(K_key).reshape(3, 3)
    src, _ = distort_pixels(_pixel_centres(size), K, k1)
    return _cv_maps(src)


def undistort_image(img: np.ndarray, K: np.ndarray, k1: float) -> np.ndarray:
    """The pinhole image (same K and size) of a frame taken through the lens k1 (bilinear)."""
    if k1 == 0:
        return img
    H, W = img.shape[:2]
    m1, m2 = _undistort_maps(tuple(np.asarray(K, float).ravel()), (W, H), float(k1))
    return cv2.remap(img, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def pinhole_canvas(K: np.ndarray, size: tuple[int, int], k1: float, margin: int = 2):
    """A pinhole camera (K_canvas, (W_c, H_c), (ox, oy)) whose frame covers every ray the lens k1 shows
    in `size`; canvas pixel = pinhole pixel of K + (ox, oy)."""
    W, H = size
    s = np.linspace(0.0, 1.0, 65)
    border = np.concatenate([np.c_[s * W, 0 * s], np.c_[s * W, 0 * s + H], np.c_[0 * s, s * H], np.c_[0 * s + W, s * H]])
    uv = undistort_pixels(border, K, k1)
    lo = np.floor(np.minimum(uv.min(0), 0.0)) - margin
    hi = np.ceil(np.maximum(uv.max(0), (W, H))) + margin
    Kc = np.array(K, float).copy()
    Kc[0, 2] -= lo[0]
    Kc[1, 2] -= lo[1]
    return Kc, (int(hi[0] - lo[0]), int(hi[1] - lo[1])), (-float(lo[0]), -float(lo[1]))


@lru_cache(maxsize=8)
def _distort_maps(K_key: tuple, size: tuple[int, int], k1: float):
    K = np.array(K_key).reshape(3, 3)
    _, _, off = pinhole_canvas(K, size, k1)
    return _cv_maps(undistort_pixels(_pixel_centres(size), K, k1) + off)


def distort_image(canvas: np.ndarray, K: np.ndarray, size: tuple[int, int], k1: float) -> np.ndarray:
    """The frame (`size`, intrinsics K) the lens k1 makes of a pinhole render on `pinhole_canvas`."""
    m1, m2 = _distort_maps(tuple(np.asarray(K, float).ravel()), tuple(size), float(k1))
    return cv2.remap(canvas, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def map_boxes(boxes_xywh: np.ndarray, fn, size: tuple[int, int]) -> np.ndarray:
    """Boxes (..., 4) xywh through a pixel mapping `fn` (N, 2) → (N, 2): the bounding box of the
    mapped outline (16 points a side), clipped to `size`; empty boxes (w or h <= 0) stay zero."""
    b = np.asarray(boxes_xywh, float).reshape(-1, 4)
    s = np.linspace(0.0, 1.0, 16)
    unit = np.concatenate([np.c_[s, 0 * s], np.c_[s, 0 * s + 1], np.c_[0 * s, s], np.c_[0 * s + 1, s]])  # (64, 2)
    pts = b[:, None, :2] + unit[None] * b[:, None, 2:]                                               # (N, 64, 2)
    m = np.asarray(fn(pts.reshape(-1, 2)), float).reshape(pts.shape)
    W, H = size
    lo = np.clip(m.min(1), 0, (W, H))
    hi = np.clip(m.max(1), 0, (W, H))
    out = np.concatenate([lo, hi - lo], 1)
    out[(b[:, 2] <= 0) | (b[:, 3] <= 0)] = 0.0
    return out.reshape(np.shape(boxes_xywh))
