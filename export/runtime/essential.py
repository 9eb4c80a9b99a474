"""ConvLSTM path (thesis §4.3 camera-motion estimation): predicted flow → essential matrix → motion.

A predicted flow map (2, 20, 40) in cells per frame interval (docs/interface.md §3
`observation.flow`) is turned into ~800 point correspondences, from which OpenCV's RANSAC essential
matrix and a cheirality test (as `cv2.recoverPose`) give the rotation and the unit translation direction. The translation scale is
initialised once from a short known motion (the thesis flies 2 m backwards taking 10 images) by
`ScaleInitializer`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def sample_bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear upsampling of a (C, h, w) cell grid at continuous cell coordinates (cell i's centre is
    at i), clamped at the borders. x, y (N,) → (N, C)."""
    C, h, w = grid.shape
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(int), w - 2) if w > 1 else np.zeros(len(x), int)
    y0 = np.minimum(np.floor(y).astype(int), h - 2) if h > 1 else np.zeros(len(y), int)
    fx, fy = x - x0, y - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    g = grid.reshape(C, -1)
    v00, v01 = g[:, y0 * w + x0], g[:, y0 * w + x1]
    v10, v11 = g[:, y1 * w + x0], g[:, y1 * w + x1]
    out = (1 - fy) * ((1 - fx) * v00 + fx * v01) + fy * ((1 - fx) * v10 + fx * v11)  # (C, N)
    return out.T


