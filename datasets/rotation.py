"""Rotation-only camera orientations: the stage-4 fallback when SfM fails or its baseline is too small.

Between sampled frames i and j, corners (Shi-Tomasi) are tracked with pyramidal Lucas-Kanade
(forward-backward checked; the subject's box masked out: it moves on its own). Two models are fitted:

- pure rotation, the rotation-constrained homography H = K R K⁻¹ (R = K⁻¹ H K projected to SO(3)):
  2-point RANSAC on the unit bearing vectors, then least squares on the inliers (Kabsch);
- calibrated essential matrix (5-point RANSAC, the homography decompositions and the previous pair's
  motion as further starts, each refined on the Sampson error).

The rotation model is taken unless the essential matrix explains clearly more tracks
(`essential_ratio`): a camera that only rotates, or whose translation is small against the scene
depth, makes E degenerate, while on clips with parallax E gives the rotation SfM would. A view of
mostly ground plane gives E two nearly equally good solutions (measured: 6–12° apart, the wrong one
sometimes fitting better); every solution within `cost_slack` of the best is kept and the chain picks,
by dynamic programming, the sequence that agrees best with the skip pairs (i, i+2). Pair rotations
are chained into camera-to-world rotations; a pair without a rotation splits the chain and the
longest run is kept (`longest_chain`).

The camera centre is not estimated: the stage labels the direction with the rest convention
(docs/interface.md §3) and flags it (`direction_valid` false).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from mimicam.datasets.geometry import rotation_log


class Candidate(NamedTuple):
    """One relative-motion hypothesis of a frame pair: x_j = R x_i (+ t)."""

    R: np.ndarray      # (3, 3) cam_j from cam_i
    t: np.ndarray | None  # (3,) unit translation (essential model), None for a pure rotation
    cost: float        # truncated error sum (px) of the model over all tracks
    n_inliers: int
    model: str         # "rotation" | "essential"


@dataclass
class RotationResult:
    R_c2w: np.ndarray        # (T, 3, 3) chained camera-to-world rotations (identity outside `valid`)
    valid: np.ndarray        # (T,) bool: the frames [a, b) of the longest chain
    pair_ok: np.ndarray      # (T-1,) bool: the pair (i, i+1) gave a rotation
    n_tracks: np.ndarray     # (T-1,) tracks that passed the forward-backward check
    n_inliers: np.ndarray    # (T-1,) inliers of the chosen hypothesis
    model: np.ndarray        # (T-1,) str: "rotation", "essential" or "" (failed)
    seconds: float
    reasons: list = field(default_factory=list)  # why pairs failed (first few)


# ---------------------------------------------------------------------------------- geometry

def bearings(p: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Unit bearing vectors (N, 3) of pixels (N, 2)."""
    x = np.c_[(p[:, 0] - K[0, 2]) / K[0, 0], (p[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(p))]
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R (3, 3) minimising Σ |b - R a|² over vectors a, b (N, 3): the nearest rotation
    (SVD, det +1) to Σ b aᵀ. Batched: a, b (M, N, 3) → (M, 3, 3)."""
    M = np.einsum("...ki,...kj->...ij", b, a)
    U, _, Vt = np.linalg.svd(M)
    D = np.broadcast_to(np.eye(3), M.shape).copy()
    D[..., 2, 2] = np.sign(np.linalg.det(U @ Vt))
    return U @ D @ Vt


def angle_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) of matrices (..., 3, 3)."""
    return np.degrees(np.linalg.norm(rotation_log(R), axis=-1))


def rotation_ransac(b1: np.ndarray, b2: np.ndarray, thresh_rad: float, iters: int = 300,
                    rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pure rotation b2 ≈ R b1 of unit bearing pairs (N, 3): 2-point RANSAC (angle between R b1 and b2
    below `thresh_rad`), then Kabsch on the inliers, iterated. Returns (R, inlier mask)."""
    rng = rng or np.random.default_rng(0)
    cos_t = np.cos(thresh_rad)
    idx = rng.integers(0, len(b1), (iters, 2))
    idx = idx[idx[:, 0] != idx[:, 1]]
    Rs = kabsch(b1[idx], b2[idx])                                      # (M, 3, 3)
    score = (np.einsum("mij,nj,ni->mn", Rs, b1, b2) > cos_t).sum(1)    # (M,) inliers per hypothesis
    R = Rs[int(np.argmax(score))]
    inl = np.einsum("ij,nj,ni->n", R, b1, b2) > cos_t
    for _ in range(4):
        if inl.sum() < 3:
            break
        R = kabsch(b1[inl], b2[inl])
        new = np.einsum("ij,nj,ni->n", R, b1, b2) > cos_t
        if (new == inl).all():
            break
        inl = new
    return R, inl


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def sampson(R: np.ndarray, t: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distances (N,) (normalised image units) of points x1, x2 (N, 3, z = 1) to E = [t]x R."""
    E = _skew(t / np.linalg.norm(t)) @ R
    Ex1, Etx2 = x1 @ E.T, x2 @ E
    num = np.einsum("ni,ni->n", x2, Ex1)
    den = Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-18))


