# Style classification of held-out clips for the four ablations (thesis Fig. 4.16, Table 4.7) and the
# segmentation of mixed-style clips, on the runs style/<variant>/seed_<s> (found by their `run` block).
_target_: mimicam.eval.style.run
variants: [fg_only, bg_only, fg_bg, fg_bg_att]
seeds: ${size.eval_seeds}
split: test
segmentation:        # eval/style.py segment_clip, in snippets (8 frames, stride 4)
  half_window: 2     # classify snippet i from snippets i-2..i+2
  smooth: 3          # moving average of the class probabilities
  min_len: 2         # the shortest segment
  method: changepoint  # change points of the probabilities, each part classified whole (window: the arg-max
                     # runs). README: on 24 held-out mixed clips boundary error 13.3 -> 6.5 frames, beyond noise
  max_segments: 4
  penalty: 1.0       # per change, in units of the BIC of a mean shift
