# Constant-motion baseline: predicts a_{t+1} = a_t (no parameters), for eval.
_target_: mimicam.models.motion_predictor.ConstantMotionBaseline
variant: constant            # what this run is called in checkpoints and reports (not a constructor argument)
