# Camera-motion prediction per style (thesis Table 4.8): proposed loss vs Duan et al. vs constant motion,
# on the runs motion/<method>/seed_<s> (each tested with the extractor its run was trained on).
_target_: mimicam.eval.motion.run
seeds: ${size.eval_seeds}
methods: [proposed, duan, literal]   # literal: the thesis-literal network (model=motion_predictor_literal)
split: test          # or all: every clip of a dataset built only for testing
pairs_per_clip: 3    # demo clips per content clip
