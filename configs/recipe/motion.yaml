# @package _global_
# Camera-motion predictor (thesis §4.4, Eq. 4.15) on DTW-matched pairs from a frozen style extractor.
defaults:
  - override /model: motion_predictor
recipe:
  name: motion
  data:
    _target_: mimicam.train.data.motion
    root: ${dataset.root}
    repo_id: ${dataset.repo_id}
    style_ckpt: checkpoints/style   # a trained recipe=style checkpoint (folder or its root)
    pairs_per_clip: 3
    flip: true
    seed: ${seed}
    max_train_clips: null   # train on this many of the training clips, each style its share (null: all; the
                            # learning curve against the number of clips, mimicam-eval task=curves)
    extra_roots: []   # DAgger rollout datasets (mimicam-eval task=rollouts) as extra training content
    rollout_pairs: null   # demos per rollout content clip (null: pairs_per_clip): the weight of the rollouts' states
    mixed_content: false  # mixed clips as training content too, each style run paired with demos of its style
    content_stride: null  # a training state every this many frames (null: the snippet stride, 4; 1: every frame)
    turn_aligned: false   # orbiting / fly-by pairs: the demo (original or mirrored) that turns the way its content does
                          # (geometry.FREE_TURN_STYLES). README (session 35): the predictor then turns the demo's way,
                          # but style success 0.54 -> 0.49 over 3 seeds, not separable; off
train:
  optimizer:
    lr: 1.0e-3
