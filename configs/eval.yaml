# Top-level config of `mimicam-eval task=<style|motion|heldout|viewpoint|planner|flight|real|curves|rollouts|report|all|plan> ckpt=...`.
# Every task config is loaded under tasks.<name> (override e.g. tasks.style.seeds=5); `ckpt` is the folder
# of the runs mimicam-train made, found by the `run` block of their config.json. Evaluation trains nothing:
# what is missing is listed with its mimicam-train command (missing_runs.md); `task=plan` prints them all.
defaults:
  - common
  - dataset: lerobot
  - eval@tasks.style: style
  - eval@tasks.motion: motion
  - eval@tasks.heldout: heldout
  - eval@tasks.viewpoint: viewpoint
  - eval@tasks.planner: planner
  - optional eval@tasks.flight: flight
  - eval@tasks.rollouts: rollouts
  - eval@tasks.real: real
  - eval@tasks.curves: curves
  - eval@tasks.report: report
  - _self_
  - optional experiment: null
  - optional debug: null
command: eval
task: all            # one of tasks.*, `all` (every task but report, then the report; `real` only when `labels`
                     # is set) or `plan` (print the mimicam-train commands of every run the tasks need; found
                     # ones commented out)
ckpt: null           # folder with checkpoints of mimicam-train (searched recursively; layout: eval/runs.py)
style_ckpt: null     # task=flight: exported .pt or checkpoint of the style extractor (null: found under ckpt);
                     # task=real: its checkpoint (folder or training root)
labels: null         # task=real: csv `clip,style` of human labels (e.g. ../shared/data/real/styles.csv)
motion_ckpt: null    # task=flight: motion predictor (proposed loss)
duan_ckpt: null      # task=flight: motion predictor trained with the Duan et al. loss
dagger_ckpt: null    # task=flight: the proposed predictor retrained on DAgger rollouts (task=rollouts)
torch_threads: null  # e.g. 1 on a busy CPU: the small LSTMs ran ~100x faster with 1 thread than 2 (measured)
