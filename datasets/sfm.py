"""Per-clip structure from motion with pycolmap (CPU), and the pose post-processing of stage 4.

`run_sfm` reconstructs the ingested frames of one clip with a known pinhole K (one shared camera),
sequential matching and GLOMAP global mapping (default) or colmap's incremental mapping seeded from
an essential-matrix initial pair (`incremental_mapping`: colmap's own seed takes the wrong homography
solution on ground-plane views), keeps the model that registers the most frames (a spurious second
model is common), and returns camera-to-world poses (docs/interface.md §1).
`fill_gaps` interpolates short unregistered gaps and cuts the clip to its longest valid run;
`umeyama` similarity-aligns an SfM trajectory to GT camera centres.
"""

from __future__ import annotations

import itertools
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mimicam.datasets.geometry import rotation_exp, rotation_log
from mimicam.datasets.labels import REST_EPS, camera_motion_labels, shot_features, velocity_direction
from mimicam.datasets.pipeline import ClipRef, ClipRejected, Stage, atomic_save_npz, load_npz
from mimicam.datasets.rotation import (
    align_rotations,
    camera_centres_from_subject,
    clip_parallax,
    estimate_rotations,
)

POSE_SOURCES = ("sfm", "gt", "rotation_only")


class SfMError(Exception):
    """Structure from motion could not produce a usable model; the message names the folder."""


@dataclass
class SfMResult:
    R_c2w: np.ndarray        # (T, 3, 3) camera-to-world, identity where not registered
    t_c2w: np.ndarray        # (T, 3) camera centres, zero where not registered
    registered: np.ndarray   # (T,) bool
    n_points: int
    reproj_error: float      # mean reprojection error (px) of the kept model
    n_models: int
    seconds: dict            # extract / match / map / total
    median_depth: float = float("nan")  # median depth of the model's points over registered frames
    points: np.ndarray | None = None    # (N, 3) a subsample of the model's 3D points (world)
    camera_params: np.ndarray | None = None  # the kept model's camera (colmap order, e.g. f, cx, cy, k)


