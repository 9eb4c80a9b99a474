# @package _global_
# Seq2Seq ConvLSTM planner (thesis §4.3): M observed frames → N predicted frames of maps.
defaults:
  - override /model: convlstm_planner
stage:
  name: planner
  data:
    _target_: mimicam.train.data.planner
    root: ${dataset.root}
    repo_id: ${dataset.repo_id}
    m: ${model.n_input}
    n: ${model.n_output}
    flip: true
train:
  optimizer:
    lr: 1.0e-3
