"""Segmentation of held-out mixed clips by style checkpoints (issue #15): every mixed clip of a built
dataset segmented as `task=style` does (eval/style.py `evaluate_segmentation`, options of
configs/eval/style.yaml `segmentation`), with its frame accuracy, boundary error (frames) and segments
named right (majority of the predicted frames); and, apart from the boundaries, the share of the true
segments (runs of one style, >= 2 snippets, as `recipe.data.mixed_segments` cuts them) the extractor
names right when each is classified whole. From the second checkpoint on, the paired difference to the
first with its 95 % bootstrap interval over clips (eval.metrics.bootstrap_compare). A `--ckpt` of
several comma-separated checkpoints (the seeds of one configuration) is scored per clip on the mean over
them, and printed with the mean ± std of its members.

    OMP_NUM_THREADS=1 .venv/bin/python bench/style_segmentation.py --root /tmp/mx/built/lerobot \\
        --ckpt <style checkpoint>[,<another seed>...] [--ckpt ...] [--json out.json]

A held-out mixed set: `mimicam-synth size.n_clips=24 dataset.mixed_fraction=1.0 seed=11` and
`mimicam-build ... dataset.splits.val_fraction=0 dataset.splits.test_fraction=1.0`.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from omegaconf import OmegaConf

from mimicam.core import checkpoint as ck
from mimicam.datasets import windows as W
from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval import metrics as M
from mimicam.eval.real import classify
from mimicam.eval.style import evaluate_segmentation
from mimicam.models.style_extractor import SNIPPET_LENGTH, SNIPPET_STRIDE

SEGMENTATION = Path(__file__).resolve().parents[1] / "configs" / "eval" / "style.yaml"


def score(model, eps, parts, seg_cfg, root: str) -> dict:
    """Per mixed clip: frame accuracy, boundary error; segments right; per true segment: named right."""
    seg = evaluate_segmentation(model, eps, **seg_cfg)
    if not seg["n_clips"]:
        raise SystemExit(f"{root}: no mixed clip to segment (labelled with >= 2 styles, >= 8 frames)")
    calls = classify(model, parts, 0.0)
    return {"clip_ids": [c["clip_id"] for c in seg["per_clip"]],
            "frame_accuracy": [c["frame_accuracy"] for c in seg["per_clip"]],
            "boundary_error": [c["boundary_error"] for c in seg["per_clip"]],
            "segments": [seg["segment_classification"]["accuracy"]],
            "parts": [float(r["top"] == STYLE_NAMES[p.single_style]) for p, r in zip(parts, calls)]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--repo-id", default="mimicam/synthetic")
    ap.add_argument("--ckpt", nargs="+", action="extend", required=True)  # repeated: every one kept
    ap.add_argument("--json", default=None, help="write the per-clip scores here")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    seg_cfg = OmegaConf.to_container(OmegaConf.load(SEGMENTATION).segmentation)
    eps = W.load_episodes(args.root, args.repo_id, keys=["observation.fg", "observation.bg_motion", "style"])
    two = W.snippet_last_frame(1, SNIPPET_LENGTH, SNIPPET_STRIDE) + 1
    parts = [p for e in eps if e.single_style is None for p in W.segment_episodes(e, two)]
    part_clip = [p.clip_id.split("#")[0] for p in parts]
    out, first = {}, None
    for group in args.ckpt:
        members = [score(ck.load_model(c), eps, parts, seg_cfg, args.root) for c in group.split(",")]
        cur = {k: np.mean([m[k] for m in members], axis=0) for k in ("frame_accuracy", "boundary_error", "parts")}
        clip_ids = members[0]["clip_ids"]

        def stat(key: str) -> str:
            vals = [float(np.mean(m[key])) for m in members]
            return f"{np.mean(vals):.3f}" + (f" ± {np.std(vals):.3f}" if len(vals) > 1 else "")

        line = (f"{group}: {len(clip_ids)} mixed clips, frame accuracy {stat('frame_accuracy')}, boundary error "
                f"{stat('boundary_error')} frames, segments right {stat('segments')}; given the true boundaries "
                f"{stat('parts')} of {len(parts)}")
        res = {"n_clips": len(clip_ids), "members": [{k: v for k, v in m.items() if k != "clip_ids"} for m in members]}
        if first is None:
            first = cur
        else:
            for key, ids in (("frame_accuracy", clip_ids), ("boundary_error", clip_ids), ("parts", part_clip)):
                cmp = M.bootstrap_compare(cur[key], first[key], ids)
                res[f"vs_first_{key}"] = cmp
                line += f"\n  {key} − the first {cmp['diff']:+.3f} [{cmp['ci'][0]:+.3f}, {cmp['ci'][1]:+.3f}] {cmp['verdict']}"
        print(line, flush=True)
        out[group] = res
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