def _cheiral(R: np.ndarray, t: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> int:
    """Tracks triangulated in front of both cameras for the motion x2 ~ R x1 + t."""
    Rx1 = x1 @ R.T
    c = np.cross(x2, Rx1)
    lam1 = -np.einsum("ni,ni->n", np.cross(x2, t), c) / np.maximum(np.einsum("ni,ni->n", c, c), 1e-18)
    z2 = lam1 * Rx1[:, 2] + t[2]
    return int(((lam1 > 0) & (z2 > 0)).sum())


def refine_essential(R: np.ndarray, t: np.ndarray, x1: np.ndarray, x2: np.ndarray, scale: float):
    """(R, t) minimising the robust (Huber at `scale`) Sampson error of points x1, x2 (N, 3), |t| = 1."""
    from scipy.optimize import least_squares

    from mimicam.datasets.geometry import rotation_exp

    t = np.asarray(t, float) / np.linalg.norm(t)
    e1 = np.cross(t, [1.0, 0.0, 0.0] if abs(t[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(t, e1)

    def pose(p):
        tt = t + p[3] * e1 + p[4] * e2
        return rotation_exp(p[:3]) @ R, tt / np.linalg.norm(tt)

    sol = least_squares(lambda p: sampson(*pose(p), x1, x2), np.zeros(5), loss="huber", f_scale=scale,
                        max_nfev=50)
    return pose(sol.x)


# ---------------------------------------------------------------------------------- one pair

def subject_mask(W: int, H: int, box: np.ndarray | None, margin: float = 0.25) -> np.ndarray:
    """uint8 (H, W) feature mask: 0 inside the subject box (x, y, w, h) grown by `margin` per side."""
    m = np.full((H, W), 255, np.uint8)
    if box is not None:
        x, y, w, h = (float(v) for v in box)
        if w > 0 and h > 0:
            x0, y0 = int(max(0, x - margin * w)), int(max(0, y - margin * h))
            x1, y1 = int(min(W, x + w * (1 + margin))), int(min(H, y + h * (1 + margin)))
            m[y0:y1, x0:x1] = 0
    return m


def track(g1: np.ndarray, g2: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None,
          R_pred: np.ndarray | None = None, max_corners: int = 1000, fb_max_px: float = 1.0,
          want: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """Corners of grey frame g1 tracked into g2: pixel pairs (N, 2), (N, 2) that pass the
    forward-backward check. `R_pred` (cam2 from cam1) predicts the tracks (tried first; without the
    prediction again when fewer than `want` tracks come back)."""
    import cv2

    H, W = g1.shape[:2]
    p1 = cv2.goodFeaturesToTrack(g1, max_corners, 0.005, max(3.0, W / 120.0), mask=mask, blockSize=7)
    if p1 is None:
        return np.zeros((0, 2)), np.zeros((0, 2))
    p1 = p1.reshape(-1, 2).astype(np.float32)
    lk = {"winSize": (21, 21), "maxLevel": 4, "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
    best = (p1[:0], p1[:0])
    for Rp in ([R_pred, None] if R_pred is not None else [None]):
        if Rp is not None:
            q = np.c_[p1, np.ones(len(p1))] @ (K @ Rp @ np.linalg.inv(K)).T
            init = (q[:, :2] / q[:, 2:3]).astype(np.float32)
            p2, st, _ = cv2.calcOpticalFlowPyrLK(g1, g2, p1, init, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
        else:
            p2, st, _ = cv2.calcOpticalFlowPyrLK(g1, g2, p1, None, **lk)
        pb, stb, _ = cv2.calcOpticalFlowPyrLK(g2, g1, p2, p1.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
        ok = st.ravel().astype(bool) & stb.ravel().astype(bool) & (np.linalg.norm(pb - p1, axis=1) < fb_max_px)
        ok &= (p2[:, 0] >= 0) & (p2[:, 0] < W) & (p2[:, 1] >= 0) & (p2[:, 1] < H)
        if ok.sum() > len(best[0]):
            best = (p1[ok], p2[ok])
        if len(best[0]) >= want:
            break
    return best[0].astype(float), best[1].astype(float)


def pair_candidates(a: np.ndarray, b: np.ndarray, K: np.ndarray, guess: Candidate | None = None,
                    ransac_px: float = 1.0, min_inliers: int = 30, essential_ratio: float = 1.25,
                    cost_slack: float = 1.5, rng: np.random.Generator | None = None) -> list[Candidate]:
    """Motion hypotheses of tracked pixel pairs a → b (N, 2), best first; [] when the pair fails.

    The pure rotation alone when the essential matrix has at most `essential_ratio` times its
    inliers (both at `ransac_px`), else every refined essential solution whose cost is within
    `cost_slack` of the best (at most 3)."""
    import cv2

    if len(a) < min_inliers:
        return []
    f = 0.5 * (K[0, 0] + K[1, 1])
    thr = ransac_px / f
    b1, b2 = bearings(a, K), bearings(b, K)
    R, inl = rotation_ransac(b1, b2, thr, rng=rng)
    ang = np.arccos(np.clip(np.einsum("ij,nj,ni->n", R, b1, b2), -1.0, 1.0))
    rot = Candidate(R, None, float(np.minimum(ang, thr).sum() * f), int(inl.sum()), "rotation")
    x1, x2 = b1 / b1[:, 2:3], b2 / b2[:, 2:3]
    starts = []
    E, _ = cv2.findEssentialMat(a, b, K, method=cv2.RANSAC, prob=0.999, threshold=ransac_px)
    for k in range(0 if E is None else E.shape[0] // 3):  # 5-point RANSAC may return several
        R1, R2, t = cv2.decomposeEssentialMat(E[3 * k:3 * k + 3])
        starts += [(Ri, s * t.ravel()) for Ri in (R1, R2) for s in (1.0, -1.0)]
    Hm, _ = cv2.findHomography(a, b, cv2.RANSAC, ransac_px)
    if Hm is not None:
        _, Rs, ts, _ = cv2.decomposeHomographyMat(Hm, K)
        starts += [(Ri, ti.ravel()) for Ri, ti in zip(Rs, ts) if np.linalg.norm(ti) > 1e-9]
    if guess is not None and guess.t is not None:
        starts.append((guess.R, guess.t))
    ess: list[Candidate] = []
    for Rs0, ts0 in starts:
        ts0 = ts0 / np.linalg.norm(ts0)
        if _cheiral(Rs0, ts0, x1, x2) < 0.5 * len(x1):  # the four-fold E ambiguity, mirrored poses
            continue
        Rr, tr = refine_essential(Rs0, ts0, x1, x2, thr)
        r = sampson(Rr, tr, x1, x2)
        if _cheiral(Rr, tr, x1, x2) < 0.5 * len(x1):
            continue
        c = Candidate(Rr, tr, float(np.minimum(r, thr).sum() * f), int((r < thr).sum()), "essential")
        if all(angle_deg(c.R @ e.R.T) > 0.3 for e in ess):
            ess.append(c)
        else:  # the same solution: keep the better fit
            k = int(np.argmin([angle_deg(c.R @ e.R.T) for e in ess]))
            if c.cost < ess[k].cost:
                ess[k] = c
    ess.sort(key=lambda c: c.cost)
    if ess and ess[0].n_inliers > essential_ratio * max(rot.n_inliers, 1) and ess[0].n_inliers >= min_inliers:
        return [c for c in ess if c.cost <= cost_slack * ess[0].cost][:3]
    return [rot] if rot.n_inliers >= min_inliers else []


# ---------------------------------------------------------------------------------- a clip

def clip_parallax(images, K: np.ndarray, boxes: np.ndarray | None = None, stride: int = 4,
                  box_margin: float = 0.25, max_corners: int = 600, fb_max_px: float = 1.0,
                  min_tracks: int = 30, seed: int = 0) -> np.ndarray:
    """Parallax (rad) of the frame pairs (s, s + stride), s = 0, stride, 2·stride, … and T − 1 − stride
    (the last frames too): corners of frame s (subject masked) tracked frame by frame to s + stride
    (forward-backward checked at every step), the best pure rotation fitted (2-point RANSAC at 3 px),
    and the median angle between the rotated and the observed bearings of all tracks. A camera that
    only rotates leaves the tracking noise (measured 0.0013–0.0016 rad at 320x240, ~0.3 px); the five
    rendered styles leave 0.04–0.33. NaN for a pair with fewer than `min_tracks` tracks (e.g. a fast
    turn). Frames: grey or BGR uint8 arrays."""
    import cv2

    K = np.asarray(K, float)
    grey = [im if im.ndim == 2 else cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in images]
    rng = np.random.default_rng(seed)
    f = 0.5 * (K[0, 0] + K[1, 1])
    lk = {"winSize": (21, 21), "maxLevel": 4, "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
    out = []
    n = len(grey)
    starts = sorted(set(range(0, n - stride, stride)) | ({n - 1 - stride} if n > stride else set()))
    for s in starts:
        H, W = grey[s].shape[:2]
        m = subject_mask(W, H, None if boxes is None else boxes[s], box_margin)
        p0 = cv2.goodFeaturesToTrack(grey[s], max_corners, 0.005, max(3.0, W / 120.0), mask=m, blockSize=7)
        if p0 is None or len(p0) < min_tracks:
            out.append(np.nan)
            continue
        p0 = p0.reshape(-1, 2).astype(np.float32)
        p = p0.copy()
        for k in range(s, s + stride):
            if len(p) < min_tracks:  # every track lost (OpenCV returns None for an empty point set)
                break
            q, st, _ = cv2.calcOpticalFlowPyrLK(grey[k], grey[k + 1], p, None, **lk)
            qb, stb, _ = cv2.calcOpticalFlowPyrLK(grey[k + 1], grey[k], q, p.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                                  **lk)
            ok = st.ravel().astype(bool) & stb.ravel().astype(bool) & (np.linalg.norm(qb - p, axis=1) < fb_max_px)
            ok &= (q[:, 0] >= 0) & (q[:, 0] < W) & (q[:, 1] >= 0) & (q[:, 1] < H)
            p0, p = p0[ok], q[ok]
        if len(p0) < min_tracks:
            out.append(np.nan)
            continue
        b1, b2 = bearings(p0.astype(float), K), bearings(p.astype(float), K)
        R, _ = rotation_ransac(b1, b2, 3.0 / f, rng=rng)
        out.append(float(np.median(np.arccos(np.clip(np.einsum("ij,nj,ni->n", R, b1, b2), -1.0, 1.0)))))
    return np.array(out, float)


def longest_chain(pair_ok: np.ndarray) -> tuple[int, int]:
    """Frames [a, b) of the longest run of consecutive good pairs (one frame when there is none)."""
    ok = np.concatenate([[False], np.asarray(pair_ok, bool), [False]])
    d = np.diff(ok.astype(np.int8))
    runs = list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))
    if not runs:
        return 0, 1
    s, e = max(runs, key=lambda r: (r[1] - r[0], -r[0]))
    return int(s), int(e) + 1  # pairs [s, e) link the frames s .. e


def choose_chain(cands: list[list[Candidate]], skips: list[list[Candidate]], cap_deg: float = 5.0,
                 cost_weight_deg: float = 2.0) -> list[int]:
    """Index of the hypothesis kept for each consecutive pair: dynamic programming over the chain,
    minimising Σ min(angle between the skip pair's rotation (i, i+2) and the composed R_{i+1} R_i,
    `cap_deg`) + `cost_weight_deg` · (cost / best cost − 1) per pair. A pair without hypotheses, or
    without a skip pair, adds no consistency term (-1 for a failed pair)."""
    n = len(cands)
    out = [-1] * n
    unary = [np.array([cost_weight_deg * (c.cost / max(cs[0].cost, 1e-9) - 1.0) for c in cs]) for cs in cands]
    i = 0
    while i < n:
        if not cands[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and cands[j + 1]:
            j += 1
        # run of pairs i..j, all with hypotheses
        acc = [unary[i]]
        back = []
        for k in range(i + 1, j + 1):
            pw = np.zeros((len(cands[k - 1]), len(cands[k])))
            if skips[k - 1]:
                for p, cp in enumerate(cands[k - 1]):
                    for q, cq in enumerate(cands[k]):
                        comp = cq.R @ cp.R
                        pw[p, q] = min(min(float(angle_deg(s.R @ comp.T)) for s in skips[k - 1]), cap_deg)
            tot = acc[-1][:, None] + pw
            back.append(np.argmin(tot, axis=0))
            acc.append(tot.min(axis=0) + unary[k])
        sel = int(np.argmin(acc[-1]))
        for k in range(j, i - 1, -1):
            out[k] = sel
            if k > i:
                sel = int(back[k - i - 1][sel])
        i = j + 1
    return out


def estimate_rotations(images, K: np.ndarray, boxes: np.ndarray | None = None, box_margin: float = 0.25,
                       max_corners: int = 1000, ransac_px: float = 1.0, fb_max_px: float = 1.0,
                       min_inliers: int = 30, essential_ratio: float = 1.25, cost_slack: float = 1.5,
                       skip_pairs: bool = True, seed: int = 0) -> RotationResult:
    """Chained camera-to-world rotations of a clip's frames `images` (a sequence of (H, W) grey or
    (H, W, 3) BGR uint8 arrays, in time order) with intrinsics K; `boxes` (T, 4) xywh: the subject,
    masked out of the corners. Frame a of the kept chain [a, b) has the identity."""
    import cv2

    t0 = time.perf_counter()
    K = np.asarray(K, float)
    grey = [im if im.ndim == 2 else cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in images]
    T = len(grey)
    n = max(T - 1, 0)
    rng = np.random.default_rng(seed)
    masks = [subject_mask(g.shape[1], g.shape[0], None if boxes is None else boxes[i], box_margin)
             for i, g in enumerate(grey)]
    kw = {"ransac_px": ransac_px, "min_inliers": min_inliers, "essential_ratio": essential_ratio,
          "cost_slack": cost_slack, "rng": rng}
    cands: list[list[Candidate]] = []
    n_tracks = np.zeros(n, np.int64)
    reasons: list[str] = []
    prev: Candidate | None = None
    for i in range(n):
        a, b = track(grey[i], grey[i + 1], K, masks[i], None if prev is None else prev.R, max_corners, fb_max_px)
        n_tracks[i] = len(a)
        c = pair_candidates(a, b, K, prev, **kw)
        cands.append(c)
        if not c and len(reasons) < 5:
            reasons.append(f"frames {i}-{i + 1}: {len(a)} tracks, fewer than {min_inliers} fit a motion")
        prev = c[0] if c else None
    skips: list[list[Candidate]] = [[] for _ in range(max(n - 1, 0))]
    if skip_pairs:
        for i in range(n - 1):
            if len(cands[i]) * len(cands[i + 1]) > 1:  # only where the choice is ambiguous
                pred = cands[i + 1][0].R @ cands[i][0].R
                a, b = track(grey[i], grey[i + 2], K, masks[i], pred, max_corners, fb_max_px)
                skips[i] = pair_candidates(a, b, K, None, **kw)
    pick = choose_chain(cands, skips)
    pair_ok = np.array([p >= 0 for p in pick], bool)
    chosen = [cands[i][p] if p >= 0 else None for i, p in enumerate(pick)]
    a, b = longest_chain(pair_ok)
    R = np.tile(np.eye(3), (T, 1, 1))
    for i in range(a, b - 1):
        R[i + 1] = R[i] @ chosen[i].R.T  # x_{i+1} = R_rel x_i and x = R_c2wᵀ (X - c) → R_{i+1} = R_i R_relᵀ
    valid = np.zeros(T, bool)
    valid[a:b] = True
    n_inl = np.array([c.n_inliers if c else 0 for c in chosen], np.int64)
    model = np.array([c.model if c else "" for c in chosen], dtype="<U9")
    return RotationResult(R, valid, pair_ok, n_tracks, n_inl, model, time.perf_counter() - t0, reasons)


# ---------------------------------------------------------------------------------- poses

def align_rotations(R_src: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """The world rotation Rs (3, 3) with R_ref ≈ Rs R_src over frames (N, 3, 3) (chordal mean)."""
    M = np.einsum("nij,nkj->ik", np.asarray(R_ref, float), np.asarray(R_src, float))
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def camera_centres_from_subject(R_c2w: np.ndarray, keypoints3d: np.ndarray, keypoints2d: np.ndarray,
                                confidence: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera centres (T, 3) from known orientations and world keypoints (T, 13, 3) seen at pixels
    (T, 13, 2): per frame the least-squares point whose rays through the keypoints of confidence > 0
    pass through them ((I − d dᵀ)(X − c) = 0 per keypoint, d the unit world ray). NaN where fewer
    than 3 keypoints are seen. Only for the shot of synthetic clips (world keypoints) on the
    rotation-only path."""
    R = np.asarray(R_c2w, float)
    out = np.full((len(R), 3), np.nan)
    for i in range(len(R)):
        ok = np.asarray(confidence[i]) > 0
        if ok.sum() < 3:
            continue
        d = bearings(np.asarray(keypoints2d[i], float)[ok], K) @ R[i].T  # (n, 3) world rays
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]               # (n, 3, 3)
        A = P.sum(0)
        if np.linalg.cond(A) < 1e8:
            out[i] = np.linalg.solve(A, np.einsum("nij,nj->i", P, np.asarray(keypoints3d[i], float)[ok]))
    return out
