# @package _global_
# A thesis-sized run (146 clips, 97 train / 49 test in the thesis; here 150 synthetic clips of 20 s, SfM labels
# for every clip): hours on a CPU, minutes on a GPU machine. `demo=full` is the one sized for 2 CPU cores.
size:
  n_clips: 150
  clip_seconds: 20.0
  workers: 2
  epochs: 60
  max_steps: null
  batch_size: 32
  eval_seeds: 3
  flight_seconds: 20.0
demo:
  data_dir: data/demo_full
  ckpt_dir: checkpoints/demo_full
  # clips rendered at the dataset rate (the builder samples them at it; null: size.render_fps, 2.2x the
  # synth time for the same built dataset)
  synth_fps: ${size.dataset_fps}
  style_dataset: synthetic_real   # the style runs' rendered world, as configs/demo/default.yaml says why
  random_clips: 50
  pose_source: sfm          # SfM labels for every clip
  sfm_check:
    clips: 0                # every clip already goes through SfM
    seconds: 8.0
  clip_curve: [12, 25, 50]  # the learning curve against the number of training clips (task=curves; all: the main run)
  only: null
  jobs: 2                   # training / export steps side by side (eval/demo.py run_steps)
  build_overrides: []
  train:
    style: [train.epochs=100]
    motion: [train.epochs=60]
    viewpoint: [train.epochs=10]
    planner: [train.epochs=10, train.batch_size=8]
  train_extra:              # the evaluation's other runs: at size.* (epochs 60)
    style: []
    motion: []
    viewpoint: []
    planner: []
  dagger:                   # DAgger rounds as the default demo's, with more rollouts per style
    per_style: 8
    rounds: 2
    horizon: 0
  eval_overrides:           # issue #17's flight scale: >= 4 demos per style (20) and 5 mixed combinations (x 4)
    - tasks.flight.repeats=4
    - tasks.flight.workers=2
    - "tasks.flight.mixed=[[follow,orbiting],[super-dolly,orbiting],[fly-by,follow],[follow,super-dolly],[orbiting,fly-through]]"
