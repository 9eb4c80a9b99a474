# Top-level config of `mimicam-demo` (what `make demo` runs). `demo=full` is the thesis-sized run.
defaults:
  - common
  - demo: default
  - _self_
  - optional experiment: null
  - optional debug: null
command: demo
