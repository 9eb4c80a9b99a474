# Top-level config of `mimicam-eval`.
defaults:
  - common
  - _self_
  - optional experiment: null
  - optional debug: null
command: eval
