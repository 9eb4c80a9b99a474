# @package _global_
# Viewpoint predictor (thesis §4.2): shot tuples, Adamax (the thesis' 1e-4; 1e-3 here, below). K and min_window are the model's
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
    # 1e-3, not the thesis' 1e-4: at the demo's 414 steps the step_norm predictor gets 4.0 px / 0.158 m with it,
    # 4.6 / 0.185 with 1e-4 (4.3 / 0.167 at three times the steps); Eq. 4.3's units alone gain nothing from it
    # (5.0 / 0.419 against 5.0 / 0.451). README, session 36
    lr: 1.0e-3
