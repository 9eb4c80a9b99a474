# Stage 2 (perception), real clips: HOG person detector + template tracker + crop + mediapipe 0.10.21 pose.
_target_: mimicam.datasets.perception.PerceptionStage
backend: mediapipe
min_detect_ratio: 0.8         # clips with the subject found in fewer frames are rejected
seed: ${seed}
progress: true
mediapipe:
  static_image_mode: true     # crops jump between frames: no tracking inside mediapipe
  model_complexity: 1
  min_detection_confidence: 0.3  # 0.3 finds 19/32 poses on UAV123 person12 crops, 0.5 only 14/32
  min_visibility: 0.5         # landmarks below this visibility count as missed (confidence 0)
  hog_upscale: 2.0            # HOG runs on a 2x upscaled frame (aerial people are small)
  hog_hit_threshold: 0.0      # full-frame search (no previous box): strict
  hog_track_threshold: -0.5   # near the previous box: looser, nearest box taken (person12: -0.5 → 0.829
                              # found, all 76 annotated ones correct; -0.3 → 0.839, 94% correct)
  hog_scale: 1.05
  track_radius: 2.5           # search window side around the previous box, in box sizes
  track_min_ncc: 0.6          # template tracker match needed to count a frame as found
  max_track_frames: 4         # at most this many tracker-only frames in a row
  lost_after: 8               # frames without a box before the whole frame is searched again
  crop_margin: 1.2            # square crop side = max(w, h) * (1 + 2 margin)
  crop_size: 256              # crop is resized to this before pose
  full_frame_pose: true       # no box at all: try pose on the whole frame (close shots)
