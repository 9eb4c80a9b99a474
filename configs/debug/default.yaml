# @package _global_
# Shrinks any command to seconds on a CPU: tiny data, a few steps.
size:
  n_clips: 5
  clip_seconds: 4.0
  width: 320
  height: 240
  workers: 1
  epochs: 1
  max_steps: 4
  batch_size: 4
  eval_seeds: 1
  flight_seconds: 3.0
