"""How far the style extractor's foreground input moves between rendered and real clips, per `fg_frame`
(issue #16): the six fg dims of every snippet frame as the network reads them (before its normalisation).

    .venv/bin/python bench/fg_frames.py --rendered <built rendered dataset> --real <built real dataset> \
        [--out data/fg_frames.png]

Both roots are LeRobot datasets made by `mimicam-build` (rendered: `mimicam/synthetic`, real:
`mimicam/real`, override with --rendered-repo / --real-repo). Prints per frame and dim the Wasserstein-1
distance between the rendered and the real distribution over the real one's spread (0: the same), and
draws the histograms.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import torch
from scipy.stats import wasserstein_distance

from mimicam.datasets.windows import fg_bg_snippets, load_episodes
from mimicam.models.style_extractor import FG_FRAMES, StyleExtractor

DIMS = ["cx", "cy", "w", "h", "cos θ", "sin θ"]


def fg_snippets(root: Path, repo_id: str) -> torch.Tensor:
    """The fg snippets of every clip, stacked: (S, 8, 6)."""
    eps = load_episodes(root, repo_id, keys=["observation.fg", "observation.bg_motion"])
    if not eps:
        raise SystemExit(f"fg_frames: no episodes in {root} ({repo_id})")
    return torch.from_numpy(np.concatenate([fg_bg_snippets(e)[0] for e in eps]))


def in_frame(snippets: torch.Tensor, fg_frame: str) -> np.ndarray:
    """Every frame of every snippet in `fg_frame`: (N, 6)."""
    return StyleExtractor(fg_frame=fg_frame).fg_in_frame(snippets).reshape(-1, 6).numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rendered", type=Path, required=True)
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--rendered-repo", default="mimicam/synthetic")
    ap.add_argument("--real-repo", default="mimicam/real")
    ap.add_argument("--out", type=Path, default=Path("data/fg_frames.png"))
    args = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(FG_FRAMES), 6, figsize=(18, 3 * len(FG_FRAMES)))
    print("fg_frame       " + " ".join(f"{d:>7s}" for d in DIMS) + "   (W1 / real spread)")
    rendered, real_clips = fg_snippets(args.rendered, args.rendered_repo), fg_snippets(args.real, args.real_repo)
    for i, frame in enumerate(FG_FRAMES):
        ren, real = in_frame(rendered, frame), in_frame(real_clips, frame)
        w = [wasserstein_distance(ren[:, j], real[:, j]) / max(real[:, j].std(), 1e-6) for j in range(6)]
        print(f"{frame:14s} " + " ".join(f"{x:7.2f}" for x in w))
        for j, ax in enumerate(axes[i]):
            lo, hi = np.percentile(np.concatenate([ren[:, j], real[:, j]]), [1, 99])
            bins = np.linspace(lo, hi + 1e-6, 40)
            ax.hist(ren[:, j], bins, density=True, alpha=0.5, label=f"rendered ({len(ren)})")
            ax.hist(real[:, j], bins, density=True, alpha=0.5, label=f"real ({len(real)})")
            ax.set_title(f"{frame}: {DIMS[j]}  W1/σ {w[j]:.2f}", fontsize=9)
        axes[i, 0].legend(fontsize=7)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"plot: {args.out}")


if __name__ == "__main__":
    main()
