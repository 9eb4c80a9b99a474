# The camera-motion predictor with the network exactly as the thesis writes it (§4.4): the action
# network sees the context embedding and the current motion a_t only (not the demo's motion), predicts
# a_{t+1} directly (no residual), no dropout; trained with Eq. 4.15. Compared beside the default in Table 4.8.
defaults:
  - motion_predictor
  - _self_
variant: literal
residual: false
motion_history: 1
context_dropout: 0.0
demo_motion: false
