"""A non-neural yardstick for the style extractor (issues #15, #16): clip statistics of the same inputs
(fg box / orientation and bg grid motion: means, spreads, mean frame-to-frame changes, first-to-last
change, divergence and curl of the grid) classified by a logistic regression fitted on the training
split. Whatever it gets right on the held-out clips, the inputs carry; where the extractor is below it,
the network is what fails. Prints the held-out accuracy overall and per subject motion, with and
without the orientation, and (with --real) the calls on real clips.

    OMP_NUM_THREADS=1 .venv/bin/python bench/style_probe.py --root data/demo/built/lerobot \\
        [--real data/my_clips/lerobot --labels ../shared/data/real/styles.csv] [--ckpt <style checkpoint>]
"""

from __future__ import annotations

import argparse
import json
import os
from collections import Counter
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from mimicam.datasets import windows as W
from mimicam.datasets.geometry import STYLE_NAMES

FG, BG = "observation.fg", "observation.bg_motion"


def clip_statistics(fg: np.ndarray, bg: np.ndarray, orientation: bool = True) -> np.ndarray:
    """(43,) statistics of one clip: fg (T, 6), bg (T, 2, 8, 8); orientation False zeroes cos θ, sin θ."""
    fg = np.asarray(fg, float).copy()
    if not orientation:
        fg[:, 4:] = 0.0
    g = np.asarray(bg, float).reshape(len(fg), 2, 8, 8)
    d = np.diff(fg, axis=0)
    m = g.reshape(len(fg), 2, 64)
    xs = np.linspace(-1.0, 1.0, 8)
    div = (g[:, 0] * xs[None, None, :]).mean((1, 2)) + (g[:, 1] * xs[None, :, None]).mean((1, 2))
    curl = (g[:, 1] * xs[None, None, :]).mean((1, 2)) - (g[:, 0] * xs[None, :, None]).mean((1, 2))
    parts = [fg.mean(0), fg.std(0), np.abs(d).mean(0), d.mean(0), fg[-1] - fg[0],
             m.mean(2).mean(0), m.mean(2).std(0), np.abs(m.mean(2)).mean(0), m.std(2).mean(0),
             [div.mean(), div.std(), curl.mean(), curl.std(), np.abs(div).mean()]]
    return np.concatenate([np.ravel(p) for p in parts])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True, help="built rendered dataset (lerobot folder)")
    ap.add_argument("--repo-id", default="mimicam/synthetic")
    ap.add_argument("--source", default=None, help="the rendered clips' folder (meta.json per clip): per-motion rows")
    ap.add_argument("--real", default=None, help="built real dataset (lerobot folder)")
    ap.add_argument("--labels", default=None, help="clip,style csv of the real clips")
    ap.add_argument("--ckpt", nargs="*", default=[], help="style checkpoints to score on the same clips")
    args = ap.parse_args()
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    eps = [e for e in W.load_episodes(args.root, args.repo_id, keys=[FG, BG, "style"]) if e.single_style is not None]
    train = [e for e in eps if e.split == "train"]
    held = [e for e in eps if e.split != "train"]
    if not train or not held:
        raise SystemExit(f"{args.root}: needs single-style clips in train and in val/test (has {len(train)} / {len(held)})")
    y_tr = np.array([e.single_style for e in train])
    y_te = np.array([e.single_style for e in held])
    src = Path(args.source) if args.source else None
    kinds = [(json.loads((src / "clips" / e.clip_id / "meta.json").read_text())["motion"].split("/")[0]
              if src and (src / "clips" / e.clip_id / "meta.json").is_file() else "?") for e in held]
    kinds = ["bvh" if k.startswith("bvh") else k for k in kinds]
    real = W.load_episodes(args.real, "mimicam/real", keys=[FG, BG]) if args.real else []
    labels = {}
    if args.labels:
        from mimicam.eval.real import read_labels

        labels = {k: v["label"] for k, v in read_labels(args.labels).items()}

    def report(name: str, pred: np.ndarray) -> None:
        ok = pred == y_te
        by = Counter(kinds)
        rows = ", ".join(f"{k} {int(ok[np.array(kinds) == k].sum())}/{n}" for k, n in sorted(by.items()))
        print(f"{name}: held-out {int(ok.sum())}/{len(ok)} = {ok.mean():.3f} ({rows})")

    print(f"{args.root}: {len(train)} training, {len(held)} held-out single-style clips; "
          f"majority class {np.bincount(y_te).max() / len(y_te):.3f}")
    for orientation in (True, False):
        X_tr = np.stack([clip_statistics(e.data[FG], e.data[BG], orientation) for e in train])
        X_te = np.stack([clip_statistics(e.data[FG], e.data[BG], orientation) for e in held])
        clf = make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=5000)).fit(X_tr, y_tr)
        tag = "clip statistics + logistic regression" + ("" if orientation else ", no orientation")
        report(tag, clf.predict(X_te))
        if real:
            calls = clf.predict(np.stack([clip_statistics(e.data[FG], e.data[BG], orientation) for e in real]))
            right = sum(labels.get(e.clip_id) == STYLE_NAMES[c] for e, c in zip(real, calls))
            n = sum(labels.get(e.clip_id) in STYLE_NAMES for e in real)
            print(f"  real: {right}/{n} single-style clips named; " + " ".join(
                f"{e.clip_id}:{labels.get(e.clip_id, '?')}->{STYLE_NAMES[c]}" for e, c in zip(real, calls)))
    if args.ckpt:
        import torch

        from mimicam.core import checkpoint as ck
        from mimicam.eval.real import classify

        torch.set_num_threads(1)
        for c in args.ckpt:
            calls = classify(ck.load_model(c), held, 0.0)
            report(f"style extractor {c}", np.array([STYLE_NAMES.index(r["top"]) for r in calls]))


if __name__ == "__main__":
    main()
