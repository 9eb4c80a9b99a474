"""Held-out rendered accuracy of style checkpoints (issue #16): every single-style clip of the chosen
splits of a built dataset, the whole clip classified as `task=real` and `task=style` do (snippets of 8,
stride 4, arg-max of the class probabilities), for any variant (also ones `task=style` does not look up
by identity, or a checkpoint trained on another dataset than the one evaluated). Beside each, the
majority class of the split and, from the second checkpoint on, the paired difference to the first with
its 95 % bootstrap interval over clips and verdict (eval.metrics.bootstrap_compare). With
`--min-confidence` (the real task's `min_confidence`), also the share of clips called uncertain: of the
style clips (wrongly), and of the dataset's clips of no style (rightly: `dataset=synthetic_random`, style -1).

    OMP_NUM_THREADS=1 .venv/bin/python bench/style_heldout.py --root /tmp/h16/built_real_preset/lerobot \\
        --ckpt /tmp/h16/ckpt/synth_real/style/fg_bg_att/seed_0 [--ckpt ...] [--splits test val | all]
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

from mimicam.core import checkpoint as ck
from mimicam.datasets import windows as W
from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval import metrics as M
from mimicam.eval.real import UNCERTAIN, classify


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--repo-id", default="mimicam/synthetic")
    ap.add_argument("--ckpt", nargs="+", required=True)
    ap.add_argument("--splits", nargs="+", default=["test", "val"], help="'all': every clip of the dataset at once")
    ap.add_argument("--json", default=None, help="write the per-clip calls here")
    ap.add_argument("--min-confidence", type=float, default=None,
                    help="also count the clips whose top probability is below this (task=real's uncertain)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    eps = W.load_episodes(args.root, args.repo_id, keys=["observation.fg", "observation.bg_motion", "style"])
    out = {}
    first: dict[str, list[float]] = {}
    for c in args.ckpt:
        model = ck.load_model(c)
        res = {}
        for split in args.splits:
            chosen = [e for e in eps if split in (e.split, "all") and e.single_style is not None]
            # the real task's call (eval.real.call_of): uncertain below the threshold; "top" is the arg-max either way
            calls = classify(model, chosen, args.min_confidence or 0.0)
            right = [STYLE_NAMES[e.single_style] == r["top"] for e, r in zip(chosen, calls)]
            wrong = [(e.clip_id, STYLE_NAMES[e.single_style], r["top"]) for e, r, ok in zip(chosen, calls, right)
                     if not ok]
            res[split] = {"n": len(chosen), "correct": int(sum(right)),
                          "accuracy": float(sum(right) / max(len(chosen), 1)), "wrong": wrong}
            styles = [e.single_style for e in chosen]
            majority = max(styles.count(k) for k in set(styles)) / len(styles) if styles else float("nan")
            res[split]["majority_class"] = majority
            line = f"{c} [{split}]: {sum(right)}/{len(chosen)} = {res[split]['accuracy']:.3f} (majority class {majority:.3f})"
            ok = [float(x) for x in right]
            if split in first:
                cmp = M.bootstrap_compare(ok, first[split], [e.clip_id for e in chosen])
                res[split]["vs_first"] = cmp
                line += f"; − the first {cmp['diff']:+.3f} [{cmp['ci'][0]:+.3f}, {cmp['ci'][1]:+.3f}] {cmp['verdict']}"
            else:
                first[split] = ok
            if args.min_confidence is not None:
                thr = args.min_confidence
                unsure = [r["call"] == UNCERTAIN for r in calls]
                none = [e for e in eps if split in (e.split, "all") and (e.data["style"] < 0).all()]
                none_unsure = [r["call"] == UNCERTAIN for r in classify(model, none, thr)]
                sure_right = int(sum(o and not u for o, u in zip(right, unsure)))
                res[split] |= {"uncertain": float(sum(unsure) / max(len(chosen), 1)), "right_and_sure": sure_right,
                               "no_style": {"n": len(none), "uncertain": int(sum(none_unsure))}}
                line += (f"; below {thr}: {sum(unsure)} of the style clips ({sure_right} right and sure), "
                         f"{sum(none_unsure)}/{len(none)} of the clips of no style")
            print(f"{line}; wrong: {wrong}")
        out[c] = res
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
