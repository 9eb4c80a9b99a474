# Held-out styles: extractor + predictor trained on four styles (runs heldout_<style>/style|motion/...,
# `mimicam-train experiment=train_heldout_style|train_heldout_motion`), tested one-shot on the fifth.
_target_: mimicam.eval.motion.run_heldout
styles: [fly-by, fly-through, follow, orbiting, super-dolly]
seeds: 1             # 5 held-out choices x seeds x (extractor + predictor) runs
methods: [proposed]
split: test
pairs_per_clip: 3
