# The camera-motion predictor with the network exactly as the thesis writes it (§4.4): the action
# network sees the context embedding and the current motion a_t only, predicts a_{t+1} directly (no
# residual), no dropout; trained with Eq. 4.15. Compared beside the default in Table 4.8.
_target_: mimicam.models.motion_predictor.MotionPredictor
style_dim: 160
fg_dim: 64
bg_dim: 128
context_sizes: [128, 64]
action_hidden: 32
loss: proposed
style_weight: 0.7
style_context: content
dir_weight: 1.0
residual: false
motion_history: 1
context_dropout: 0.0
