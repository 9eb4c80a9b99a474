# Stage 5 (write): one LeRobot episode per built clip, rebuilt atomically from the stage caches.
_target_: mimicam.datasets.write.WriteStage
repo_id: mimicam/synthetic
fps: ${size.dataset_fps}
image_writer_threads: 2
default_styles: null    # styles of clips without meta (real folders), e.g. [follow]; null: unlabelled (-1)
progress: true
