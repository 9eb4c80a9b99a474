"""Style classification of held-out clips for the four ablations (thesis Fig. 4.16, Table 4.7), and
the segmentation of mixed-style clips into single-style parts.

Classification: every single-style clip of the evaluation split is cut into snippets (8 frames,
stride 4) and classified as a whole; confusion matrix, per-class P/R/F1 and accuracy per seed, then
mean ± std over seeds. Baseline: the majority class (the most frequent style of the runs' training split,
`majority_baseline`). Per clip and seed, `per_clip` records the labels and whether each was right, and
`budget` the run's training budget, for the bootstrap intervals and budget checks of report.md.

Segmentation (the thesis decomposes a mixed demo "by motion coherency" and gives no algorithm): each
snippet i is classified from the window of snippets i-h..i+h and the class probabilities are smoothed
over `smooth` snippets. `changepoint` (default): their piecewise-constant fit (`change_points`, an exact
dynamic programme with a BIC penalty per change) cuts the clip, each part is classified whole and
neighbours of one style are joined; `window`: the arg-max runs, those shorter than `min_len` snippets
merged into their longer neighbour, each classified again whole. The labels are spread to frames (a
frame takes the label of the snippet whose centre is nearest). Scored against the per-frame labels (frame accuracy, boundary error in frames); each true
segment is then classified by the majority of its predicted frame labels.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from mimicam.core import checkpoint as ck
from mimicam.core.jsonio import json_default
from mimicam.core.runs import read_run
from mimicam.datasets import windows as W
from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval import metrics as M
from mimicam.eval import plots as P
from mimicam.eval.runs import STYLE_VARIANTS, EvalError, RunIndex, eval_episodes, style_specs
from mimicam.models.matching import match_snippets_dtw
from mimicam.models.style_extractor import SNIPPET_LENGTH, SNIPPET_STRIDE

KEYS = ["observation.fg", "observation.bg_motion", "style"]
#: `segment_clip(method=...)`
SEGMENTATION_METHODS = ("window", "changepoint")


# -- classification ------------------------------------------------------------------------------
def _pad(items: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, torch.Tensor]:
    s_max = max(len(fg) for fg, _ in items)
    fg = np.zeros((len(items), s_max, SNIPPET_LENGTH, 6), np.float32)       # (B, S, 8, 6)
    bg = np.zeros((len(items), s_max, SNIPPET_LENGTH, 128), np.float32)     # (B, S, 8, 128)
    mask = np.zeros((len(items), s_max), bool)                             # (B, S)
    for i, (f, b) in enumerate(items):
        fg[i, :len(f)], bg[i, :len(b)], mask[i, :len(f)] = f, b, True
    return {"fg_snippets": torch.from_numpy(fg), "bg_snippets": torch.from_numpy(bg),
            "snippet_mask": torch.from_numpy(mask)}


@torch.no_grad()
def predict_snippet_sets(model, items: list[tuple[np.ndarray, np.ndarray]], batch_size: int = 64
                         ) -> dict[str, np.ndarray]:
    """Class probabilities (B, 5) and attention (B, S) of snippet sequences [(fg (S, 8, 6), bg (S, 8, 128))]."""
    model.eval()
    probs, att_fg, att_bg = [], [], []
    for s in range(0, len(items), batch_size):
        out = model.predict(_pad(items[s:s + batch_size]))
        probs.append(out["probabilities"].numpy())
        att_fg += list(out["attention_fg"].numpy())
        att_bg += list(out["attention_bg"].numpy())
    return {"probabilities": np.concatenate(probs), "attention_fg": att_fg, "attention_bg": att_bg}


def classify_clips(model, episodes: Sequence[W.Episode]) -> dict[str, Any]:
    """Predicted style of every single-style clip: y_true, y_pred (N,), probabilities (N, 5)."""
    eps = [e for e in episodes if e.single_style is not None and e.length >= SNIPPET_LENGTH]
    if not eps:
        raise EvalError("no single-style clips of at least one snippet to classify")
    out = predict_snippet_sets(model, [W.fg_bg_snippets(e) for e in eps])
    return {"y_true": np.array([e.single_style for e in eps]), "y_pred": out["probabilities"].argmax(1),
            "probabilities": out["probabilities"], "clip_ids": [e.clip_id for e in eps]}


# -- segmentation of mixed clips -----------------------------------------------------------------
def _merge_short_runs(labels: np.ndarray, min_len: int) -> np.ndarray:
    labels = labels.copy()
    while True:
        runs = W.label_runs(labels)
        short = [k for k, (s, e, _) in enumerate(runs) if e - s < min_len]
        if not short or len(runs) == 1:
            return labels
        k = min(short, key=lambda k: runs[k][1] - runs[k][0])
        s, e, _ = runs[k]
        left = runs[k - 1] if k > 0 else None
        right = runs[k + 1] if k + 1 < len(runs) else None
        nb = max((r for r in (left, right) if r is not None), key=lambda r: r[1] - r[0])
        labels[s:e] = nb[2]


def snippet_to_frames(snippet_labels: np.ndarray, n_frames: int) -> np.ndarray:
    """Per-frame labels (T,): each frame takes the label of the snippet whose centre is nearest."""
    centres = np.arange(len(snippet_labels)) * SNIPPET_STRIDE + (SNIPPET_LENGTH - 1) / 2
    idx = np.abs(np.arange(n_frames)[:, None] - centres[None, :]).argmin(1)
    return np.asarray(snippet_labels)[idx]


def _noise_variance(x: np.ndarray) -> float:
    """σ² of x (S, D) from the mean squared step between neighbours (variance 2σ² each; the few steps at
    a change inflate it, so the estimate errs towards fewer changes). The window probabilities saturate
    at 0 / 1 for long runs, so a median of the steps would be ~0 and accept every change."""
    return max(float((np.diff(x, axis=0) ** 2).mean()) / 2.0, 1e-12)


def change_points(x: np.ndarray, max_segments: int = 4, min_len: int = 2, penalty: float = 1.0) -> list[int]:
    """Segment starts (first 0) of the piecewise-constant fit of x (S, D) with the least squared error
    plus `penalty` · (D + 1) · log(S) · σ² per change (1: the BIC of a Gaussian mean shift; σ²:
    `_noise_variance`), each segment >= min_len rows; an exact dynamic programme."""
    x = np.asarray(x, np.float64).reshape(len(x), -1)
    S, D = x.shape
    if S < 2 * min_len or max_segments < 2:
        return [0]
    c1 = np.vstack([np.zeros(D), np.cumsum(x, 0)])
    c2 = np.concatenate([[0.0], np.cumsum((x * x).sum(1))])

    def sse(i: int, j: int) -> float:  # rows i..j-1
        m = c1[j] - c1[i]
        return float(c2[j] - c2[i] - (m @ m) / (j - i))

    sigma2 = _noise_variance(x)
    best = {(1, j): (sse(0, j), [0]) for j in range(min_len, S + 1)}
    for k in range(2, max_segments + 1):
        for j in range(k * min_len, S + 1):
            cands = [(best[(k - 1, i)][0] + sse(i, j), best[(k - 1, i)][1] + [i])
                     for i in range((k - 1) * min_len, j - min_len + 1) if (k - 1, i) in best]
            if cands:
                best[(k, j)] = min(cands, key=lambda c: c[0])
    per_change = penalty * (D + 1) * np.log(S) * sigma2
    scored = [(best[(k, S)][0] + per_change * (k - 1), best[(k, S)][1])
              for k in range(1, max_segments + 1) if (k, S) in best]
    return min(scored, key=lambda c: c[0])[1]


def _classify_parts(model, fg: np.ndarray, bg: np.ndarray, parts: list[tuple[int, int]]) -> np.ndarray:
    """Snippet labels (S,): each part [(start, end)] of the snippets classified as a whole."""
    prob = predict_snippet_sets(model, [(fg[a:b], bg[a:b]) for a, b in parts])["probabilities"]
    labels = np.zeros(len(fg), np.int64)
    for (a, b), p in zip(parts, prob):
        labels[a:b] = int(p.argmax())
    return labels


def segment_clip(model, ep: W.Episode, half_window: int = 2, smooth: int = 3, min_len: int = 2,
                 method: str = "changepoint", max_segments: int = 4, penalty: float = 1.0) -> dict[str, Any]:
    """Segmentation of one clip (see the module docstring): per-frame labels (T,), segments
    [(start, end, style)] in frames, per-snippet probabilities (S, 5). `method` "window": the arg-max runs
    of the smoothed sliding-window probabilities; "changepoint": the change points of those
    probabilities (`change_points`: max_segments, penalty), each part classified whole and neighbours of
    one style joined."""
    if method not in SEGMENTATION_METHODS:
        raise ValueError(f"segmentation method must be one of {SEGMENTATION_METHODS}, got {method!r}")
    fg, bg = W.fg_bg_snippets(ep)                                          # (S, 8, 6), (S, 8, 128)
    S = len(fg)
    windows = [(fg[max(0, i - half_window):i + half_window + 1], bg[max(0, i - half_window):i + half_window + 1])
               for i in range(S)]
    prob = predict_snippet_sets(model, windows)["probabilities"]           # (S, 5)
    if smooth > 1 and S > 1:
        k = np.ones(smooth) / smooth
        padded = np.pad(prob, ((smooth // 2, smooth - 1 - smooth // 2), (0, 0)), mode="edge")
        prob = np.stack([np.convolve(padded[:, c], k, mode="valid") for c in range(prob.shape[1])], 1)
    if method == "changepoint":
        starts = change_points(prob, max_segments, min_len, penalty)
        parts = _classify_parts(model, fg, bg, list(zip(starts, starts[1:] + [S])))
        joined = W.label_runs(parts)  # neighbours of one style joined
        labels = parts if len(joined) == len(starts) else _classify_parts(model, fg, bg, [(a, b) for a, b, _ in joined])
    else:
        runs = W.label_runs(_merge_short_runs(prob.argmax(1), min_len))
        labels = _classify_parts(model, fg, bg, [(a, b) for a, b, _ in runs])
    frames = snippet_to_frames(labels, ep.length)
    return {"frame_labels": frames, "segments": W.label_runs(frames), "snippet_probabilities": prob}


def evaluate_segmentation(model, episodes: Sequence[W.Episode], **kw) -> dict[str, Any]:
    """Segmentation scores over the mixed clips (per-frame labels of several styles)."""
    mixed = [e for e in episodes if e.single_style is None and "style" in e.data and e.length >= SNIPPET_LENGTH
             and len(np.unique(e.data["style"])) > 1 and (e.data["style"] >= 0).all()]  # -1: random camera
    if not mixed:
        return {"n_clips": 0}
    per_clip, seg_true, seg_pred, timelines = [], [], [], {}
    for ep in mixed:
        res = segment_clip(model, ep, **kw)
        true = ep.data["style"]
        sc = M.segmentation_scores(res["frame_labels"], true)
        sc["clip_id"] = ep.clip_id
        per_clip.append(sc)
        for s, e, lab in W.label_runs(true):
            seg_true.append(lab)
            seg_pred.append(int(np.bincount(res["frame_labels"][s:e], minlength=5).argmax()))
        timelines[ep.clip_id] = {"true": true, "predicted": res["frame_labels"]}
    return {"n_clips": len(mixed), "per_clip": per_clip,
            "frame_accuracy": float(np.mean([c["frame_accuracy"] for c in per_clip])),
            "boundary_error": float(np.mean([c["boundary_error"] for c in per_clip])),
            "segment_classification": M.classification_scores(seg_true, seg_pred),
            "segment_confusion": M.confusion(seg_true, seg_pred).tolist(), "_timelines": timelines}


# -- the task ------------------------------------------------------------------------------------
def style_checkpoints(index: RunIndex, variants: Sequence[str], seeds: Sequence[int]) -> dict[str, dict[int, str]]:
    """Checkpoint root of every (ablation, seed) found in `index`; the others are recorded missing."""
    out: dict[str, dict[int, str]] = {}
    for spec in style_specs(variants, seeds):
        hit = index.need(spec)
        if hit is not None:
            out.setdefault(spec.variant, {})[spec.seed] = hit["path"]
    return out


def run(*, run_dir: str | Path, log, dataset: dict, size, ckpt_root: str | None = None,
        variants: Sequence[str] = tuple(STYLE_VARIANTS), seeds: int = 3, split: str = "test",
        segmentation: dict | None = None) -> dict[str, Any]:
    """Style classification (4 ablations x seeds) + mixed-clip segmentation + attention / DTW plots, on
    the runs found under `ckpt_root` (`style/<variant>/seed_<s>`); the missing ones are listed."""
    run_dir = Path(run_dir)
    out_dir = run_dir / "style"
    out_dir.mkdir(parents=True, exist_ok=True)
    seed_list = list(range(int(seeds)))
    index = RunIndex(ckpt_root, dataset)
    ckpts = style_checkpoints(index, variants, seed_list)
    if not ckpts:
        raise index.error("style")
    episodes, used_split = eval_episodes(dataset["root"], dataset["repo_id"], KEYS, split)
    result: dict[str, Any] = {"split": used_split, "requested_split": split, "seeds": seed_list,
                              "n_clips": int(sum(e.single_style is not None for e in episodes)),
                              "variants": {}, "plots": {}, "missing_runs": index.missing_list()}
    cms = {}
    seg_cfg = dict(segmentation or {})
    for v in tqdm(list(ckpts), desc="style ablations"):
        per_seed, cm_sum, seg_runs = [], np.zeros((5, 5), np.int64), []
        for seed, path in ckpts[v].items():
            model = ck.load_model(path)
            cls = classify_clips(model, episodes)
            scores = M.classification_scores(cls["y_true"], cls["y_pred"])
            cm = M.confusion(cls["y_true"], cls["y_pred"])
            cm_sum += cm
            scores["confusion"] = cm.tolist()
            scores["checkpoint"], scores["seed"] = str(ck.resolve_checkpoint(path)), seed
            scores["run"] = read_run(path)
            scores["budget"] = budget_of(path)
            scores["per_clip"] = {"clip_ids": list(cls["clip_ids"]), "y_true": cls["y_true"].tolist(),
                                  "y_pred": cls["y_pred"].tolist(),
                                  "correct": (cls["y_true"] == cls["y_pred"]).astype(int).tolist()}
            per_seed.append(scores)
            seg = evaluate_segmentation(model, episodes, **seg_cfg)
            seg_runs.append(seg)
        agg = M.aggregate_seeds([{k: s[k] for k in ("accuracy", "macro_f1", "per_class")} for s in per_seed])
        seg_agg = M.aggregate_seeds([{k: s[k] for k in ("frame_accuracy", "boundary_error")}
                                     | {"segment_accuracy": s["segment_classification"]["accuracy"]}
                                     for s in seg_runs if s.get("n_clips")])
        result["variants"][v] = {"label": STYLE_VARIANTS[v][1], "seeds": list(ckpts[v]), "per_seed": per_seed,
                                 "mean_std": agg,
                                 "confusion_sum": cm_sum.tolist(),
                                 "mixed": {"n_clips": seg_runs[0].get("n_clips", 0), "mean_std": seg_agg,
                                           "per_seed": [{k: val for k, val in s.items() if not k.startswith("_")}
                                                        for s in seg_runs]}}
        cms[STYLE_VARIANTS[v][1]] = cm_sum
        log.log_scalar(f"eval/style/{v}/accuracy", agg["accuracy"]["mean"])
        if v == list(ckpts)[-1] and seg_runs[0].get("n_clips"):
            clip_id, tl = next(iter(seg_runs[0]["_timelines"].items()))
            fig = P.segmentation_timeline({"true": tl["true"], "predicted": tl["predicted"]},
                                          title=f"mixed clip {clip_id}: {STYLE_VARIANTS[v][1]} segmentation")
            result["plots"]["segmentation"] = _save(log, "style/segmentation", fig)
    first = next(iter(next(iter(ckpts.values())).values()))
    result["majority"] = majority_baseline(episodes, read_run(first).get("dataset") or {}, dataset["repo_id"])
    log.log_scalar("eval/style/majority/accuracy", result["majority"]["accuracy"])
    result["plots"]["confusion"] = _save(log, "style/confusion",
                                         P.confusion_matrices(cms, title=f"style classification, {used_split} clips, "
                                                                          f"summed over {len(seed_list)} seed(s)"))
    f1 = {STYLE_VARIANTS[v][1]: {n: (r["per_class"][n]["f1"]["mean"], r["per_class"][n]["f1"]["std"])
                                 for n in STYLE_NAMES}
          for v, r in ((v, result["variants"][v]["mean_std"]) for v in result["variants"])}
    result["plots"]["f1"] = _save(log, "style/per_class_f1", P.grouped_bars(f1, "F1", "per-class F1 (mean ± std over seeds)"))
    # insight plots from the attention variant (or the last one)
    v_att = "fg_bg_att" if "fg_bg_att" in ckpts else list(ckpts)[-1]
    model = ck.load_model(next(iter(ckpts[v_att].values())))
    result["plots"].update(insight_plots(model, episodes, log))
    (out_dir / "metrics.json").write_text(json.dumps(result, indent=2, default=json_default))
    return result


def budget_of(path: str | Path) -> dict[str, Any]:
    """Training budget of a checkpoint root or folder: steps trained, configured epochs / max_steps."""
    meta = json.loads((ck.resolve_checkpoint(path) / "config.json").read_text())
    return M.training_budget(meta)


def majority_baseline(episodes: Sequence[W.Episode], trained_on: dict, repo_id: str) -> dict[str, Any]:
    """Majority-class baseline of the clip classification: every evaluated single-style clip gets the most
    frequent style of the training split of the dataset the runs were trained on (`run.dataset.root`;
    the lowest style id on a tie), or of the evaluated clips when that split is not readable (`source`
    says which)."""
    evaluated = [e for e in episodes if e.single_style is not None and e.length >= SNIPPET_LENGTH]
    root = trained_on.get("root")
    counts, source = None, None
    if root:
        try:
            train = [e.single_style for e in W.load_episodes(Path(root), trained_on.get("repo_id") or repo_id,
                                                             keys=["style"], splits=["train"])
                     if e.split == "train" and e.single_style is not None]
            if train:
                counts, source = np.bincount(train, minlength=len(STYLE_NAMES)), f"training split of {root}"
        except Exception as e:  # noqa: BLE001 - any unreadable dataset: fall back, and say so
            source = f"evaluated clips (training split of {root} not readable: {type(e).__name__})"
    if counts is None:
        counts = np.bincount([e.single_style for e in evaluated], minlength=len(STYLE_NAMES))
        source = source or ("evaluated clips (the runs name no training dataset)" if not root else
                            f"evaluated clips (no single-style training clips in {root})")
    cls = int(np.argmax(counts))
    correct = [int(e.single_style == cls) for e in evaluated]
    return {"label": f"majority class ({STYLE_NAMES[cls]})", "style": STYLE_NAMES[cls], "style_id": cls,
            "source": source, "counts": {STYLE_NAMES[i]: int(c) for i, c in enumerate(counts)},
            "accuracy": float(np.mean(correct)) if correct else float("nan"),
            "per_clip": {"clip_ids": [e.clip_id for e in evaluated], "correct": correct}}


def insight_plots(model, episodes: Sequence[W.Episode], log, fps: float = 4.0) -> dict[str, str]:
    """Attention weights over time of one clip (Fig. 4.17) and the DTW path of two clips of one style
    (Fig. 4.14); returns {name: png path relative to the run folder}."""
    out = {}
    single = [e for e in episodes if e.single_style is not None and e.length >= SNIPPET_LENGTH]
    if not single:
        return out
    ep = max(single, key=lambda e: e.length)
    fg, bg = W.fg_bg_snippets(ep)
    pr = predict_snippet_sets(model, [(fg, bg)])
    fig = P.attention_over_time(pr["attention_fg"][0], pr["attention_bg"][0], fps,
                                title=f"temporal attention, clip {ep.clip_id} ({STYLE_NAMES[ep.single_style]})",
                                scale=ep.data["observation.fg"][:, 3])
    out["attention"] = _save(log, "style/attention", fig)
    by_style: dict[int, list[W.Episode]] = {}
    for e in single:
        by_style.setdefault(e.single_style, []).append(e)
    pair = next((v[:2] for v in by_style.values() if len(v) >= 2), None)
    if pair is not None:
        embs, pos = [], []
        for e in pair:
            f, _ = W.fg_bg_snippets(e)
            emb = model.embed_clip(e.data["observation.fg"], e.data["observation.bg_motion"])
            embs.append(np.concatenate([emb["fg"], emb["bg"]], 1))                          # (S, 192)
            pos.append(f[:, :, :2].mean(1))                                                 # (S, 2)
        path = match_snippets_dtw(embs[0], embs[1])
        fig = P.dtw_warping(embs[0], embs[1], path, pos[0], pos[1],
                            title=f"DTW of {pair[0].clip_id} and {pair[1].clip_id} "
                                  f"({STYLE_NAMES[pair[0].single_style]})")
        out["dtw"] = _save(log, "style/dtw_warping", fig)
    return out


def _save(log, name: str, fig) -> str:
    path = log.log_plot(name, fig)
    P.close(fig)
    return str(Path(path).relative_to(log.run_dir))
