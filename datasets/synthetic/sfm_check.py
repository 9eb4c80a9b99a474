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
re-projection errors, which looked like a 27-35 % "scale drift". `incremental_mapping` keeps
colmap's pipeline but seeds it with an essential-matrix pose of the pair.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np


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
    pycolmap.match_sequential(db, pairing_options=pairing, device=pycolmap.Device.cpu)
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


class InitialPairError(RuntimeError):
    """No image pair of the database could seed an incremental reconstruction."""


# colmap's own schedule (IncrementalPipeline::Run): halve the inlier count, then the triangulation angle
_INIT_RELAXATIONS = ((1.0, 1.0), (0.5, 1.0), (0.5, 0.5))


def incremental_mapping(database_path: str | Path, image_dir: str | Path, options=None,
                        max_init_pairs: int = 10, init_max_error: float = 1.0) -> dict:
    """`pycolmap.incremental_mapping` with an essential-matrix pose for the initial pair.

    colmap chooses the initial pair (`find_initial_image_pair`, with its relaxation schedule) but
    its pose is re-estimated here from the pair's verified correspondences with the homography test
    at its loosest (`max_H_inlier_ratio` = 1: PLANAR only when H explains more matches than E), RANSAC
    threshold `init_max_error` px; pairs whose geometry is still not CALIBRATED keep colmap's pose. The rest is colmap's `reconstruct_sub_model` (registration,
    triangulation, local and global bundle adjustment). Builds one model (the first seed that
    succeeds, up to `max_init_pairs` tries) and returns {0: Reconstruction}, or {} when none.
    """
    import pycolmap

    opts = options if options is not None else pycolmap.IncrementalPipelineOptions()
    db = pycolmap.Database.open(str(database_path))
    try:
        cache = pycolmap.DatabaseCache.create(db, pycolmap.DatabaseCacheOptions())
    finally:
        db.close()
    mapper = pycolmap.IncrementalMapper(cache)
    base = opts.get_mapper()
    tries = 0
    for inlier_f, angle_f in _INIT_RELAXATIONS:
        mopt = opts.get_mapper()
        mopt.init_min_num_inliers = int(base.init_min_num_inliers * inlier_f)
        mopt.init_min_tri_angle = base.init_min_tri_angle * angle_f
        mapper.reset_initialization_stats()
        while tries < max_init_pairs:
            rec = pycolmap.Reconstruction()
            mapper.begin_reconstruction(rec)
            found = mapper.find_initial_image_pair(mopt, -1, -1)  # skips pairs tried before
            if found is None:
                mapper.end_reconstruction(True)
                break
            tries += 1
            (i1, i2), pose = found
            pose = _essential_pose(cache, i1, i2, init_max_error, opts.random_seed) or pose
            if not _seed(mapper, mopt, opts, rec, i1, i2, pose):
                mapper.end_reconstruction(True)
                continue
            mapper.end_reconstruction(False)
            pipeline = pycolmap.IncrementalPipeline(opts, cache, pycolmap.ReconstructionManager())
            status = pipeline.reconstruct_sub_model(mapper, mopt, rec)
            if status == pycolmap.IncrementalPipelineStatus.SUCCESS and rec.num_reg_images() >= 2:
                rec.update_point_3d_errors()
                return {0: rec}
    return {}


def _essential_pose(cache, i1: int, i2: int, max_error: float, seed: int):
    """cam2_from_cam1 of images i1, i2 from an essential matrix (no homography decomposition), or
    None when the pair's geometry is not CALIBRATED."""
    import pycolmap

    m = cache.correspondence_graph.extract_matches_between_images(i1, i2)  # (N, 2) point2D ids
    im1, im2 = cache.image(i1), cache.image(i2)
    p1 = np.array([im1.points2D[int(k)].xy for k in m[:, 0]], float)   # (N, 2)
    p2 = np.array([im2.points2D[int(k)].xy for k in m[:, 1]], float)
    tv = pycolmap.TwoViewGeometryOptions()
    tv.ransac.max_error = max_error
    tv.max_H_inlier_ratio = 1.0  # colmap checks <= 1
    tv.compute_relative_pose = True
    if seed >= 0:
        tv.ransac.random_seed = seed
    idx = np.repeat(np.arange(len(p1), dtype=np.uint32)[:, None], 2, axis=1)  # (N, 2)
    g = pycolmap.estimate_calibrated_two_view_geometry(cache.camera(im1.camera_id), p1,
                                                       cache.camera(im2.camera_id), p2, idx, options=tv)
    return g.cam2_from_cam1 if g.config == pycolmap.TwoViewGeometryConfiguration.CALIBRATED else None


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
