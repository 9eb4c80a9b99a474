# Stage 1 (ingest): decode, resample, fit to the dataset size. docs/interface.md §3 "Stage caches".
_target_: mimicam.datasets.sources.IngestStage
fps: ${size.dataset_fps}
width: ${size.width}
height: ${size.height}
fit: cover              # cover (scale to cover, centre-crop) | letterbox (fit inside, black bars)
frames_fps: 10.0        # source fps of a frames folder without fps.txt / meta.json (UAV123: 10)
hfov_deg: 70.0          # assumed horizontal field of view of real clips (K)
min_frames: 8           # fewer sampled frames → rejected
jpeg_quality: 95
max_source_frames: null # read only the first N source frames (smoke runs)
lens:                   # radial lens distortion (issue #14, datasets/lens.py; measured: bench/bench_sfm.py --lens)
  model: pinhole        # pinhole: frames stored as decoded | simple_radial: undistorted after the fit (same K)
  k1: null              # simple_radial: the lens's k1 (colmap SIMPLE_RADIAL / OpenCV, per focal-normalised
                        # radius²), or null: estimated per clip by pycolmap SfM, k1 refined in bundle adjustment
  max_frames: 60        # consecutive frames (the middle of the clip) the estimate reconstructs
  min_registered: 8     # fewer registered: estimate failed, frames stored as decoded (lens_status says why)
  num_threads: 1        # pycolmap threads of the estimate
