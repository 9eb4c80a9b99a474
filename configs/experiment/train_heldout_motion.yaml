# @package _global_
# Held-out-style motion predictor: trained without the clips of some styles, on the extractor trained
# without them (train_heldout_style). Styles and extractor are required; `model=` picks the method
# (motion_predictor, motion_predictor_duan, motion_predictor_literal). For example
#   mimicam-train experiment=train_heldout_motion recipe.data.exclude_styles=[3] seed=0 \
#       recipe.data.style_ckpt=checkpoints/heldout_orbiting/style/fg_bg_att/seed_0 \
#       ckpt_dir=checkpoints/heldout_orbiting/motion/proposed/seed_0
defaults:
  - override /recipe: motion
  - override /model: motion_predictor
recipe:
  data:
    exclude_styles: ???
    style_ckpt: ???
