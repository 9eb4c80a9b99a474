# Viewpoint predictor (thesis §4.2): K = 5 past shots, 512-unit LSTMs, Luong general attention.
# The optimiser (Adamax; lr in configs/recipe/viewpoint.yaml) belongs to the train config.
_target_: mimicam.models.viewpoint_lstm.ViewpointLSTM
variant: default            # what this run is called in checkpoints and reports (not a constructor argument)
hidden_size: 512
history: 5
num_layers: 1
min_window: 20   # shortest sliding window (frames); shot_desired offset >= min_window - history
residual: true   # the output is the change from the last past shot (zero at the start: keep the shot); false: the thesis' absolute output
step_norm: true  # the change per frame in its own units: input, residual and loss (README, session 36); false: Eq. 4.3's units only
loss: norm       # the screen and position errors' lengths, as scored (mse: the thesis' squared error). On 110 unseen
                 # clips, 3 seeds: screen -5 % [-7 %, -4 %], position -2 % [-4 %, -1 %] against mse (README, session 39)
