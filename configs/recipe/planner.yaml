# @package _global_
# Seq2Seq ConvLSTM planner (thesis §4.3): M observed frames → N predicted frames of maps. M, N are the
# model's (model.n_input, model.n_output): the loop passes model.window_spec to the data builder.
defaults:
  - override /model: convlstm_planner
recipe:
  name: planner
  data:
    _target_: mimicam.train.data.planner
    root: ${dataset.root}
    repo_id: ${dataset.repo_id}
    flip: true
train:
  optimizer:
    lr: 1.0e-3
