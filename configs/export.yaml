# Top-level config of `mimicam-export ckpt=<checkpoint dir> [out=<dir>]`.
defaults:
  - common
  - export: torchscript
  - _self_
  - optional experiment: null
  - optional debug: null
command: export
ckpt: ???          # checkpoint folder (config.json + model.safetensors) or a root with a `last` pointer
which: last        # pointer followed when `ckpt` is a checkpoint root: last | best
out: null          # output folder; default <ckpt>/export
name: null         # file stem; default the checkpoint's stage (or the model class)
