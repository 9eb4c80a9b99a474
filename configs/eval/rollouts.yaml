# DAgger rollouts (issue #17, eval/flight/rollouts.py): the learned policy flies `per_style` new scenes per
# style (seeds apart from the flight evaluation's) and each visited state is labelled with the scripted
# camera's motion in the same scene (`horizon`); written as a LeRobot dataset (`out_root`, default
# <run>/rollouts/lerobot).
# Not part of task=all: `mimicam-eval task=rollouts ckpt=<runs> [motion_ckpt=...]`, then
# `mimicam-train recipe=motion recipe.data.extra_roots=[<out_root>]`. Scenes, perception and the onboard
# chain are the flight task's (tasks.flight; null: those of configs/eval/flight.yaml).
_target_: mimicam.eval.flight.rollouts.run
out_root: null
styles: ${oc.select:tasks.flight.styles,null}
mixed: []             # style combinations flown per_style times each, one episode per segment, the later ones
                       # starting where the earlier style left the drone (null: tasks.flight.mixed). README: on
                       # the demo's 28 flight demos two rounds with them 0.48 vs 0.55 without (not separable)
per_style: 4
mixed_seconds: ${oc.select:tasks.flight.mixed_seconds,4.0}
horizon: 0             # 0: the scripted camera's own next motion at that time, a_t as given onboard (README:
                       # two rounds 0.33 -> 0.50 style success); N >= 1: the motion that rejoins the scripted
                       # path in N decisions (8 = 2 s; one round did not help; see rollouts.py)
labels: scripted       # scripted: the scripted camera's path (horizon); teacher: the style re-planned from each flown
                       # state (eval/flight/teacher.py: what the style's camera does from where the drone is)
policy: proposed       # the policy that flies: proposed or duan (a learned one), or expert-labels (the chain on the
                       # scripted labels, no model: DAgger's first, beta = 1 round). README (session 44): a round of
                       # these before the two learned rounds, 60 epochs: 0.39 / 0.38 against 0.48 / 0.54 (seeds 0 / 1)
style_ckpt: ${oc.select:style_ckpt,null}
motion_ckpt: ${oc.select:motion_ckpt,null}
seconds: ${oc.select:tasks.flight.seconds,${size.flight_seconds}}
width: ${oc.select:tasks.flight.width,${size.width}}     # the flight task's frames: the features the policy sees there
height: ${oc.select:tasks.flight.height,${size.height}}
fps: ${oc.select:tasks.flight.fps,${size.render_fps}}
dataset_fps: ${oc.select:tasks.flight.dataset_fps,${size.dataset_fps}}
seed: ${seed}
perception: ${oc.select:tasks.flight.perception,null}
onboard: ${oc.select:tasks.flight.onboard,null}
scene: ${oc.select:tasks.flight.scene,null}
workers: ${oc.select:tasks.flight.workers,1}  # rollouts flown side by side, one process each
progress: true
