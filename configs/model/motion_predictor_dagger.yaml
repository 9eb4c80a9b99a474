# The proposed predictor retrained with DAgger rollouts (issue #17): the same network and loss; its training
# content adds the labelled rollouts of `mimicam-eval task=rollouts` (recipe.data.extra_roots=[...]).
defaults:
  - motion_predictor
  - _self_
variant: dagger
