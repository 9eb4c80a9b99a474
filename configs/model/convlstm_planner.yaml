# Seq2Seq ConvLSTM planner (thesis §4.3, Tables 4.4 / 4.5): M inputs -> N future keypoint + flow maps.
_target_: mimicam.models.convlstm_planner.ConvLSTMPlanner
variant: default            # what this run is called in checkpoints and reports (not a constructor argument)
n_input: 5               # M
n_output: 5              # N
hidden_channels: 4       # ConvLSTM cell (Table 4.5: 10x5x4)
background_channels: [32, 64]   # Table 4.4 F-conv1 / F-conv2
alpha: 1.0               # flow MSE weight (Eq. 4.9)
beta: 0.3                # keypoint MSE weight
residual: true           # last observed maps + a correction (starts as copy-last); false: the thesis' absolute output
flow_base: fitted_epe     # the residual's flow start: a filter of the M observed frames fitted to the end-point error
                          # (fitted: least squares, before session 39; copy_last: the last frame). README, session 39
