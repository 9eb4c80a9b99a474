# @package _global_
# Viewpoint predictor (thesis §4.2): shot tuples, Adamax 1e-4. K and min_window are the model's
# (model.history, model.min_window): the loop passes model.window_spec to the data builder.
defaults:
  - override /model: viewpoint_lstm
recipe:
  name: viewpoint
  data:
    _target_: mimicam.train.data.viewpoint
    root: ${dataset.root}
    repo_id: ${dataset.repo_id}
    flip: true
    max_tuples_per_clip: 400
    seed: ${seed}
    max_train_clips: null   # train on this many of the training clips, each style its share (null: all; the
                            # learning curve against the number of clips, mimicam-eval task=curves)
train:
  optimizer:
    lr: 1.0e-4
