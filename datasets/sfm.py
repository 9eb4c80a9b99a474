"""Per-clip structure from motion with pycolmap (CPU), and the pose post-processing of stage 4.

`run_sfm` reconstructs the ingested frames of one clip with a known pinhole K (one shared camera),
sequential matching and incremental mapping, keeps the model that registers the most frames (a
spurious second model is common), and returns camera-to-world poses (docs/interface.md §1).
`fill_gaps` interpolates short unregistered gaps and cuts the clip to its longest valid run;
`umeyama` similarity-aligns an SfM trajectory to GT camera centres.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mimicam.datasets.geometry import rotation_exp, rotation_log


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


def run_sfm(image_dir: Path, image_names: list[str], K: np.ndarray, image_size: tuple[int, int],
            overlap: int = 8, max_image_size: int = 1024, max_num_features: int = 4096,
            num_threads: int = -1, refine_focal: bool = False, seed: int = 0,
            work_dir: Path | None = None) -> SfMResult:
    """Incremental SfM of the frames `image_names` (in time order) in `image_dir` with intrinsics K."""
    import pycolmap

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
        reader.camera_model = "PINHOLE"
        reader.camera_params = ",".join(str(float(x)) for x in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.max_image_size = max_image_size
        extraction.num_threads = num_threads
        extraction.sift.max_num_features = max_num_features
        pycolmap.extract_features(db, image_dir, image_names=list(image_names),
                                  camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                  extraction_options=extraction, device=pycolmap.Device.cpu)
        secs["extract"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = overlap
        pairing.num_threads = num_threads
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = num_threads
        pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing,
                                  device=pycolmap.Device.cpu)
        secs["match"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        opts = pycolmap.IncrementalPipelineOptions()
        opts.num_threads = num_threads
        opts.random_seed = seed
        opts.ba_refine_focal_length = refine_focal
        opts.ba_refine_principal_point = False
        opts.ba_refine_extra_params = False
        (tmp / "sparse").mkdir()
        models = pycolmap.incremental_mapping(db, image_dir, tmp / "sparse", options=opts)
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
    return SfMResult(R, t, reg, int(best.num_points3D()), float(best.compute_mean_reprojection_error()),
                     len(models), secs)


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
    for a, b in zip(idx[:-1], idx[1:]):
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


def apply_similarity(s: float, Rs: np.ndarray, ts: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray):
    """Move camera-to-world poses into the frame x' = s Rs x + ts."""
    return Rs @ R_c2w, (s * (Rs @ np.asarray(t_c2w).T)).T + ts
