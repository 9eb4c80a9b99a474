# Top-level config of `mimicam-synth`. `dataset=synthetic_real`: the wider, real-footage ranges (issue #16);
# `dataset=synthetic_random`: the random-camera baseline.
defaults:
  - dataset: synthetic
  - common
  - _self_
  - optional experiment: null
  - optional debug: null
command: synth
out_dir: null                  # null: ${paths.synthetic}
progress: true
