# Top-level config of `mimicam-export`.
defaults:
  - common
  - _self_
  - optional experiment: null
  - optional debug: null
command: export
