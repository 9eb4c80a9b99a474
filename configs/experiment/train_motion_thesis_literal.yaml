# @package _global_
# The camera-motion predictor as the thesis' text describes it (model=motion_predictor_literal), for
# comparison with the default: a_t only into the action network, absolute outputs, no dropout.
#   mimicam-train experiment=train_motion_thesis_literal recipe.data.style_ckpt=checkpoints/style
defaults:
  - override /recipe: motion
  - override /model: motion_predictor_literal
ckpt_dir: checkpoints/motion_literal
