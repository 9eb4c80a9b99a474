# @package _global_
# Held-out-style extractor: the FG+BG+Att style extractor trained without the clips of some styles
# (every clip with a frame of them is dropped), for the one-shot test on an unseen style. The style ids
# (0 fly-by, 1 fly-through, 2 follow, 3 orbiting, 4 super-dolly) are required; the checkpoint's
# run.heldout_styles records them. `mimicam-eval task=plan` prints the exact commands, e.g.
#   mimicam-train experiment=train_heldout_style recipe.data.exclude_styles=[3] seed=0 \
#       ckpt_dir=checkpoints/heldout_orbiting/style/fg_bg_att/seed_0
defaults:
  - override /recipe: style
  - override /model: style_fg_bg_att
recipe:
  data:
    exclude_styles: ???
