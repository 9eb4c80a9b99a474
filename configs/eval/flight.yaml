# Closed-loop simulated field test (issue #7, thesis §4.4.3): the exported one-shot policy films a new
# synthetic scene from one demo clip per style (and mixed demos), scored against the demo, next to the
# baselines. `style_ckpt` / `motion_ckpt` / `duan_ckpt`: exported .pt files or checkpoint folders (exported
# on the fly); null = the runs found under `ckpt` (style fg_bg_att, motion proposed / duan, no held-out styles,
# lowest seed); nothing is trained: a missing model skips its policy with the mimicam-train command that makes it.
# Subject height, drone limits, safety radius, field of view and world come from configs/dataset/synthetic.yaml.
# Imitation score (issue #17): style success = the geometric test of the demo's style on the flown path
# relative to the subject (thresholds: datasets/synthetic/style_tests.py StyleThresholds, shared with the
# renderer's style checks), subject-frame path error, lost fraction minus the demo's; the learned judge
# uses the learned policies' style extractor (or style_ckpt) when there is one. Calibration of the
# model-free policies: `python -m mimicam.eval.flight.task <out> --seeds 4 --seconds 6`.
_target_: mimicam.eval.flight.task.run
styles: [fly-by, fly-through, follow, orbiting, super-dolly]
mixed: [[follow, orbiting]]   # more: [[follow, orbiting], [super-dolly, orbiting], ...]
repeats: 1             # demos per style and per mixed combination, each in new demo and flight scenes
workers: 1             # demos flown side by side, one process and one torch thread each (same numbers)
policies: [proposed, duan, literal, constant, follow, best-view, expert, expert-labels]   # expert-labels: the chain
                       # with a perfect predictor, constant: with the constant-motion one (a_t+1 = a_t, no model);
                       # add `dagger` (proposed retrained on its rollouts) when there is one
demo_segments: found   # a mixed demo's style changes for the learned policies: found by the style extractor's
                       # segmentation (what a user's demo gets), or gt: the demo scene's labels (a yardstick)
# top-level `+style_ckpt=...` (or `style_ckpt=...` once eval.yaml declares the keys) fills these
style_ckpt: ${oc.select:style_ckpt,null}
motion_ckpt: ${oc.select:motion_ckpt,null}
duan_ckpt: ${oc.select:duan_ckpt,null}
dagger_ckpt: ${oc.select:dagger_ckpt,null}
literal_ckpt: ${oc.select:literal_ckpt,null}
seconds: ${size.flight_seconds}
mixed_seconds: 4.0     # a mixed demo lasts max(seconds, mixed_seconds): two styles need >= 2 s each
width: ${size.width}
height: ${size.height}
fps: ${size.render_fps}
dataset_fps: ${size.dataset_fps}
seed: ${seed}
perception:            # GT backend on the live frames, as the builder's perception_gt options
  noise_px: 1.0
  dropout: 0.05
  miss_prob: 0.0
follow:                # active-track baseline
  distance: 6.0
  height: 1.5
best_view:             # thesis chapter 3 heuristic
  r0: 3.0
  k: 0.4
  ratio_min: 1.5
  min_height: 0.3
onboard:               # the learned policy's camera-motion estimation (export/runtime/camera_motion.next_waypoint)
  framing_weight: 4.0  # λ from size AND framing (0: size only, the thesis; it keeps a sideways camera still)
  coast: true          # target size 0 (subject out of the demo's frame): keep the current speed, do not hold
  radial_gain: 0.5     # share of the distance error to size s corrected along the line of sight per step (0: the
                       # thesis' point on the ray): holds an orbit's radius. README: with the predicted gimbal target
                       # it hurt the learned policies (proposed 0.50 -> 0.38); with the demo's framing it helps
  gimbal_target: demo  # where the PD gimbal keeps the subject: the demo's framing at the same progress (demo) or where
                       # the predicted orientation puts it (predicted, the thesis). README: with radial_gain 0.5, on the
                       # 600b346 demo's 28 scenes, proposed lost - demo's own 0.10 -> 0.03, style 0.50 -> 0.55 (n.s.)
  size_target: predicted # the on-screen size each step aims at: the predictor's (the thesis) or the demo's at the
                       # same progress (demo: size feedback, as gimbal_target=demo is for the position). README
                       # (session 34): 0.48 -> 0.46 over 3 seeds, not separable (fly-bys up, super-dollies down);
                       # ratio: the measured size times the demo's own change over the step (session 44: DAgger
                       # 0.59 -> 0.48, proposed 0.36 -> 0.34, neither separable; path error of proposed lower)
  segment_start: predicted # the motion each demo segment starts from: the policy's own, or the demo's there (demo:
                       # its (ω, direction) as a_t and a_t-1). README (session 44): DAgger 0.59 -> 0.43, proposed
                       # 0.36 -> 0.23, neither separable; the predictor turns back to its own within a step
  motion_feedback: predicted  # a_t given to the predictor: its own last (ω, direction) with the measured size;
                       # flown = the motion the drone flew (thesis), which feeds the gimbal's yaw corrections
                       # back as if they were the style's (README: lost vs demo 0.10 -> -0.03, beyond noise)
  speed_weight: 1.0    # pull of λ towards the current speed's step (0: none): far away a step barely changes the size.
                       # README: with the carry below expert-labels 0.75 -> 0.92 on 48 demos; proposed 0.30 -> 0.54
                       # in the demo's 28 (lost - demo's own +0.10)
  planner:             # every policy's min-snap segments; null limits: the demo drone's (synthetic.yaml), not 1.5 m/s
    v_max: null
    a_max: null
    segment_accel: carry  # rest: zero acceleration at each 0.25 s segment's ends (an orbit's turn then needs a
                       # bump per segment and spirals out); carry: constant-acceleration segments
    dv_share: 0.6      # velocity change per segment <= dv_share a_max dt (rest: 0.4, its bump peaks at ~2x)
scene: {}              # overrides of configs/dataset/synthetic.yaml for the demo and flight scenes; its motions share
                       # of BVH subjects (CMU walkers when ../shared/data/mocap is beside the clone) is what the training
                       # clips drew: `+tasks.flight.scene.motions.bvh_fraction=0` flies procedural subjects only
subject_speed_max: 1.4 # m/s, the flight's subject (walk/run) is slower than the planner's 1.5 m/s; null: any
video: true
progress: true
