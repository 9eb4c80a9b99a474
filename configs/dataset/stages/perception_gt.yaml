# Stage 2 (perception), synthetic clips: ground truth, optionally degraded like a detector.
_target_: mimicam.datasets.perception.PerceptionStage
backend: gt
min_detect_ratio: 0.8   # clips with the subject found in fewer frames are rejected
seed: ${seed}           # noise / dropout / misses are drawn per clip from (seed, clip_id)
noise_px: 0.0           # Gaussian keypoint noise σ, pixels of the stored frame
noise_rel: 0.0          # ... plus this fraction of the subject's box height (a detector's error grows with it)
dropout: 0.0            # probability that one keypoint is missed
miss_prob: 0.0          # probability that a whole frame is missed
use_visibility: true    # keypoints occluded / out of frame in the render count as missed
orientation: gt         # upper-body yaw: gt (exact 3D skeleton) or lifted (the yolo backend's 2D lift of the
                        # noisy keypoints: what real clips get)
progress: false
