# Stage 2 (perception), real clips: HOG person detector + crop + mediapipe 0.10.21 pose.
_target_: mimicam.datasets.perception.PerceptionStage
backend: mediapipe
min_detect_ratio: 0.8
seed: ${seed}
progress: true
mediapipe:
  static_image_mode: true     # crops jump between frames: no tracking inside mediapipe
  model_complexity: 1
  min_detection_confidence: 0.5
  min_visibility: 0.5         # landmarks below this visibility count as missed (confidence 0)
  hog_upscale: 2.0            # HOG runs on a 2x upscaled frame (aerial people are small)
  hog_hit_threshold: 0.0
  hog_min_weight: 0.3         # HOG boxes with a lower SVM score are dropped
  hog_scale: 1.05
  track_radius: 2.5           # search radius around the previous box, in box sizes
  crop_margin: 0.35           # square crop side = max(w, h) * (1 + 2 margin)
  crop_size: 256              # crop is resized to this before pose
  pose_on_previous_box: true  # no HOG box: try pose on the crop of the previous box
  full_frame_pose: true       # still nothing: try pose on the whole frame
