# Stage 4 (camera): per-clip pycolmap SfM (CPU) → poses, camera-motion labels, shot feature.
_target_: mimicam.datasets.sfm.CameraStage
pose_source: sfm        # sfm | gt (GT poses of synthetic clips: quick builds, no SfM; labels then equal GT)
max_gap: 2              # unregistered gaps up to this many frames are interpolated (slerp R, lerp centre)
min_frames: 12          # longest valid run shorter than this → clip rejected
overlap: 6              # sequential matching: each frame is matched with the next `overlap` frames
max_num_features: 4096  # SIFT features per frame
max_image_size: 1024
first_octave: 0         # 0: 4.9x faster SfM than -1 (2x upsampled, 5x more matches on rendered grass) at
                        # 0.0017 vs 0.0010 rad/s label error (bench/bench_sfm.py --variant first_octave=-1);
                        # frames smaller than 640x480 (e.g. debug=default's 320x240) want -1: too few features at 0
ransac_max_error: 1.0   # two-view RANSAC px (colmap 4): with max_H_inlier_ratio 1.0 keeps ground-plane
max_H_inlier_ratio: 1.0 # pairs CALIBRATED; colmap's 0.8 → PLANAR → forward motion mistaken for rotation
mapper: global          # global (GLOMAP: rotation averaging) | incremental (colmap, seeded from an
                        # essential-matrix initial pair; colmap's own seed turned forward flights into rotation)
mask_subject: false     # mask the perception box out of feature extraction (the subject moves)
num_threads: -1         # per SfM run (-1: all cores); with workers > 1 processes share the cores
refine_focal: false     # K is known (ingest); true lets bundle adjustment refine the focal length
seed: ${seed}
height_prior: 1.8       # metres, subject height for the shot feature of real clips (thesis §4.2.3)
rest_eps: 1.0e-3        # speed (units/s) below which the direction label repeats the previous one
real_scene_depth: 10.0  # real clips: SfM scale set so the median point depth is this (nominal metres)
# rotation-only fallback (datasets/rotation.py, issue #14): ω from chained frame-to-frame rotations of
# tracked corners (pure-rotation homography K R K⁻¹, or the essential matrix where the tracks show
# parallax), the direction unknown (rest convention (0, 0, 1), `direction_valid` false), pose_source
# rotation_only. Taken (1) before SfM when the clip has no baseline: in at least `parallax_fraction` of
# the frame pairs `parallax_stride` apart the tracks fit a pure rotation to within `max_parallax`
# (median residual); or (2) when SfM fails or its longest valid run is shorter than min_frames.
# Measured at 320x240: a camera that only rotates 0.0013-0.0016 rad (tracking noise), a camera 25 m
# away drifting 0.1 m/s 0.0014-0.0016, at 0.35 m/s 0.0045, the five styles 0.04-0.33. GLOMAP registers
# a pure pan with invented translations (ω error 0.009-0.04 rad/s vs 0.0006 on this path).
rotation_fallback: true        # false: SfM only, clips it cannot reconstruct are rejected as before
max_parallax: 0.002            # rad; null: no parallax test (the fallback then only follows SfM failures)
parallax_stride: 4             # frames (1 s at 4 fps)
parallax_fraction: 0.75
rotation_ransac_px: 1.0        # inlier threshold of both models, px
rotation_min_inliers: 30       # fewer inliers: the pair fails and splits the chain of rotations
rotation_essential_ratio: 1.25 # essential matrix instead of the pure rotation above this inlier ratio
