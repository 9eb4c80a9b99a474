# ConvLSTM planner (thesis §4.3): flow EPE / keypoint-map error per horizon step for several (M, N),
# against copy-last-frame, on the runs planner/M<m>_N<n>/seed_<s>. root: dataset with images + maps
# (null: dataset.root).
_target_: mimicam.eval.planner.run
root: null
mn: [[3, 3], [5, 5], [8, 5]]
seeds: 1
split: test
