# @package _global_
# Viewpoint predictor (thesis §4.2): shot tuples, Adamax 1e-4.
defaults:
  - override /model: viewpoint_lstm
stage:
  name: viewpoint
  data:
    _target_: mimicam.train.data.viewpoint
    root: ${dataset.root}
    repo_id: ${dataset.repo_id}
    k: ${model.history}
    min_window: 20
    flip: true
    max_tuples_per_clip: 400
    seed: ${seed}
train:
  optimizer:
    lr: 1.0e-4
