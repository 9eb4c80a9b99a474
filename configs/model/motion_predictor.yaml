# Camera-motion predictor (thesis §4.4, Eq. 4.15): context FC 128-64, action FC 32-7, meta-learning loss.
# The family's base and default ("proposed"); motion_predictor_duan / motion_predictor_literal inherit
# it (`defaults: [motion_predictor, _self_]`) and set only what differs.
_target_: mimicam.models.motion_predictor.MotionPredictor
variant: proposed            # what this run is called in checkpoints and reports (not a constructor argument)
style_dim: 160
fg_dim: 64
bg_dim: 128
context_sizes: [128, 64]
action_hidden: 32
loss: proposed          # content term + style_weight * DTW-matched style term
style_weight: 0.7       # λ of Eq. 4.15
style_context: content  # the style term re-uses the content snippet's context embedding
dir_weight: 1.0
residual: true          # predict the change of motion (starts as the constant-motion baseline)
motion_history: 2       # a_t and a_t - a_{t-1} into the action network (1: a_t only, as the thesis writes)
context_dropout: 0.5    # on C_t while training (small training sets)
history_noise: 0.0      # training only: a_t, a_t-1 shifted by N(0, this * motion_std) (closed-loop-like errors)
history_dropout: 0.0    # training only: share of pairs whose history is replaced by rest (ω 0)
demo_motion: true       # the action network also reads the DTW-matched demo snippet's motion a^s_t (onboard: the demo's
                        # label at the same progress); an addition to the thesis (issue 17). README (session 34): on the
                        # demo's 28 flight scenes, 3 seeds, proposed 0.48 -> 0.54, higher beyond the interval
unroll: 1               # decisions per training sample: > 1 adds the next ones on the predictor's own fed-back history
                        # (ω and direction; the measured size), a frame apart as onboard (README, session 35)
loss_units: motion      # the loss per the motions' training std (the thesis); delta: per their one-step changes' std
                        # (README, session 36)
