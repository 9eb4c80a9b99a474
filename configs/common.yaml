# @package _global_
# Shared by every command's top-level config. `size` holds the knobs that trade time for quality;
# components interpolate them (${size.n_clips}), `debug=default` shrinks them, `experiment=...` may too.
seed: 0
size:
  n_clips: 60          # synthetic clips rendered for the dataset
  clip_seconds: 12.0   # seconds per synthetic clip
  width: 640           # frame size (render and dataset)
  height: 480
  render_fps: 12       # synthetic render rate
  dataset_fps: 4       # sampled rate of built datasets (thesis: 4 fps)
  workers: 2           # parallel processes for rendering / building
  epochs: 30
  max_steps: null      # stop training after this many optimiser steps (null: epochs decide)
  batch_size: 32
  eval_seeds: 3        # seeds per ablation in evaluation
  flight_seconds: 12.0 # closed-loop flight length
paths:
  data_root: data                     # relative to the directory the command runs from
  synthetic: ${paths.data_root}/synthetic
  built: ${paths.data_root}/built
hydra:
  run:
    dir: outputs/${command}/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/${command}/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
