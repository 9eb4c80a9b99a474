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
triangulate at `init_min_tri_angle`. `incremental_mapping` keeps colmap's pipeline but chooses and
seeds the initial pair from essential-matrix poses.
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


# colmap's relaxation schedule (IncrementalPipeline::Run) as factors on (init_min_num_inliers,
# init_min_tri_angle), plus a last step at a quarter of the angle: forward flights reach only 8-9 deg
# over 5 frames of sequential matches
_INIT_RELAXATIONS = ((1.0, 1.0), (0.5, 1.0), (0.5, 0.5), (0.5, 0.25))


def incremental_mapping(database_path: str | Path, image_dir: str | Path, options=None,
                        max_init_pairs: int = 10, init_max_error: float = 1.0) -> dict:
    """`pycolmap.incremental_mapping` seeded from an essential-matrix pose of the initial pair.

    The initial pair is chosen here: every verified pair gets a pose from its essential matrix
    (homography test at its loosest, `max_H_inlier_ratio` = 1; RANSAC threshold `init_max_error` px),
    and the pair with the most inliers whose median triangulation angle, inlier count and forward
    motion pass colmap's init thresholds (`options.mapper.init_*`, relaxed as colmap does) seeds the
    model. The rest is colmap's `reconstruct_sub_model` (registration, triangulation, local and global
    bundle adjustment). Builds one model: the first seed that succeeds (at most `max_init_pairs`
    tries); returns {0: Reconstruction}, or {} when no pair qualifies (no silent fallback to colmap's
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
    pairs = _essential_pairs(cache, init_max_error, opts.random_seed)
    mapper = pycolmap.IncrementalMapper(cache)
    tried: set[tuple[int, int]] = set()
    for inlier_f, angle_f in _INIT_RELAXATIONS:
        mopt = opts.get_mapper()
        mopt.init_min_num_inliers = int(base.init_min_num_inliers * inlier_f)
        mopt.init_min_tri_angle = base.init_min_tri_angle * angle_f
        ok = [q for q in pairs if q[0] >= mopt.init_min_num_inliers and q[1] >= mopt.init_min_tri_angle
              and q[2] <= mopt.init_max_forward_motion and q[3:5] not in tried]
        for _, _, _, i1, i2, pose in sorted(ok, key=lambda q: -q[0]):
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


def _essential_pairs(cache, max_error: float, seed: int) -> list[tuple]:
    """(n_inliers, median triangulation angle deg, |forward motion|, image_id1, image_id2,
    cam2_from_cam1) of every verified pair whose geometry is CALIBRATED, pose from the essential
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
        out.append((len(g.inlier_matches), float(np.degrees(g.tri_angle)), fwd, i1, i2, g.cam2_from_cam1))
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
