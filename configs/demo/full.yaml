# @package _global_
# Issue 15's evaluation at a size that decides, for about an hour on 2 CPU cores: the default demo's budgets
# (configs/demo/default.yaml) on 200 clips of the default world, every evaluated run over 3 seeds, a held-out evaluation set
# rendered apart (125 clips of another seed: >= 100 single-style, >= 20 mixed; every test task reads all of
# them) and issue 17's 40 flight demos (4 per style, 5 mixed combinations x 4) with the expert-labels yardstick.
# demo=thesis sizes the training data like the thesis instead (hours on a CPU).
defaults:
  - default
  - _self_
size:
  eval_seeds: 3
  n_clips: 200              # the default world's training clips (112 after the build's splits): the camera-motion
                            # predictor's 7-dim error on 110 unseen clips fell from -27 % (32 clips) to -44 % of constant
                            # motion's, scale -5 %, lower (README session 45)
demo:
  style_clips: 50           # the style world stays the default demo's (more of it: worse on the default world, session 38)
  viewpoint_steps: 1200      # every viewpoint run, professional and random (414 is 0.6 of an epoch of the 112 clips'
                            # tuples): screen error -18 % -> -27 % of keep-the-shot's (README session 46)
  data_dir: data/demo_full
  # every style run (ablations, seeds, held-out styles, curves) also trains on the default world's training clips
  # (the style world's 32 + 112), at 20 epochs: FG+BG+Att seed 0 on the 100 held-out clips 0.81 -> 0.95
  # (+0.14 [+0.07, +0.21]; 30 epochs: the same calls), real dev clips 5 -> 7 of 7 (README session 46)
  style_with_default_world: true
  train:
    style: [train.epochs=20]
  train_extra:
    style: ${demo.train.style}
  ckpt_dir: checkpoints/demo_full
  clip_curve: [12, 25]      # the learning curve against training clips (the style world's training split holds 32,
                            # the default world's 112)
  eval_set:                 # null in the default demo: its own test split
    n_clips: 125
    seed_offset: 100        # rendered with seed + this: no clip of it is a training clip's draw
    mixed_fraction: 0.2
  eval_overrides:
    - tasks.heldout.styles=[orbiting,follow]
    - tasks.planner.mn=[[3,3],[5,5]]
    - tasks.viewpoint.max_tuples_per_clip=100
    - tasks.flight.width=320
    - tasks.flight.height=240
    - tasks.flight.repeats=4
    - "tasks.flight.mixed=[[follow,orbiting],[super-dolly,orbiting],[fly-by,follow],[follow,super-dolly],[orbiting,fly-through]]"
    - tasks.flight.workers=2
    - "tasks.flight.policies=[proposed,duan,literal,constant,follow,best-view,expert,expert-labels]"
    - torch_threads=1
