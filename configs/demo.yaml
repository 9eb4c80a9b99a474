# Top-level config of `mimicam-demo` (what `make demo` runs). `demo=full` is issue 15's evaluation size (3 seeds, a held-out set, ~1 h on 2 cores); `demo=thesis` the thesis-sized run.
defaults:
  - common
  - demo: default
  - _self_
  - optional experiment: null
  - optional debug: null
command: demo
