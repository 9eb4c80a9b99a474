# Top-level config of `mimicam-synth`.
defaults:
  - common
  - _self_
  - optional experiment: null
  - optional debug: null
command: synth
