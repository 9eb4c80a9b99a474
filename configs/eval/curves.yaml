# Learning curves (issue #15): validation metric and training loss vs step of every run under `ckpt`,
# from the history each checkpoint's training state keeps (eval/curves.py); nothing is trained.
_target_: mimicam.eval.curves.run
