# Top-level config of `mimicam-synth`.
defaults:
  - dataset: synthetic
  - common
  - _self_
  - optional experiment: null
  - optional debug: null
command: synth
out_dir: null                  # null: ${paths.synthetic}
progress: true
