# Top-level config of `mimicam-build`.
defaults:
  - common
  - _self_
  - optional experiment: null
  - optional debug: null
command: build
