# Viewpoint prediction (thesis Table 4.2): trained on professional (dataset.root) vs random-camera clips,
# tested on the professional test clips (runs viewpoint/<professional|random>/seed_<s>, matched by the
# dataset they were trained on; K and the window length come from each checkpoint's model config).
# random_root: a LeRobot dataset built from random-camera clips:
#   mimicam-synth dataset=synthetic_random out_dir=data/synthetic_random
#   mimicam-build dataset.source=data/synthetic_random build_root=data/built_random  (-> data/built_random/lerobot)
_target_: mimicam.eval.viewpoint.run
random_root: null
train_root: null    # the professional runs' training dataset, when the test clips are another dataset's (split=all on unseen clips); null: dataset.root
seeds: ${size.eval_seeds}
split: test
width: ${size.width}     # frame size of the dataset, for the pixel error
height: ${size.height}
max_tuples_per_clip: 400
