# Camera-motion predictor (thesis §4.4, Eq. 4.15): context FC 128-64, action FC 32-7, meta-learning loss.
_target_: mimicam.models.motion_predictor.MotionPredictor
style_dim: 160
fg_dim: 64
bg_dim: 128
context_sizes: [128, 64]
action_hidden: 32
loss: proposed          # content term + style_weight * DTW-matched style term
style_weight: 0.7       # λ of Eq. 4.15
style_context: content  # the style term re-uses the content snippet's context embedding
dir_weight: 1.0
residual: true