def flow_to_correspondences(flow: np.ndarray, image_size: tuple[int, int], n_points: int = 800
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 2) and their flowed positions (N, 2), pixels, on a regular grid of ~n_points.

    The flow (2, h, w) is upsampled bilinearly at the grid points (a pixel at x lies at cell
    coordinate x w / W - 0.5) and converted from cells to pixels; with n_points = h * w the grid is
    the cell centres (the thesis' ~800 points for 40 x 20 maps).
    """
    flow = np.asarray(flow, np.float64)
    if flow.ndim != 3 or flow.shape[0] != 2:
        raise ValueError(f"flow must be (2, h, w), got {flow.shape}")
    W, H = float(image_size[0]), float(image_size[1])
    h, w = flow.shape[1:]
    ny = max(2, round(float(np.sqrt(n_points * h / w))))
    nx = max(2, round(n_points / ny))
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * W / nx, (np.arange(ny) + 0.5) * H / ny)  # (ny, nx)
    p0 = np.stack([gx.ravel(), gy.ravel()], -1)  # (N, 2)
    f = sample_bilinear(flow, p0[:, 0] * w / W - 0.5, p0[:, 1] * h / H - 0.5)  # (N, 2) cells
    return p0, p0 + f * np.array([W / w, H / h])


@dataclass
class RelativeMotion:
    R: np.ndarray  # (3, 3) orientation of camera 1 in camera 0's frame (R_c1→c0)
    direction: np.ndarray  # (3,) unit direction of camera 1's centre in camera 0's frame
    inliers: int
    ok: bool
    reason: str = ""


def relative_motion(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, ransac_px: float = 1.0,
                    min_parallax_px: float = 0.3, min_inliers: int = 15) -> RelativeMotion:
    """Camera motion between two views from correspondences (pixels), OpenCV RANSAC essential matrix
    and the cheirality test of recoverPose.

    OpenCV returns (R, t) mapping camera-0 points to camera 1 (x1 = R x0 + t); the camera motion
    is its inverse: camera 1's orientation R^T and centre -R^T t (unit norm) in camera 0's frame.
    """
    p0 = np.asarray(p0, np.float64)
    p1 = np.asarray(p1, np.float64)
    bad = RelativeMotion(np.eye(3), np.zeros(3), 0, False)
    ok = np.all(np.isfinite(p0), axis=1) & np.all(np.isfinite(p1), axis=1)
    p0, p1 = p0[ok], p1[ok]
    if len(p0) < 8:
        bad.reason = "too few points"
        return bad
    if np.median(np.linalg.norm(p1 - p0, axis=1)) < min_parallax_px:
        bad.reason = "no parallax"
        return bad
    E, mask = cv2.findEssentialMat(p0, p1, K, method=cv2.RANSAC, prob=0.999, threshold=ransac_px)
    if E is None or E.shape != (3, 3):  # several solutions come stacked (3k, 3): keep the first
        if E is None:
            bad.reason = "no essential matrix"
            return bad
        E = E[:3]
    inl = mask.ravel().astype(bool)
    n_in, R, t = _cheirality(E, p0[inl], p1[inl], K)
    if n_in < min_inliers:
        bad.reason = f"{n_in} inliers"
        bad.inliers = int(n_in)
        return bad
    t = t.reshape(3)
    direction = -R.T @ t
    return RelativeMotion(R.T, direction / max(np.linalg.norm(direction), 1e-12), int(n_in), True)


def _cheirality(E: np.ndarray, p0: np.ndarray, p1: np.ndarray, K: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """The decomposition of E (x1 = R x0 + t) that puts the most points in front of both cameras.

    Same choice as cv2.recoverPose, but the depths come from a vectorised two-ray least squares:
    recoverPose's per-point triangulation took ~120 ms for 800 points here, this takes < 1 ms.
    """
    R1, R2, t = cv2.decomposeEssentialMat(E)
    t = t.reshape(3)
    Kinv = np.linalg.inv(K)
    f0 = np.c_[p0, np.ones(len(p0))] @ Kinv.T  # (N, 3) rays in camera 0
    f1 = np.c_[p1, np.ones(len(p1))] @ Kinv.T  # (N, 3) rays in camera 1
    best = (-1, np.eye(3), np.zeros(3))
    for R, tt in ((R1, t), (R1, -t), (R2, t), (R2, -t)):
        a = f0 @ R.T  # (N, 3) = R f0
        b = -f1
        aa, ab, bb = (a * a).sum(1), (a * b).sum(1), (b * b).sum(1)
        ra, rb = -(a @ tt), -(b @ tt)
        det = aa * bb - ab * ab
        z0 = (bb * ra - ab * rb) / np.where(np.abs(det) < 1e-12, 1e-12, det)  # depth along f0
        z1 = (aa * rb - ab * ra) / np.where(np.abs(det) < 1e-12, 1e-12, det)  # depth along f1
        n = int(np.sum((z0 > 0) & (z1 > 0)))
        if n > best[0]:
            best = (n, R, tt)
    return best


def motion_from_flow(flow: np.ndarray, K: np.ndarray, image_size: tuple[int, int], n_points: int = 800,
                     **kwargs) -> RelativeMotion:
    """Predicted flow (2, h, w) → relative camera motion over one frame interval."""
    p0, p1 = flow_to_correspondences(flow, image_size, n_points)
    return relative_motion(p0, p1, K, **kwargs)


class ScaleInitializer:
    """Metric scale of the essential-matrix translations from a short known motion.

    Feed pairs of (known displacement of the camera between two images, metres, in the first
    image's camera frame — e.g. from the navigation system) and the unit direction recovered from
    the images; the scale is the least-squares s of d_i ≈ s t̂_i. Pairs whose directions disagree by
    more than `max_angle_deg` are rejected as bad estimates.
    """

    def __init__(self, max_angle_deg: float = 20.0):
        self.max_cos = float(np.cos(np.deg2rad(max_angle_deg)))
        self.displacements: list[np.ndarray] = []
        self.directions: list[np.ndarray] = []
        self.rejected = 0

    def add(self, displacement: np.ndarray, direction: np.ndarray) -> bool:
        d = np.asarray(displacement, float).reshape(3)
        t = np.asarray(direction, float).reshape(3)
        nd, nt = np.linalg.norm(d), np.linalg.norm(t)
        if not (np.isfinite(nd) and np.isfinite(nt)) or nd < 1e-6 or nt < 1e-9 or (d @ t) / (nd * nt) < self.max_cos:
            self.rejected += 1
            return False
        self.displacements.append(d)
        self.directions.append(t / nt)
        return True

    @property
    def ready(self) -> bool:
        return len(self.displacements) > 0

    @property
    def scale(self) -> float:
        """Metres per unit translation (per frame interval of the pairs)."""
        if not self.ready:
            raise RuntimeError("ScaleInitializer has no accepted pair yet (fly the known initial motion first)")
        D, T = np.array(self.displacements), np.array(self.directions)  # (n, 3)
        return float(np.sum(D * T) / np.sum(T * T))

    def metric(self, direction: np.ndarray) -> np.ndarray:
        """A recovered unit direction scaled to metres. (3,)"""
        return self.scale * np.asarray(direction, float)


def flow_waypoints(future_flow: np.ndarray, K: np.ndarray, image_size: tuple[int, int], p_t: np.ndarray,
                   R_t: np.ndarray, scale: float, n_points: int = 800) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """Camera poses over the planner's N predicted flow maps (N, 2, h, w): chained relative motions,
    translations scaled to metres by `scale` (ScaleInitializer.scale).

    Returns positions (N, 3), orientations R_c2w (N, 3, 3) and per-step ok flags; a step whose
    essential matrix fails keeps the previous pose (the min-snap planner then sees no motion there).
    """
    flows = np.asarray(future_flow)
    if flows.ndim != 4 or flows.shape[1] != 2:
        raise ValueError(f"future_flow must be (N, 2, h, w), got {flows.shape}")
    p = np.asarray(p_t, float).copy()
    R = np.asarray(R_t, float).copy()
    positions, rotations, oks = [], [], []
    for flow in flows:
        m = motion_from_flow(flow, K, image_size, n_points)
        if m.ok:
            p = p + R @ (scale * m.direction)  # camera-0 frame → world
            R = R @ m.R
        positions.append(p.copy())
        rotations.append(R.copy())
        oks.append(m.ok)
    return np.array(positions), np.array(rotations), oks
