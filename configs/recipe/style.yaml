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
    mixed_segments: true    # the mixed training clips' labelled segments (>= 2 snippets) as samples too. README
                            # (session 33): 24 held-out mixed clips, frame accuracy +0.07 beyond noise at equal steps
    seed: ${seed}
    max_train_clips: null   # train on this many of the training clips, each style its share (null: all; the
                            # learning curve against the number of clips, mimicam-eval task=curves)
    extra_roots: []         # more built datasets whose training clips are trained on too (another rendered world;
                            # validation stays dataset.root's)
    other_roots: []         # built datasets of clips of no style (dataset=synthetic_other), the sixth class `other`
                            # (needs model.n_styles=6): a real clip of none of the five is named so, not forced
train:
  optimizer:
    lr: 1.0e-3
  epochs: ${size.epochs}    # as the loop's default, named here so that the schedule ends with the run
  scheduler:                # cosine decay to 0 over the run (README, session 33: the last checkpoint of 3 seeds
    _target_: torch.optim.lr_scheduler.CosineAnnealingLR   # spreads 0.004 instead of 0.007 on 110 unseen clips)
    T_max: ${train.epochs}
  monitor: val/accuracy
  monitor_mode: max
