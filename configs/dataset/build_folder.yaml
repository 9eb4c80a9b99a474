# Build preset: a folder of real clips (videos and/or frame folders), `source=...` on the command line,
# YOLO11n-pose perception at source resolution (AGPL-3.0; the permissive HOG + mediapipe backend:
# `dataset/stages@dataset.stages.perception=perception_mediapipe`), SfM labels (scale-free; no GT).
defaults:
  - stages/ingest@stages.ingest
  - stages/perception_yolo@stages.perception
  - stages/maps@stages.maps
  - stages/camera@stages.camera
  - stages/write@write
  - _self_
name: folder
source: ${source}
discover:
  _target_: mimicam.datasets.sources.discover_clips
  root: ${dataset.source}
stage_order: [ingest, perception, maps, camera]
write:
  repo_id: mimicam/real
splits:
  val_fraction: 0.15
  test_fraction: 0.15
  held_out_styles: []
  seed: ${seed}
