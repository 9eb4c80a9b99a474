# @package _global_
# The default demo: sized to finish in about 20 minutes on 2 CPU cores after the install.
# Knobs that trade time for quality: size.n_clips / size.clip_seconds (data), demo.random_clips,
# size.epochs / size.max_steps (training), size.eval_seeds (seeds per ablation), size.flight_seconds.
size:
  n_clips: 50
  clip_seconds: 12.0
  workers: 2
  epochs: 30
  max_steps: null
  batch_size: 32
  eval_seeds: 2
  flight_seconds: 8.0
demo:
  data_dir: data/demo
  ckpt_dir: checkpoints/demo
  random_clips: 12
  only: null                # a list of step names to run only those (e.g. [eval])
  build_overrides: []
  train:
    style: [train.epochs=60]
    motion: [train.epochs=40]
    viewpoint: [train.epochs=3]
    planner: [train.max_steps=150, train.batch_size=8]
  eval_overrides: []
