# @package _global_
# The camera-motion predictor as the thesis' text describes it, for comparison with the default:
# the action network sees a_t only (no previous motion), absolute outputs (no residual), no dropout.
#   mimicam-train experiment=train_motion_thesis_literal stage.data.style_ckpt=checkpoints/style
defaults:
  - override /stage: motion
model:
  residual: false
  motion_history: 1
  context_dropout: 0.0
ckpt_dir: checkpoints/motion_thesis_literal
