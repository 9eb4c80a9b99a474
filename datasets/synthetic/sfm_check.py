"""Structure-from-motion check of rendered clips: pycolmap incremental mapping on the frames, then
a similarity alignment of the recovered camera centres to the ground truth.

Used by the SfM tests and `bench/bench_render.py`; it measures whether the synthetic texture and
geometry are consistent enough for the dataset builder's SfM stage.

Initial pair trap (measured on fly-through and super-dolly clips): colmap's incremental mapper
re-estimates the initial pair's geometry itself with its default 0.8 H/E inlier-ratio rule, whatever
the matching stage used. Aerial pairs see mostly the ground plane, so the pair is classed PLANAR and
its pose comes from the homography decomposition, which here picked the wrong one of the two
plane-compatible solutions (17-29 deg rotation error where the camera does not rotate). Every later
frame is registered consistently with that start: the model turns ~6 deg per frame with sub-pixel
re-projection errors, which looked like a 27-35 % "scale drift". colmap also judges the pair's
triangulation angle on that wrong pose, so it accepts pairs whose true angle is too small to
triangulate at `init_min_tri_angle`. `mimicam.datasets.sfm.incremental_mapping` keeps colmap's
pipeline but chooses and seeds the initial pair from essential-matrix poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mimicam.datasets.sfm import InitPair, _cycle_checked, incremental_mapping  # noqa: F401  (re-exported)


@dataclass
class SfmResult:
    n_frames: int
    n_registered: int
    centre_error_max: float        # metres, after similarity alignment
    trajectory_length: float       # metres, GT
    n_points: int

    @property
    def registered_fraction(self) -> float:
        return self.n_registered / max(self.n_frames, 1)

    @property
    def relative_error(self) -> float:
        return self.centre_error_max / max(self.trajectory_length, 1e-9)


def run_sfm(frames: np.ndarray, K: np.ndarray, t_c2w: np.ndarray, work_dir: str | Path,
            overlap: int = 5, num_threads: int = 2, max_features: int = 4000,
            init_max_forward_motion: float | None = None, refine_intrinsics: bool = False,
            essential_init: bool = True) -> SfmResult:
    """Incremental SfM on frames (T, H, W, 3) BGR with known pinhole K; compares the registered
    camera centres to the GT centres t_c2w (T, 3). `essential_init` seeds the mapper with an
    essential-matrix pose of the initial pair (`incremental_mapping`); False runs
    `pycolmap.incremental_mapping` as it is (drifts on fly-through / super-dolly, see the module doc)."""
    import pycolmap

    work = Path(work_dir)
    img_dir = work / "images"
    img_dir.mkdir(parents=True, exist_ok=True)
    names = []
    for i, f in enumerate(frames):
        n = f"{i:05d}.png"
        cv2.imwrite(str(img_dir / n), f)
        names.append(n)
    db = work / "database.db"
    if db.exists():
        db.unlink()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    # COLMAP puts the centre of the top-left pixel at (0.5, 0.5), OpenCV at (0, 0)
    reader.camera_params = ",".join(str(x) for x in (K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5))
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    extraction.sift.max_num_features = max_features
    pycolmap.extract_features(db, img_dir, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = overlap
    verify = pycolmap.TwoViewGeometryOptions()
    verify.ransac.random_seed = 0  # colmap's default (-1) seeds each RANSAC from the clock: runs differ
    pycolmap.match_sequential(db, pairing_options=pairing, verification_options=verify,
                              device=pycolmap.Device.cpu)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = num_threads
    opts.ba_refine_focal_length = refine_intrinsics
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.random_seed = 0
    if init_max_forward_motion is not None:
        opts.mapper.init_max_forward_motion = init_max_forward_motion
    out = work / "sparse"
    out.mkdir(exist_ok=True)
    if essential_init:
        recs = incremental_mapping(db, img_dir, options=opts)
    else:
        recs = pycolmap.incremental_mapping(db, img_dir, out, options=opts)
    if not recs:
        return SfmResult(len(frames), 0, float("inf"), _length(t_c2w), 0)
    rec = max(recs.values(), key=lambda r: r.num_reg_images())
    idx, est = [], []
    for img in rec.images.values():
        if not img.has_pose:
            continue
        idx.append(names.index(img.name))
        est.append(img.projection_center())
    idx = np.array(idx)
    est = np.array(est)
    gt = np.asarray(t_c2w)[idx]
    if len(idx) < 3:
        return SfmResult(len(frames), len(idx), float("inf"), _length(t_c2w), rec.num_points3D())
    aligned = similarity_align(est, gt)
    err = float(np.linalg.norm(aligned - gt, axis=1).max())
    return SfmResult(len(frames), len(idx), err, _length(t_c2w), rec.num_points3D())


def similarity_align(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity (Umeyama) mapping src (N, 3) onto dst (N, 3); returns src aligned.
    Unlike pycolmap.estimate_sim3d it stays well defined for collinear centres (straight flights)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    var = (a ** 2).sum() / len(src)
    scale = np.trace(np.diag(S) @ D) / max(var, 1e-12)
    return scale * a @ R.T + mu_d


def _length(t_c2w: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(t_c2w), axis=0), axis=1).sum())
