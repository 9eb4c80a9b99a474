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