def run_sfm(image_dir: Path, image_names: list[str], K: np.ndarray, image_size: tuple[int, int],
            overlap: int = 6, max_image_size: int = 1024, max_num_features: int = 4096,
            first_octave: int = 0, ransac_max_error: float = 1.0, max_H_inlier_ratio: float = 1.0,
            quadratic_overlap: bool = False, init_min_tri_angle: float = 16.0, num_threads: int = -1,
            refine_focal: bool = False, seed: int = 0, quiet: bool = True, work_dir: Path | None = None,
            subject_boxes: np.ndarray | None = None, box_margin: float = 0.25,
            init_pair: tuple[int, int] | None = None, mapper: str = "global",
            lens_k1: float | None = None) -> SfMResult:
    """Incremental SfM of the frames `image_names` (in time order) in `image_dir` with intrinsics K.

    `subject_boxes` (T, 4) xywh: the moving subject is masked out of feature extraction (its box
    grown by `box_margin` per side); features on it move with the camera, not with the scene.
    `lens_k1`: a SIMPLE_RADIAL camera starting from this k1, refined by bundle adjustment
    (`datasets/lens.py`; the result's `camera_params` hold it); None: PINHOLE.
    """
    import pycolmap

    if quiet:
        pycolmap.logging.minloglevel = 2  # colmap logs every image at INFO level
    image_dir = Path(image_dir)
    missing = [n for n in image_names if not (image_dir / n).exists()]
    if missing:
        raise SfMError(f"{image_dir}: {len(missing)} frames missing (first: {missing[0]})")
    W, H = int(image_size[0]), int(image_size[1])
    tmp = Path(tempfile.mkdtemp(prefix="sfm_", dir=work_dir))
    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        db = tmp / "database.db"
        reader = pycolmap.ImageReaderOptions()
        if lens_k1 is None:
            reader.camera_model = "PINHOLE"
            params = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        else:  # square pixels: the fit's rounding leaves fx, fy a hair apart
            reader.camera_model = "SIMPLE_RADIAL"
            params = (0.5 * (K[0, 0] + K[1, 1]), K[0, 2], K[1, 2], lens_k1)
        reader.camera_params = ",".join(str(float(x)) for x in params)
        if subject_boxes is not None:
            reader.mask_path = str(_write_masks(tmp / "masks", image_names, subject_boxes, W, H, box_margin))
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.max_image_size = max_image_size
        extraction.num_threads = num_threads
        extraction.sift.max_num_features = max_num_features
        extraction.sift.first_octave = first_octave  # -1 upsamples 2x: more matches on fine texture, ~5x slower
        pycolmap.extract_features(db, image_dir, image_names=list(image_names),
                                  camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                  extraction_options=extraction, device=pycolmap.Device.cpu)
        secs["extract"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = overlap
        pairing.quadratic_overlap = quadratic_overlap
        pairing.num_threads = num_threads
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = num_threads
        verify = pycolmap.TwoViewGeometryOptions()
        # aerial views are dominated by the ground plane: with colmap's defaults (4 px, H ratio 0.8)
        # pairs get classified PLANAR, the homography decomposition picks the wrong translation sign
        # and the mapper explains forward motion by rotation (measured: dolly and fly-through clips
        # with 80-90 deg direction errors). 1 px and ratio 1.0 keep every pair CALIBRATED (E-based).
        verify.ransac.max_error = ransac_max_error
        verify.max_H_inlier_ratio = max_H_inlier_ratio
        verify.ransac.random_seed = seed  # colmap's default (-1) seeds from the clock: builds would differ
        pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing,
                                  verification_options=verify, device=pycolmap.Device.cpu)
        secs["match"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        (tmp / "sparse").mkdir()
        if mapper == "global":  # GLOMAP: rotation averaging + global positioning, no initial pair
            gopts = pycolmap.GlobalPipelineOptions()
            gopts.num_threads = num_threads
            gopts.random_seed = seed
            ba = gopts.mapper.bundle_adjustment
            ba.refine_focal_length = refine_focal  # K is known: GLOMAP refines it by default
            ba.refine_extra_params = lens_k1 is not None
            models = pycolmap.global_mapping(db, image_dir, tmp / "sparse", options=gopts)
        elif mapper == "incremental":
            opts = pycolmap.IncrementalPipelineOptions()
            opts.num_threads = num_threads
            opts.random_seed = seed
            opts.mapper.init_min_tri_angle = init_min_tri_angle
            if init_pair is not None:  # frame indices → database image ids (1-based, in name order)
                opts.init_image_id1, opts.init_image_id2 = int(init_pair[0]) + 1, int(init_pair[1]) + 1
            opts.ba_refine_focal_length = refine_focal
            opts.ba_refine_principal_point = False
            opts.ba_refine_extra_params = lens_k1 is not None
            # colmap's own initial-pair geometry takes the wrong homography solution on aerial
            # (ground-plane) pairs: seed from an essential-matrix pose instead (incremental_mapping)
            models = incremental_mapping(db, image_dir, options=opts)
        else:
            raise ValueError(f"mapper must be 'incremental' or 'global', got {mapper!r}")
        secs["map"] = time.perf_counter() - t2
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    secs["total"] = time.perf_counter() - t0
    T = len(image_names)
    R = np.tile(np.eye(3), (T, 1, 1))
    t = np.zeros((T, 3))
    reg = np.zeros(T, bool)
    if not models:
        return SfMResult(R, t, reg, 0, float("nan"), 0, secs)
    best = max(models.values(), key=lambda r: r.num_reg_images())
    index = {n: i for i, n in enumerate(image_names)}
    for image in best.images.values():
        if not image.has_pose or image.name not in index:
            continue
        i = index[image.name]
        cfw = image.cam_from_world()  # world-to-camera: x_c = R_cw X + t_cw
        R_cw = np.asarray(cfw.rotation.matrix())
        t_cw = np.asarray(cfw.translation)
        R[i] = R_cw.T
        t[i] = -R_cw.T @ t_cw
        reg[i] = True
    depth = float("nan")
    pts = np.array([p.xyz for p in best.points3D.values()]) if best.num_points3D() else np.zeros((0, 3))
    if len(pts) and reg.any():
        sub = pts[:: max(1, len(pts) // 2000)]  # (N, 3) a few thousand points are plenty
        z = np.einsum("tnk,tk->tn", sub[None] - t[reg][:, None], R[reg][:, :, 2])  # (n_reg, N) depths
        depth = float(np.median(z[z > 0])) if (z > 0).any() else float("nan")
    cam = np.asarray(next(iter(best.cameras.values())).params, float)
    return SfMResult(R, t, reg, int(best.num_points3D()), float(best.compute_mean_reprojection_error()),
                     len(models), secs, depth, pts[:: max(1, len(pts) // 5000)] if len(pts) else None, cam)


@dataclass
class LensEstimate:
    """k1 of the clip's lens from `estimate_radial` (None when SfM registered too few frames)."""

    k1: float | None
    n_frames: int
    n_registered: int
    reproj_error: float
    seconds: float
    reason: str = ""


def estimate_radial(image_dir: Path, image_names: list[str], K: np.ndarray, image_size: tuple[int, int],
                    max_frames: int = 60, min_registered: int = 8, **sfm_options) -> LensEstimate:
    """Radial distortion k1 (`datasets/lens.py`) of the frames `image_names` (time order): `run_sfm`
    with a SIMPLE_RADIAL camera (focal and principal point from K, k1 from 0, refined in bundle
    adjustment) on at most `max_frames` consecutive frames from the middle of the clip (every other
    frame instead registered 10-15 of 24 frames of fast clips and put k1 0.04 off, bench_sfm.py --lens)."""
    a = max(0, (len(image_names) - max_frames) // 2)
    names = list(image_names[a:a + max_frames])
    try:
        res = run_sfm(image_dir, names, K, image_size, lens_k1=0.0, **sfm_options)
    except SfMError as e:
        return LensEstimate(None, len(names), 0, float("nan"), 0.0, str(e))
    n_reg = int(res.registered.sum())
    if n_reg < min_registered or res.camera_params is None:
        return LensEstimate(None, len(names), n_reg, res.reproj_error, res.seconds["total"],
                            f"SfM registered {n_reg} of {len(names)} frames (< {min_registered}) in {image_dir}")
    return LensEstimate(float(res.camera_params[3]), len(names), n_reg, res.reproj_error, res.seconds["total"])


def _write_masks(folder: Path, names: list[str], boxes: np.ndarray, W: int, H: int, margin: float) -> Path:
    """colmap feature masks `<name>.png`: 0 (no features) inside the grown subject box, 255 elsewhere."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    for name, (x, y, w, h) in zip(names, np.asarray(boxes, float)):
        m = np.full((H, W), 255, np.uint8)
        if w > 0 and h > 0:
            x0, y0 = int(max(0, x - margin * w)), int(max(0, y - margin * h))
            x1, y1 = int(min(W, x + w * (1 + margin))), int(min(H, y + h * (1 + margin)))
            m[y0:y1, x0:x1] = 0
        cv2.imwrite(str(folder / f"{name}.png"), m)
    return folder


def runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [start, end) where `mask` is true."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def fill_gaps(registered: np.ndarray, max_gap: int = 2, min_frames: int = 8):
    """Decide which frames are valid from a registration mask.

    Gaps of at most `max_gap` unregistered frames between registered ones are interpolated; a longer
    gap (or unregistered frames at the ends) splits the clip, and the longest valid run is kept.
    Returns (valid (T,) bool, keep (start, end) or None, reason str). keep is None when the longest
    run is shorter than `min_frames`; then `reason` says why.
    """
    reg = np.asarray(registered, bool)
    T = reg.size
    valid = reg.copy()
    idx = np.flatnonzero(reg)
    for a, b in itertools.pairwise(idx):
        if 1 < b - a <= max_gap + 1:
            valid[a + 1:b] = True
    runs = runs_of(valid)
    if not runs:
        return valid, None, f"SfM registered 0 of {T} frames"
    start, end = max(runs, key=lambda r: (r[1] - r[0], -r[0]))
    if end - start < min_frames:
        return valid, None, (f"SfM registered {int(reg.sum())} of {T} frames; longest valid run "
                             f"{end - start} < min_frames {min_frames} (max_gap {max_gap})")
    return valid, (int(start), int(end)), ""


def interpolate_poses(R_c2w: np.ndarray, t_c2w: np.ndarray, registered: np.ndarray, valid: np.ndarray):
    """Fill valid-but-unregistered frames: slerp rotation and lerp centre between registered neighbours."""
    R = np.array(R_c2w, float)
    t = np.array(t_c2w, float)
    reg = np.asarray(registered, bool)
    idx = np.flatnonzero(reg)
    for i in np.flatnonzero(np.asarray(valid, bool) & ~reg):
        a = idx[idx < i].max()
        b = idx[idx > i].min()
        s = (i - a) / (b - a)
        R[i] = R[a] @ rotation_exp(s * rotation_log(R[a].T @ R[b]))
        t[i] = (1 - s) * t[a] + s * t[b]
    return R, t


def umeyama(src: np.ndarray, dst: np.ndarray):
    """Similarity (s, R, t) minimising ||dst - (s R src + t)||² over points (N, 3)."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if len(src) < 3:
        raise SfMError(f"similarity alignment needs >= 3 points, got {len(src)}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    Rs = U @ D @ Vt
    var = (xs ** 2).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / max(var, 1e-12))
    return s, Rs, mu_d - s * Rs @ mu_s


def align_to_reference(R_src: np.ndarray, t_src: np.ndarray, R_ref: np.ndarray, t_ref: np.ndarray):
    """Similarity (s, Rs, ts) taking SfM poses (N poses) onto reference poses.

    The rotation comes from the camera orientations (R_ref ≈ Rs R_src), which stays defined when the
    camera centres are collinear (a follow or fly-by shot, where Umeyama on centres alone cannot fix
    the roll about the path); scale and translation then follow from the centres by least squares.
    """
    M = np.einsum("nij,nkj->ik", np.asarray(R_ref, float), np.asarray(R_src, float))  # sum R_ref R_src^T
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    Rs = U @ D @ Vt
    src = (Rs @ np.asarray(t_src, float).T).T
    ref = np.asarray(t_ref, float)
    xs, xr = src - src.mean(0), ref - ref.mean(0)
    s = float((xs * xr).sum() / max((xs ** 2).sum(), 1e-12))
    return s, Rs, ref.mean(0) - s * src.mean(0)


def apply_similarity(s: float, Rs: np.ndarray, ts: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray):
    """Move camera-to-world poses into the frame x' = s Rs x + ts."""
    return Rs @ R_c2w, (s * (Rs @ np.asarray(t_c2w).T)).T + ts


def ground_normal(points: np.ndarray, centres: np.ndarray, keep: float = 0.7) -> np.ndarray | None:
    """Up direction (3,) from the dominant plane of the SfM points, oriented towards the cameras.

    Aerial footage sees mostly the ground: the normal of a trimmed least-squares plane through the
    points (the 70% nearest to a first fit) is gravity. None with fewer than 50 points.
    """
    P = np.asarray(points, float)
    if P is None or len(P) < 50:
        return None
    sel = P
    for _ in range(2):
        c = np.median(sel, axis=0)
        _, _, Vt = np.linalg.svd(sel - c, full_matrices=False)
        n = Vt[2]
        r = np.abs((P - c) @ n)
        sel = P[r <= np.quantile(r, keep)]
    if np.mean((np.asarray(centres, float) - c) @ n) < 0:
        n = -n
    return n / np.linalg.norm(n)


def subject_up(R_c2w: np.ndarray, keypoints3d_cam: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
    """Up direction (3,) in the SfM frame from a camera-axes 3D pose: the mean feet → head direction.

    A filmed person stands upright on average, so their body axis is gravity, whatever the pitch of
    the camera. None when no frame is usable.
    """
    kp = np.asarray(keypoints3d_cam, float)
    axis_c = kp[:, 0] - 0.5 * (kp[:, 11] + kp[:, 12])  # (T, 3) head - mid-feet, camera axes
    n = np.linalg.norm(axis_c, axis=1)
    ok = np.asarray(mask, bool) & (n > 1e-6)
    if not ok.any():
        return None
    up = np.einsum("tij,tj->ti", np.asarray(R_c2w)[ok], axis_c[ok] / n[ok, None]).mean(0)
    return up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-6 else None


def gravity_align(R_c2w: np.ndarray, t_c2w: np.ndarray, mask: np.ndarray, up: np.ndarray | None = None):
    """Rotate an SfM frame (no gravity known) so that `up` becomes world +z.

    `up` defaults to the mean camera "up" (-y axis), right only for level cameras; for aerial clips
    pass the ground normal (`ground_normal`): a camera pitched down by p has its -y axis p away from
    gravity. Returns the rotated (R_c2w, t_c2w) and the rotation applied.
    """
    if up is None:
        up = -np.asarray(R_c2w)[np.asarray(mask, bool)][:, :, 1].mean(0)
    up = np.asarray(up, float) / max(np.linalg.norm(up), 1e-12)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up, z)
    s, c = np.linalg.norm(axis), float(up @ z)
    if s < 1e-9:
        Rg = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        Rg = rotation_exp(axis / s * np.arctan2(s, c))
    return Rg @ R_c2w, (Rg @ np.asarray(t_c2w).T).T, Rg


def frame3d_is_camera(per: dict[str, np.ndarray]) -> bool:
    return str(per["keypoints3d_frame"]) == "camera"


class CameraStage(Stage):
    """Stage 4: camera poses (pycolmap SfM, rotation-only fallback, or GT for quick synthetic builds),
    labels and shot.

    Output `stages/camera/<clip_id>.npz` (docs/interface.md §3). Frames SfM cannot register are
    interpolated when the gap is ≤ `max_gap` frames; a longer gap cuts the clip to its longest valid
    run, and a run shorter than `min_frames` rejects the clip with the registered count, unless the
    rotation-only fallback (`rotation_fallback`, datasets/rotation.py) labels it: ω from chained
    frame-to-frame rotations, the direction unknown (rest convention, `direction_valid` false),
    `pose_source` "rotation_only". The fallback is taken (1) before SfM when the clip's tracks show no
    usable baseline: the parallax of frame pairs `parallax_stride` apart (`rotation.clip_parallax`) is
    below `max_parallax` in at least `parallax_fraction` of them (GLOMAP registers such clips with
    invented translations: a rendered pan gave 16/16 frames and 0.038 rad/s ω error), or (2) when SfM
    fails or its longest valid run is shorter than `min_frames`.
    """

    name = "camera"

    def __init__(self, pose_source: str = "sfm", max_gap: int = 2, min_frames: int = 12,
                 overlap: int = 6, max_num_features: int = 4096, max_image_size: int = 1024,
                 first_octave: int = 0, ransac_max_error: float = 1.0, max_H_inlier_ratio: float = 1.0,
                 mapper: str = "global", mask_subject: bool = False, num_threads: int = -1,
                 refine_focal: bool = False, seed: int = 0, height_prior: float = 1.8,
                 rest_eps: float = REST_EPS, real_scene_depth: float = 10.0,
                 rotation_fallback: bool = True, max_parallax: float = 0.002, parallax_stride: int = 4,
                 parallax_fraction: float = 0.75, rotation_ransac_px: float = 1.0,
                 rotation_min_inliers: int = 30, rotation_essential_ratio: float = 1.25):
        if pose_source not in POSE_SOURCES:
            raise ValueError(f"CameraStage: unknown pose_source {pose_source!r}; expected one of "
                             f"{', '.join(repr(s) for s in POSE_SOURCES)}")
        self.pose_source, self.max_gap, self.min_frames = pose_source, int(max_gap), int(min_frames)
        self.sfm_options = {"overlap": int(overlap), "max_num_features": int(max_num_features),
                                "max_image_size": int(max_image_size), "first_octave": int(first_octave),
                                "ransac_max_error": float(ransac_max_error),
                                "max_H_inlier_ratio": float(max_H_inlier_ratio), "mapper": str(mapper),
                                "num_threads": int(num_threads), "refine_focal": bool(refine_focal), "seed": int(seed)}
        self.mask_subject = bool(mask_subject)
        self.height_prior, self.rest_eps = float(height_prior), float(rest_eps)
        self.real_scene_depth = float(real_scene_depth)
        self.rotation_fallback = bool(rotation_fallback)
        self.max_parallax = None if max_parallax is None else float(max_parallax)
        self.parallax_stride, self.parallax_fraction = int(parallax_stride), float(parallax_fraction)
        self.rotation_options = {"ransac_px": float(rotation_ransac_px), "min_inliers": int(rotation_min_inliers),
                                 "essential_ratio": float(rotation_essential_ratio), "seed": int(seed)}

    def _reject(self, clip: ClipRef, reason: str):
        return ClipRejected(clip.clip_id, self.name, reason)

    def _frames(self, frame_dir: Path, T: int) -> list[np.ndarray]:
        import cv2

        out = []
        for k in range(T):
            img = cv2.imread(str(frame_dir / f"{k:06d}.jpg"), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise SfMError(f"{frame_dir}: frame {k:06d}.jpg missing or unreadable")
            out.append(img)
        return out

    def _low_parallax(self, frames, K, boxes) -> tuple[bool, str, np.ndarray]:
        """Criterion (1) of the fallback: (rotation-dominant?, reason, per-pair parallax)."""
        if not self.rotation_fallback or self.max_parallax is None or len(frames) <= self.parallax_stride:
            return False, "", np.zeros(0)
        par = clip_parallax(frames, K, boxes, stride=self.parallax_stride)
        ok = np.isfinite(par)
        if not ok.any():
            return False, "", par
        share = float((par[ok] < self.max_parallax).mean())
        low = share >= self.parallax_fraction
        reason = (f"baseline too small: parallax below max_parallax {self.max_parallax} rad in {share:.0%} of "
                  f"{int(ok.sum())} frame pairs {self.parallax_stride} apart (median {np.median(par[ok]):.4f} rad)")
        return low, reason if low else "", par

    def run(self, clip: ClipRef, build_root: Path) -> dict[str, Any]:
        build_root = Path(build_root)
        ing_path = build_root / "stages" / "ingest" / f"{clip.clip_id}.npz"
        per_path = build_root / "stages" / "perception" / f"{clip.clip_id}.npz"
        for p, stage in ((ing_path, "ingest"), (per_path, "perception")):
            if not p.is_file():
                raise self._reject(clip, f"{stage} cache {p} missing: run {stage} first")
        ing, per = load_npz(ing_path), load_npz(per_path)
        ts, K = ing["timestamps"].astype(float), ing["K"].astype(float)
        W, H = (int(v) for v in ing["image_size"])
        T = len(ts)
        gt = None
        gi = ing["gt_index"]
        if clip.gt_path and (gi >= 0).all():
            if not Path(clip.gt_path).is_file():
                raise self._reject(clip, f"ground truth {clip.gt_path} not found")
            gt = load_npz(Path(clip.gt_path))
            R_gt, t_gt = gt["R_c2w"][gi].astype(float), gt["t_c2w"][gi].astype(float)  # (T, 3, 3), (T, 3)
        stats = {"n_registered": T, "n_points": 0, "reproj_error": float("nan"), "seconds": 0.0, "n_models": 0}
        frame_dir = build_root / "stages" / "ingest" / clip.clip_id
        source, fallback = self.pose_source, ""  # fallback: why the rotation-only path was taken
        parallax = np.zeros(0)
        frames = None

        if self.pose_source == "gt":
            if gt is None:
                raise self._reject(clip, "pose_source 'gt' needs a synthetic clip with gt.npz "
                                         f"(got kind {clip.kind!r}); use pose_source 'sfm'")
            R, t, reg = R_gt.copy(), t_gt.copy(), np.ones(T, bool)
        else:
            stats["n_registered"] = 0  # until SfM runs
        if self.pose_source == "rotation_only":
            fallback = "pose_source rotation_only"
        elif self.pose_source == "sfm":
            if self.rotation_fallback and self.max_parallax is not None:
                try:
                    frames = self._frames(frame_dir, T)
                except SfMError as e:
                    raise self._reject(clip, str(e)) from None
                _, fallback, parallax = self._low_parallax(frames, K, per["bbox_xywh"])
            if not fallback:
                names = [f"{k:06d}.jpg" for k in range(T)]
                work = build_root / "stages" / self.name / ".work"
                work.mkdir(parents=True, exist_ok=True)
                try:
                    boxes = per["bbox_xywh"] if self.mask_subject else None
                    res = run_sfm(frame_dir, names, K, (W, H), work_dir=work, subject_boxes=boxes, **self.sfm_options)
                except SfMError as e:
                    if not self.rotation_fallback:
                        raise self._reject(clip, str(e)) from None
                    fallback = f"SfM failed: {e}"
                else:
                    R, t, reg = res.R_c2w, res.t_c2w, res.registered
                    stats = {"n_registered": int(reg.sum()), "n_points": res.n_points,
                             "reproj_error": res.reproj_error, "seconds": res.seconds["total"],
                             "n_models": res.n_models}
        if not fallback:
            valid, keep, reason = fill_gaps(reg, self.max_gap, self.min_frames)
            if keep is None:
                where = f" (frames {frame_dir})" if self.pose_source == "sfm" else ""
                if self.pose_source != "sfm" or not self.rotation_fallback:
                    raise self._reject(clip, reason + where)
                fallback = reason
        if fallback:
            return self._rotation_only(clip, build_root, ing, per, gt, frames, fallback, stats, parallax)
        a, b = keep
        R, t = interpolate_poses(R, t, reg, valid & (np.arange(T) >= a) & (np.arange(T) < b))
        use = reg.copy()
        use[:a] = use[b:] = False
        if gt is not None and self.pose_source == "sfm":
            s, Rs, tsim = align_to_reference(R[use], t[use], R_gt[use], t_gt[use])
            R, t = apply_similarity(s, Rs, tsim, R, t)
        elif gt is None:
            # gravity: the subject's body axis (mediapipe pose), else the mean camera up. The ground-plane
            # fit (`ground_normal`) was tried on UAV123 person12: with a small baseline the points smear
            # along the rays and the fitted "ground" came out vertical.
            up = subject_up(R, per["keypoints3d"], use) if frame3d_is_camera(per) else None
            R, t, _ = gravity_align(R, t, use, up)
            if self.pose_source == "sfm" and np.isfinite(res.median_depth) and res.median_depth > 0:
                t = t * (self.real_scene_depth / res.median_depth)  # nominal metres, see docs
        R[~valid], t[~valid] = np.eye(3), 0.0
        return self._write(clip, build_root, ing, per, gt, R, t, t, reg, valid, (a, b), stats, source, parallax)

    def _rotation_only(self, clip, build_root, ing, per, gt, frames, why: str, stats, parallax):
        """The rotation-only path: chained rotations (rotation.estimate_rotations) → labels with an
        unknown direction. Rejects when the longest chain is shorter than `min_frames`."""
        frame_dir = build_root / "stages" / "ingest" / clip.clip_id
        ts, K = ing["timestamps"].astype(float), ing["K"].astype(float)
        T = len(ts)
        try:
            frames = frames if frames is not None else self._frames(frame_dir, T)
        except SfMError as e:
            raise self._reject(clip, str(e)) from None
        rot = estimate_rotations(frames, K, per["bbox_xywh"], **self.rotation_options)
        a, b = (int(np.flatnonzero(rot.valid)[0]), int(np.flatnonzero(rot.valid)[-1]) + 1)
        if b - a < self.min_frames:
            fails = "; ".join(rot.reasons)
            raise self._reject(clip, f"{why}; rotation-only fallback: longest chain of rotations {b - a} < "
                                     f"min_frames {self.min_frames} ({fails}) (frames {frame_dir})")
        R = rot.R_c2w.copy()
        valid = rot.valid.copy()
        use = valid.copy()
        if gt is not None:  # the world orientation of the chain from GT, as SfM's similarity does
            gi = ing["gt_index"]
            Rs = align_rotations(R[use], gt["R_c2w"][gi][use].astype(float))
            R = np.einsum("ij,tjk->tik", Rs, R)
        else:
            up = subject_up(R, per["keypoints3d"], use) if frame3d_is_camera(per) else None
            R, _, _ = gravity_align(R, np.zeros((T, 3)), use, up)
        R[~valid] = np.eye(3)
        t = np.zeros((T, 3))  # unknown: no translation on this path (labels: the rest convention)
        t_shot = t
        if str(per["keypoints3d_frame"]) == "world":  # the shot needs the camera in the subject's frame
            t_shot = camera_centres_from_subject(R, per["keypoints3d"], per["keypoints2d"], per["confidence"], K)
        stats = dict(stats, seconds=stats["seconds"] + rot.seconds)
        extra = {"rotation_model": rot.model, "rotation_n_inliers": rot.n_inliers, "fallback_reason": why}
        return self._write(clip, build_root, ing, per, gt, R, t, t_shot, rot.valid, valid, (a, b), stats,
                           "rotation_only", parallax, extra)

    def _write(self, clip, build_root, ing, per, gt, R, t, t_shot, reg, valid, keep, stats, source, parallax,
               extra=None):
        """Labels, shot and the stage-4 cache of poses R, t (t_shot: the camera centres for the shot)."""
        ts, K = ing["timestamps"].astype(float), ing["K"].astype(float)
        W, H = (int(v) for v in ing["image_size"])
        T = len(ts)
        a, b = keep
        sl = slice(a, b)
        height_px = per["bbox_xywh"][:, 3].astype(float)  # (T,)
        motion = np.full((T, 7), np.nan)
        motion[sl] = camera_motion_labels(R[sl], t[sl], ts[sl], height_px[sl], H, self.rest_eps)
        motion_gt = np.full((T, 7), np.nan)
        shot = np.full((T, 5), np.nan)
        shot_gt = np.full((T, 5), np.nan)
        gt_speed = np.full(T, np.nan)
        frame3d = str(per["keypoints3d_frame"])
        fps = 1.0 / float(np.median(np.diff(ts))) if T > 1 else None  # the shot's heading is smoothed in time
        shot[sl] = shot_features(per["keypoints2d"][sl], per["keypoints3d"][sl], frame3d, R[sl], t_shot[sl], K,
                                 (W, H), self.height_prior, fps)
        if gt is not None:
            gi = ing["gt_index"]
            R_gt, t_gt = gt["R_c2w"][gi].astype(float), gt["t_c2w"][gi].astype(float)
            motion_gt[sl] = camera_motion_labels(R_gt[sl], t_gt[sl], ts[sl], height_px[sl], H, self.rest_eps)
            _, gt_speed[sl] = velocity_direction(R_gt[sl], t_gt[sl], ts[sl], self.rest_eps)
            shot_gt[sl] = shot_features(per["keypoints2d"][sl], per["keypoints3d"][sl], frame3d, R_gt[sl],
                                        t_gt[sl], K, (W, H), self.height_prior, fps)
        extra = dict(extra or {})
        n = max(T - 1, 0)
        atomic_save_npz(
            self.output_path(build_root, clip.clip_id),
            R_c2w=R.astype(np.float64),               # (T, 3, 3) identity where not valid
            t_c2w=t.astype(np.float64),               # (T, 3) zero where not valid and on the rotation-only path
            registered=reg,                           # (T,) bool
            valid=valid,                              # (T,) bool, registered or interpolated
            keep=np.array([a, b], np.int64),          # frames [a, b) are written
            camera_motion=motion.astype(np.float32),  # (T, 7) NaN outside keep
            camera_motion_gt=motion_gt.astype(np.float32),
            shot=shot.astype(np.float32),             # (T, 5)
            shot_gt=shot_gt.astype(np.float32),
            gt_speed=gt_speed.astype(np.float32),     # (T,) GT camera speed (m/s), NaN for real clips
            pose_source=np.array(source),             # "sfm" | "gt" | "rotation_only"
            direction_valid=valid & (source != "rotation_only"),  # (T,) the direction label is measured
            fallback_reason=np.array(str(extra.get("fallback_reason", ""))),
            parallax=np.asarray(parallax, np.float64),  # (n,) per frame pair `parallax_stride` apart, rad
            rotation_model=np.asarray(extra.get("rotation_model", np.full(n, "", "<U9"))),  # (T-1,)
            rotation_n_inliers=np.asarray(extra.get("rotation_n_inliers", np.zeros(n, np.int64)), np.int64),
            sfm_n_registered=np.int64(stats["n_registered"]), sfm_n_points=np.int64(stats["n_points"]),
            sfm_reproj_error=np.float64(stats["reproj_error"]), sfm_seconds=np.float64(stats["seconds"]),
            sfm_n_models=np.int64(stats["n_models"]),
        )
        return {"frames": b - a, "registered": f"{int(reg.sum())}/{T}", "interpolated": int((valid & ~reg).sum()),
                "sfm_s": round(float(stats["seconds"]), 2), "pose_source": source}


# -- incremental mapping seeded from an essential-matrix pose -------------------------------------
# colmap's relaxation schedule (IncrementalPipeline::Run) as factors on (init_min_num_inliers,
# init_min_tri_angle), then two more steps: a quarter of the angle (forward flights reach only 5-9 deg
# between sequentially matched frames), and no forward-motion limit (a super-dolly retreating along its
# optical axis has |t_z| = 0.99 > colmap's 0.95 for every pair; the angle test still applies)
_INIT_RELAXATIONS = ((1.0, 1.0, False), (0.5, 1.0, False), (0.5, 0.5, False), (0.5, 0.25, False),
                     (0.5, 0.25, True))


def incremental_mapping(database_path: str | Path, image_dir: str | Path, options=None,
                        max_init_pairs: int = 10, init_max_error: float = 1.0,
                        cycle_max_deg: float = 1.0) -> dict:
    """`pycolmap.incremental_mapping` seeded from an essential-matrix pose of the initial pair.

    The initial pair is chosen here: every verified pair gets a pose from its essential matrix
    (homography test at its loosest, `max_H_inlier_ratio` = 1; RANSAC threshold `init_max_error`
    px), and the pair with the most inliers whose median triangulation angle, inlier count and
    forward motion pass colmap's init thresholds (`options.mapper.init_*`, relaxed as colmap does
    and then further, see `_INIT_RELAXATIONS`) seeds the model. An essential matrix of a near-planar
    view has the same two-fold ambiguity (measured: 3 of 146 pairs of a super-dolly clip, 36-40 deg
    off, and their inflated angle made them the favourite), so a pair is used only when its rotation
    closes a loop through a third image within `cycle_max_deg` (pairs without a third image cannot
    be checked and come last); a pair given in `options.init_image_id1/2` is the only candidate.
    The rest is colmap's `reconstruct_sub_model` (registration, triangulation, local and global
    bundle adjustment).

    Builds one model: the first seed that succeeds (at most `max_init_pairs` tries); returns
    {0: Reconstruction}, or {} when no pair qualifies (no silent fallback to colmap's
    homography-based seed). `image_dir` is unused (no colours are extracted); it keeps the call
    interchangeable with pycolmap's.
    """
    import pycolmap

    opts = options if options is not None else pycolmap.IncrementalPipelineOptions()
    db = pycolmap.Database.open(str(database_path))
    try:
        cache = pycolmap.DatabaseCache.create(db, pycolmap.DatabaseCacheOptions())
    finally:
        db.close()
    base = opts.get_mapper()
    pairs = _cycle_checked(_essential_pairs(cache, init_max_error, opts.random_seed), cycle_max_deg)
    if opts.is_initial_pair_provided():  # options.init_image_id1/2: only that pair may seed
        want = {opts.init_image_id1, opts.init_image_id2}
        pairs = [q for q in pairs if {q.image_id1, q.image_id2} == want]
    mapper = pycolmap.IncrementalMapper(cache)
    tried: set[tuple[int, int]] = set()
    for inlier_f, angle_f, any_direction in _INIT_RELAXATIONS:
        mopt = opts.get_mapper()
        mopt.init_min_num_inliers = int(base.init_min_num_inliers * inlier_f)
        mopt.init_min_tri_angle = base.init_min_tri_angle * angle_f
        if any_direction:
            mopt.init_max_forward_motion = 1.0
        ok = [q for q in pairs if q.n_inliers >= mopt.init_min_num_inliers
              and q.tri_angle >= mopt.init_min_tri_angle and q.forward <= mopt.init_max_forward_motion
              and (q.image_id1, q.image_id2) not in tried]
        for q in sorted(ok, key=lambda q: (not q.checked, -q.n_inliers)):
            i1, i2, pose = q.image_id1, q.image_id2, q.cam2_from_cam1
            if len(tried) >= max_init_pairs:
                return {}
            tried.add((i1, i2))
            rec = pycolmap.Reconstruction()
            mapper.begin_reconstruction(rec)
            if not _seed(mapper, mopt, opts, rec, i1, i2, pose):
                mapper.end_reconstruction(True)
                continue
            mapper.end_reconstruction(False)
            pipeline = pycolmap.IncrementalPipeline(opts, cache, pycolmap.ReconstructionManager())
            status = pipeline.reconstruct_sub_model(mapper, mopt, rec)
            if status == pycolmap.IncrementalPipelineStatus.SUCCESS and rec.num_reg_images() >= 2:
                rec.update_point_3d_errors()
                mapper.end_reconstruction(False)
                return {0: rec}
            mapper.end_reconstruction(True)
    return {}


class InitPair(NamedTuple):
    """A candidate initial pair with its essential-matrix pose."""

    n_inliers: int
    tri_angle: float          # deg, median triangulation angle of the inliers
    forward: float            # |t_z| / |t|: 1 = motion along the optical axis
    image_id1: int
    image_id2: int
    cam2_from_cam1: object    # pycolmap.Rigid3d
    checked: bool = False     # its rotation closed a loop through a third image


def _essential_pairs(cache, max_error: float, seed: int) -> list[InitPair]:
    """`InitPair` of every verified pair whose geometry is CALIBRATED, pose from the essential
    matrix (never a homography decomposition)."""
    import pycolmap

    graph = cache.correspondence_graph
    xy: dict[int, np.ndarray] = {}

    def points(image_id):
        if image_id not in xy:
            xy[image_id] = np.array([p.xy for p in cache.image(image_id).points2D], float).reshape(-1, 2)
        return xy[image_id]

    tv = pycolmap.TwoViewGeometryOptions()
    tv.ransac.max_error = max_error
    tv.max_H_inlier_ratio = 1.0  # colmap requires <= 1: PLANAR only when H explains more than E
    tv.compute_relative_pose = True
    if seed >= 0:
        tv.ransac.random_seed = seed
    out = []
    for pair_id in graph.image_pairs():
        i1, i2 = (int(i) for i in pycolmap.pair_id_to_image_pair(pair_id))
        m = graph.extract_matches_between_images(i1, i2).astype(np.int64)   # (N, 2) point2D ids
        if len(m) < 15:
            continue
        p1, p2 = points(i1)[m[:, 0]], points(i2)[m[:, 1]]                    # (N, 2) pixels
        idx = np.repeat(np.arange(len(m), dtype=np.uint32)[:, None], 2, axis=1)
        g = pycolmap.estimate_calibrated_two_view_geometry(
            cache.camera(cache.image(i1).camera_id), p1, cache.camera(cache.image(i2).camera_id), p2, idx,
            options=tv)
        if g.config != pycolmap.TwoViewGeometryConfiguration.CALIBRATED:
            continue
        t = np.asarray(g.cam2_from_cam1.translation, float)
        fwd = abs(t[2]) / max(np.linalg.norm(t), 1e-12)
        out.append(InitPair(len(g.inlier_matches), float(np.degrees(g.tri_angle)), fwd, i1, i2, g.cam2_from_cam1))
    return out


def _cycle_checked(pairs: list[InitPair], max_deg: float) -> list[InitPair]:
    """Drop pairs whose relative rotation disagrees with every two-step path through a third image
    (by more than `max_deg`); the others get `checked` = True when such a path exists."""
    rot = {}
    for q in pairs:
        R = np.asarray(q.cam2_from_cam1.rotation.matrix(), float)
        rot[(q.image_id1, q.image_id2)] = R
        rot[(q.image_id2, q.image_id1)] = R.T
    nbrs: dict[int, set] = {}
    for a, b in rot:
        nbrs.setdefault(a, set()).add(b)
    out = []
    for q in pairs:
        a, b = q.image_id1, q.image_id2
        errs = []
        for k in nbrs[a] & nbrs[b]:
            D = rot[(k, b)] @ rot[(a, k)] @ rot[(a, b)].T  # identity when the loop closes
            errs.append(np.degrees(np.arccos(np.clip((np.trace(D) - 1) / 2, -1, 1))))
        if errs and min(errs) > max_deg:
            continue
        out.append(q._replace(checked=bool(errs)))
    return out


def _seed(mapper, mopt, opts, rec, i1: int, i2: int, pose) -> bool:
    """colmap's InitializeReconstruction with a given pair pose: register, triangulate the pair at
    `init_min_tri_angle`, global BA, normalise, filter. False when too few points survive."""
    import pycolmap

    mapper.register_initial_image_pair(mopt, i1, i2, pose)
    tri = pycolmap.IncrementalTriangulatorOptions()
    tri.min_angle = mopt.init_min_tri_angle
    for image_id in (i1, i2):
        mapper.triangulate_image(tri, image_id)
    mapper.adjust_global_bundle(mopt, opts.get_global_bundle_adjustment())
    rec.normalize()
    mapper.filter_points(mopt)
    mapper.filter_frames(mopt)
    return rec.num_reg_images() > 0 and rec.num_points3D() >= mopt.abs_pose_min_num_inliers
