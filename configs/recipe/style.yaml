# @package _global_
# Filming-style feature extractor (thesis §4.4), FG+BG+Att by default; ablations: model=style_fg_only ...
defaults:
  - override /model: style
recipe:
  name: style
  data:
    _target_: mimicam.train.data.style
    root: ${dataset.root}
    repo_id: ${dataset.repo_id}
    flip: true
    crops_per_clip: 4
    min_snippets: 4
    mixed_segments: false   # the mixed training clips' labelled segments (>= 2 snippets) as samples too
    seed: ${seed}
    max_train_clips: null   # train on this many of the training clips, each style its share (null: all; the
                            # learning curve against the number of clips, mimicam-eval task=curves)
train:
  optimizer:
    lr: 1.0e-3
  monitor: val/accuracy
  monitor_mode: max
