# @package _global_
# The default demo, sized for about 20 minutes on 2 CPU cores after the install. Knobs that trade time
# for quality: size.n_clips / size.clip_seconds (data), demo.pose_source (sfm: SfM labels for every
# clip, ~7 s a 32-frame clip on 2 cores), demo.sfm_check.clips, size.epochs (training), size.eval_seeds,
# tasks.* of the evaluation (held-out styles, M/N choices, flight demos) and size.flight_seconds.
size:
  n_clips: 50
  clip_seconds: 12.0
  workers: 2
  epochs: 30
  max_steps: null
  batch_size: 32
  eval_seeds: 1
  flight_seconds: 6.0
demo:
  data_dir: data/demo
  ckpt_dir: checkpoints/demo
  # clips rendered at the dataset rate (the builder samples them at it; null: size.render_fps, 2.2x the
  # synth time for the same built dataset)
  synth_fps: ${size.dataset_fps}
  # the rendered world of the style extractor's training clips (every style run; null: the demo's own clips):
  # synthetic_real covers real aerial footage (issue 16: farther, higher, other lenses, faster subjects, water,
  # other people, compression). The other stages train on the default world's clips, where the flight flies
  # (README: trained on synthetic_real too, the flight's path error rose beyond its interval)
  style_dataset: synthetic_real
  style_clips: null         # clips of that world (null: size.n_clips)
  style_with_default_world: false  # every style run also trains on the default world's training clips
  random_clips: 12
  # Training labels from GT poses keeps the demo short; the SfM path runs on `sfm_check` clips (one
  # per style) and its label-accuracy report lands in <data_dir>/built_sfm/label_accuracy.md.
  pose_source: gt
  sfm_check:
    clips: 5
    seconds: 8.0
  clip_curve: []            # training-clip counts of the learning curve against data (task=curves): the pipeline's
                            # extractor and predictor on that many clips each (off here: 1-2 min per point)
  only: null                # a list of step names to run only those (e.g. [eval])
  eval_set: null            # {n_clips, seed_offset, mixed_fraction}: test on a held-out set rendered apart (demo=full)
  jobs: 2                   # training / export steps side by side, one thread each, once what they read
                            # is done (eval/demo.py run_steps); 1 = one step at a time with torch's threads
  build_overrides: [dataset.splits.test_fraction=0.3]   # >= 2 test clips per style for one-shot pairs
  # both viewpoint runs (professional and random camera, compared in the evaluation) train this many steps:
  # equal budgets (issue 15); 2 epochs of the professional clips' tuples (621, 3 epochs, gave the same
  # 4.6 px / 1.21 m vs 5.0 / 1.30 on the a567141 demo's data)
  viewpoint_steps: 414
  # mimicam-train overrides per recipe of the pipeline's own models (style FG+BG+Att, motion proposed and
  # Duan et al., viewpoint on professional clips, planner at the model's M/N; seed = `seed`): exported,
  # flown, and evaluated where the evaluation needs them
  train:
    style: []                 # size.epochs (30); 60 before: -0.02 [-0.05, 0.00] on 95 unseen clips, 2.3 min more
    motion: [train.epochs=20]
    viewpoint: [train.epochs=1000, "train.max_steps=${demo.viewpoint_steps}", recipe.data.max_tuples_per_clip=100]
    planner: [train.max_steps=25, train.batch_size=8]   # the M3/N3 run's budget (equal budgets, issue 15)
  # ... of every other run the evaluation needs (ablations, seeds, held-out styles, M/N choices, random
  # camera): one mimicam-train per run of `mimicam-eval task=plan`, at `size.*` plus these
  train_extra:
    style: []                  # the ablations and held-out runs at the FG+BG+Att run's budget (issue 15)
    motion: [train.epochs=20]
    viewpoint: [train.epochs=1000, "train.max_steps=${demo.viewpoint_steps}", recipe.data.max_tuples_per_clip=100]
    planner: [train.max_steps=25, train.batch_size=8]
  # DAgger (issue #17): `rounds` of rollouts per style (new flight scenes, task=rollouts) flown by the latest
  # predictor, each state labelled with the scripted camera's own next motion (horizon 0), then the predictor
  # retrained on all rollouts so far (demo.train.motion); the last one flies as the `dagger` policy; per_style 0 = off
  dagger:
    per_style: 4
    rounds: 2
    horizon: 0
    # overrides of demo.train.motion for the DAgger trainings: 60 epochs instead of 20 (README session 44: over 3
    # training seeds on the 28 flight demos path error 0.302 -> 0.282 and lost - demo's own 0.070 -> 0.032, both
    # lower beyond the interval; style success 0.48 -> 0.50, not separable)
    train: [train.epochs=60]
  # real clips named by the demo's style extractor (task=real, issue 16; report.md's real section and the
  # headline): a folder as `mimicam-build dataset=build_folder source=` reads it, with `labels` (null:
  # <source>/styles.csv, `clip,style` per clip). auto: ../shared/data/real beside the clone when it is there;
  # null: off. The build runs side by side with the trainings (~4 min of one core for 9 clips of 10 s)
  real:
    source: auto
    labels: null
    # the builder's SfM at a smaller image size, on one core beside the trainings: task=real reads no camera
    # labels (at 1024 px on both cores the 9 dev clips' build took 251 s, and the demo 18.2 min)
    camera: {max_image_size: 640}
  eval_overrides:           # of the evaluation, and so of the runs it needs (torch_threads: of those trainings too)
    - tasks.heldout.styles=[orbiting,follow]
    - tasks.planner.mn=[[3,3],[5,5]]
    - tasks.viewpoint.max_tuples_per_clip=100
    - tasks.flight.width=320
    - tasks.flight.height=240
    - tasks.flight.repeats=4          # issue #17's scale: 4 demos per style (20) and 2 mixed combinations (8)
    - "tasks.flight.mixed=[[follow,orbiting],[super-dolly,orbiting]]"
    - tasks.flight.workers=2
    # expert-labels (the chain flying the scripted camera's labels, a yardstick of the chain, not a policy)
    # flies in demo=full: 28 flights less here
    - "tasks.flight.policies=[proposed,duan,literal,constant,follow,best-view,expert]"
    - torch_threads=1
