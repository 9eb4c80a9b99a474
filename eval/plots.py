"""Insight plots of the evaluation (matplotlib figures; the caller saves / logs them).

Confusion matrices (thesis Fig. 4.16), attention weights over time (Fig. 4.4 / 4.17), the DTW warping
path between two clips of one style with matched snippets (Fig. 4.14), per-style bar charts,
per-horizon-step curves and mixed-clip segmentation timelines.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.models.style_extractor import SNIPPET_LENGTH, SNIPPET_STRIDE


def confusion_matrices(cms: dict[str, np.ndarray], names: Sequence[str] = STYLE_NAMES, title: str = ""):
    """One row-normalised confusion-matrix panel per model (dict label -> (C, C) counts)."""
    n = max(len(cms), 1)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.6), squeeze=False)
    for ax, (label, cm) in zip(axes[0], cms.items()):
        cm = np.asarray(cm, np.float64)
        s = cm.sum(1, keepdims=True)
        norm = np.divide(cm, s, out=np.zeros_like(cm), where=s > 0)
        ax.imshow(norm, vmin=0, vmax=1, cmap="Blues")
        for i in range(len(names)):
            for j in range(len(names)):
                ax.text(j, i, f"{norm[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if norm[i, j] > 0.5 else "black")
        acc = np.trace(cm) / max(cm.sum(), 1)
        ax.set_title(f"{label} (acc {acc:.2f})", fontsize=9)
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(names)), names, fontsize=7)
        ax.set_xlabel("predicted", fontsize=8)
    axes[0][0].set_ylabel("true", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def attention_over_time(beta_fg: np.ndarray, beta_bg: np.ndarray, fps: float, title: str = "",
                        scale: np.ndarray | None = None):
    """Temporal attention β_FG, β_BG (S,) per snippet, at the snippet centre times (s); optionally the
    subject's on-screen height per frame on a second axis (the thesis relates the FG peak to it)."""
    S = len(beta_fg)
    t = (np.arange(S) * SNIPPET_STRIDE + SNIPPET_LENGTH / 2) / fps
    fig, ax = plt.subplots(figsize=(7, 3))
    w = SNIPPET_STRIDE / fps * 0.4
    ax.bar(t - w / 2, beta_fg, width=w, label="FG attention", color="tab:orange")
    ax.bar(t + w / 2, beta_bg, width=w, label="BG attention", color="tab:blue")
    ax.set_xlabel("time (s, snippet centre)")
    ax.set_ylabel("β")
    if scale is not None:
        ax2 = ax.twinx()
        ax2.plot(np.arange(len(scale)) / fps, scale, color="gray", lw=1, label="on-screen height")
        ax2.set_ylabel("subject height / H", color="gray")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def dtw_warping(emb_a: np.ndarray, emb_b: np.ndarray, path: Sequence[tuple[int, int]],
                pos_a: np.ndarray | None = None, pos_b: np.ndarray | None = None, title: str = ""):
    """Distance matrix of two snippet-embedding sequences (Sa, D), (Sb, D) with the DTW warping path;
    with the subject's mean screen position per snippet (S, 2) a right panel draws matched pairs."""
    d = np.linalg.norm(emb_a[:, None, :] - emb_b[None, :, :], axis=-1)  # (Sa, Sb)
    ncol = 2 if pos_a is not None and pos_b is not None else 1
    fig, axes = plt.subplots(1, ncol, figsize=(4.5 * ncol, 4), squeeze=False)
    ax = axes[0][0]
    ax.imshow(d, origin="lower", cmap="viridis", aspect="auto")
    p = np.asarray(path)
    ax.plot(p[:, 1], p[:, 0], "r.-", ms=5, lw=1)
    ax.set_xlabel("snippet of clip B")
    ax.set_ylabel("snippet of clip A")
    ax.set_title("embedding distance + DTW path", fontsize=9)
    if ncol == 2:
        ax = axes[0][1]
        ax.plot(pos_a[:, 0], pos_a[:, 1], "o-", color="tab:blue", ms=3, label="clip A")
        ax.plot(pos_b[:, 0], pos_b[:, 1], "s-", color="tab:green", ms=3, label="clip B")
        for i, j in p:
            ax.plot([pos_a[i, 0], pos_b[j, 0]], [pos_a[i, 1], pos_b[j, 1]], "r-", lw=0.5, alpha=0.6)
        ax.set_xlim(0, 1)
        ax.set_ylim(1, 0)
        ax.set_xlabel("subject cx / W")
        ax.set_ylabel("subject cy / H")
        ax.legend(fontsize=8)
        ax.set_title("matched snippets (red): subject screen position", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def grouped_bars(values: dict[str, dict[str, tuple[float, float]]], ylabel: str, title: str = ""):
    """Bars per group (x) and series (colour): values[series][group] = (mean, std)."""
    series = list(values)
    groups = list(dict.fromkeys(g for s in series for g in values[s]))
    x = np.arange(len(groups))
    w = 0.8 / max(len(series), 1)
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(groups) + 2), 3.2))
    for k, s in enumerate(series):
        m = [values[s].get(g, (np.nan, 0))[0] for g in groups]
        e = [values[s].get(g, (np.nan, 0))[1] for g in groups]
        ax.bar(x + (k - (len(series) - 1) / 2) * w, m, w, yerr=e, capsize=2, label=s)
    ax.set_xticks(x, groups, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def panel_bars(panels: dict[str, dict[str, tuple[float, float]]], title: str = ""):
    """One bar panel per metric: panels[metric][label] = (mean, std)."""
    n = max(len(panels), 1)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.2), squeeze=False)
    colors = plt.get_cmap("tab10")
    for ax, (metric, vals) in zip(axes[0], panels.items()):
        labels = list(vals)
        ax.bar(range(len(labels)), [vals[k][0] for k in labels], yerr=[vals[k][1] for k in labels], capsize=3,
               color=[colors(i) for i in range(len(labels))])
        ax.set_xticks(range(len(labels)), labels, fontsize=8)
        ax.set_title(metric, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def per_step_curves(curves: dict[str, Sequence[float]], ylabel: str, title: str = ""):
    """One line per model over the horizon steps 1..N."""
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for label, ys in curves.items():
        ys = np.asarray(ys, np.float64)
        ax.plot(np.arange(1, len(ys) + 1), ys, "o-" if "baseline" not in label else "x--", label=label, ms=4)
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_xlabel("horizon step (frames at the dataset fps)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def segmentation_timeline(rows: dict[str, np.ndarray], names: Sequence[str] = STYLE_NAMES, title: str = ""):
    """Per-frame style labels as coloured strips, one row per labelling (truth, prediction...)."""
    cmap = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(7, 1.2 + 0.45 * len(rows)))
    for r, (label, lab) in enumerate(rows.items()):
        lab = np.asarray(lab)
        for t, c in enumerate(lab):
            ax.add_patch(plt.Rectangle((t, r), 1, 0.8, color=cmap(int(c) % 10) if c >= 0 else "lightgray"))
    n = max(len(v) for v in rows.values())
    ax.set_xlim(0, n)
    ax.set_ylim(-0.2, len(rows))
    ax.set_yticks(np.arange(len(rows)) + 0.4, list(rows), fontsize=8)
    ax.set_xlabel("frame")
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(i)) for i in range(len(names))]
    ax.legend(handles, names, fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def close(fig) -> None:
    plt.close(fig)
