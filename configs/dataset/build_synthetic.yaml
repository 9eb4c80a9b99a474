# Build preset: the synthetic clips of `mimicam-synth` → LeRobot dataset (GT perception, SfM labels).
defaults:
  - stages/ingest@stages.ingest
  - stages/perception_gt@stages.perception
  - stages/maps@stages.maps
  - stages/camera@stages.camera
  - stages/write@write
  - _self_
name: synthetic
source: ${paths.synthetic}
discover:
  _target_: mimicam.datasets.sources.discover_clips
  root: ${dataset.source}
stage_order: [ingest, perception, maps, camera]
stages:
  perception:
    # A fly-through passes the subject and leaves it behind: in the renderer's 12 s fly-throughs the
    # subject is on screen in ~60% of the frames, so the thesis' 80% filter would drop that style.
    min_detect_ratio: 0.5
splits:
  val_fraction: 0.15
  test_fraction: 0.15
  held_out_styles: []   # every clip with one of these styles goes to test
  seed: ${seed}
