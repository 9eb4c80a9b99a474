# Held-out styles: train extractor + predictor on four styles, test one-shot on the fifth, for each style.
_target_: mimicam.eval.motion.run_heldout
styles: [fly-by, fly-through, follow, orbiting, super-dolly]
seeds: 1             # 5 held-out choices x seeds x (extractor + predictor) trainings
methods: [proposed]
split: test
pairs_per_clip: 3
train_missing: true
