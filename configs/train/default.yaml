# Generic loop settings; each stage sets its learning rate (thesis: Adamax 1e-4 viewpoint, 1e-3 one-shot).
optimizer:
  _target_: torch.optim.Adamax
  lr: 1.0e-3
scheduler: null
epochs: null         # null: ${size.epochs}
max_steps: null      # null: ${size.max_steps}
batch_size: null     # null: ${size.batch_size}
grad_clip: 5.0
monitor: val/loss
monitor_mode: min
keep_last: 2
log_every: 1
progress: true
