# Top-level config of `mimicam-train`. Pick the recipe with `recipe=<viewpoint|planner|style|motion>`;
# the recipe selects its model and optimiser settings (override either with model=... / train=...).
defaults:
  - common
  - dataset: lerobot
  - model: style
  - train: default
  - recipe: style
  - _self_
  - optional experiment: null
  - optional debug: null
command: train
resume: false        # continue from <ckpt_dir>/last (optimizer, scheduler, step and RNG states)
overwrite: false     # start over even if ckpt_dir holds a run
ckpt_dir: checkpoints/${recipe.name}
