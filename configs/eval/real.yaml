# Real-clip evaluation (issue #16): the style extractor trained on rendered clips names the style of every
# clip of a built real dataset; scored against human labels. `mimicam-eval task=real dataset.root=<built
# real dataset>/lerobot labels=<csv>`. Writes real/metrics.json, real/predictions.csv, real/confusion.png.
# Not part of task=all unless `labels` is set (then give the real dataset as tasks.real.root).
_target_: mimicam.eval.real.run
labels: ${oc.select:labels,null}          # csv `clip,style`: one of the five styles, `other`, or `a+b` (mixed)
style_ckpt: ${oc.select:style_ckpt,null}  # checkpoint (folder or training root); null: found under `ckpt`
                                          # (variant fg_bg_att, no held-out styles, lowest seed)
min_confidence: 0.6   # a clip whose largest class probability is below this is `uncertain`, not forced
root: null            # the real dataset; null: dataset.root
repo_id: null         # null: dataset.repo_id
segmentation:         # mixed clips: which styles the sliding-window segmentation finds (as tasks.style)
  half_window: 2
  smooth: 3
  min_len: 2
train_dataset:        # the rendered data named in the mimicam-train command of a missing extractor
  root: ${paths.built}/lerobot
  repo_id: mimicam/synthetic
