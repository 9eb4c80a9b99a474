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
    seed: ${seed}
    max_train_clips: null   # train on this many of the training clips, each style its share (null: all; the
                            # learning curve against the number of clips, mimicam-eval task=curves)
train:
  optimizer:
    lr: 1.0e-3
