# Build preset: rerun stages 4-5 on the clips of an earlier build (its clips.json and stage caches).
defaults:
  - stages/camera@stages.camera
  - stages/write@write
  - _self_
name: cached
source: ${build_root}
discover:
  _target_: mimicam.datasets.build.cached_clips
  root: ${dataset.source}
stage_order: [camera]
splits:
  val_fraction: 0.15
  test_fraction: 0.15
  held_out_styles: []
  seed: ${seed}
