# Duan et al. one-shot imitation baseline as the thesis compares it (Table 4.8): same network, content term only.
defaults:
  - motion_predictor
  - _self_
variant: duan
loss: duan              # content action-prediction term only
