# Top-level config of `mimicam-train`.
defaults:
  - common
  - _self_
  - optional experiment: null
  - optional debug: null
command: train
