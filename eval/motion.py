"""Camera-motion prediction (thesis Table 4.8) and held-out styles (one-shot on an unseen style).

Test pairs: as in training (`MotionData`), each test clip is a content video and another test clip of
the same style the demo (style) video; content snippets are matched to demo snippets by DTW on the
frozen extractor's snippet embeddings. The predictor sees the demo's style feature, the content
snippet's embeddings and the current motion a_t, and predicts a_{t+1}. Errors per pair: ‖ω̂ - ω‖
(rad/s), angle between directions (rad), |ŝ - s|; per style the mean over its pairs, then mean ± std
over seeds. Methods: the proposed loss (Eq. 4.15), Duan et al.'s content-only loss, and the
constant-motion baseline a_{t+1} = a_t (no training).

Held-out styles: for each style h, the extractor and the predictors are trained on the clips of the
other four styles only (`mimicam.eval.runs.style_data` / `motion_data` with `exclude_styles=[h]`),
then tested on every style's test pairs; the unseen style's error is reported next to the seen ones.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from mimicam.datasets import windows as W
from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval import metrics as M
from mimicam.eval import plots as P
from mimicam.eval.runs import EvalError, eval_episodes, excluded_styles, find_runs, train_stage
from mimicam.eval.style import _json_default, _save, style_checkpoints
from mimicam.models.motion_predictor import ConstantMotionBaseline
from mimicam.train import checkpoint as ck

KEYS = ["observation.fg", "observation.bg_motion", "action.camera_motion", "style"]
METHODS = {"proposed": "motion_predictor", "duan": "motion_predictor_duan", "literal": "motion_predictor_literal"}
LABELS = {"proposed": "proposed (Eq. 4.15)", "duan": "Duan et al.", "literal": "Eq. 4.15, thesis-literal net",
          "constant": "constant motion"}
ERRORS = ("omega", "direction", "scale")


def method_of(model_cfg: dict[str, Any]) -> str:
    """Which compared method a motion-predictor run is: `duan` (content term only), `literal` (Eq. 4.15
    with the network exactly as the thesis writes it: a_t only, absolute output) or `proposed`."""
    if model_cfg.get("loss") == "duan":
        return "duan"
    if int(model_cfg.get("motion_history", 2)) == 1 and not model_cfg.get("residual", True):
        return "literal"
    return "proposed"


@torch.no_grad()
def pair_errors(model, data: W.MotionData, batch_size: int = 512) -> dict[str, np.ndarray]:
    """Per-pair errors (N,) of a motion predictor on MotionData, plus the style id of each pair."""
    model.eval()
    preds = []
    for s in range(0, len(data), batch_size):
        b = data.batch(torch.arange(s, min(s + batch_size, len(data))))
        preds.append(model.predict(b)["motion_next"].numpy())
    pred = np.concatenate(preds)                                           # (N, 7)
    err = M.camera_motion_errors(pred, data.tensors["motion_next"].numpy())
    err["style_id"] = data.tensors["style_id"].numpy()
    return err


def per_style(err: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Mean error per style name (and 'all') from per-pair errors."""
    out = {}
    for sid in sorted(np.unique(err["style_id"]).tolist()):
        sel = err["style_id"] == sid
        out[STYLE_NAMES[sid]] = {k: float(err[k][sel].mean()) for k in ERRORS} | {"n_pairs": int(sel.sum())}
    out["all"] = {k: float(err[k].mean()) for k in ERRORS} | {"n_pairs": len(err["style_id"])}
    return out


def eval_pairs(style_ckpt: str, episodes: Sequence[W.Episode], pairs_per_clip: int, seed: int) -> W.MotionData:
    """DTW-matched content/demo pairs of the evaluation clips, embedded by the given extractor."""
    style_model = ck.load_model(style_ckpt)
    return W.MotionData(list(episodes), style_model, pairs_per_clip, flip=False, seed=seed)


def motion_checkpoint(method: str, seed: int, style_ckpt: str, *, ckpt_root, run_dir: Path, dataset: dict,
                      size, exclude: Sequence[int] = (), train_missing: bool = True, tag: str = "") -> str:
    """A motion-predictor checkpoint of `method` trained on `style_ckpt` (found or trained)."""
    want_style = _ckpt_root_of(style_ckpt)
    for run in find_runs(ckpt_root, "motion") + find_runs(run_dir / "checkpoints", "motion"):
        if (method_of(run["model"]) != method or int(run["seed"] or 0) != seed
                or excluded_styles(run) != sorted(int(s) for s in exclude)):
            continue
        used = run["config"].get("stage", {}).get("data", {}).get("style_ckpt")
        if used and _ckpt_root_of(used) == want_style:
            return run["path"]
    if not train_missing:
        raise EvalError(f"no {method} motion checkpoint for seed {seed} trained on {style_ckpt}")
    over = ["stage=motion", f"model={METHODS[method]}", f"seed={seed}", f"dataset.root={dataset['root']}",
            f"dataset.repo_id={dataset['repo_id']}", f"stage.data.style_ckpt={style_ckpt}",
            "stage.data._target_=mimicam.eval.runs.motion_data",
            f"+stage.data.exclude_styles=[{','.join(str(int(s)) for s in exclude)}]"]
    name = f"{tag}{method}/seed_{seed}"
    logs = run_dir / "train_logs" / f"motion_{tag}{method}_{seed}".replace("/", "_")
    return train_stage(over, run_dir / "checkpoints" / "motion" / name, logs, size)


def _ckpt_root_of(path: str) -> str | None:
    try:
        return str(ck.resolve_checkpoint(path).parent.resolve())
    except ck.CheckpointError:
        return None


def _resolve_style_ckpt(used: str | None, ckpt_root: str | None) -> str | None:
    """The extractor a motion run was trained on: its stored `style_ckpt`, absolute, relative to the
    working directory, or relative to `ckpt_root` or a folder above it (runs started elsewhere)."""
    if not used:
        return None
    p = Path(used)
    bases = [Path.cwd()] + ([Path(ckpt_root).resolve(), *Path(ckpt_root).resolve().parents] if ckpt_root else [])
    for cand in [p] if p.is_absolute() else [b / p for b in bases]:
        if _ckpt_root_of(str(cand)):
            return str(cand)
    return None


def find_motion_run(method: str, seed: int, ckpt_root: str | None, run_dir: Path) -> tuple[str, str] | None:
    """(motion checkpoint, its style extractor) of a five-style `method` run with `seed`, if any."""
    for run in find_runs(ckpt_root, "motion") + find_runs(run_dir / "checkpoints", "motion"):
        if method_of(run["model"]) == method and int(run["seed"] or 0) == seed and not excluded_styles(run):
            style = _resolve_style_ckpt(run["config"].get("stage", {}).get("data", {}).get("style_ckpt"), ckpt_root)
            if style:
                return run["path"], style
    return None


def run(*, run_dir: str | Path, log, dataset: dict, size, ckpt_root: str | None = None, seeds: int = 3,
        methods: Sequence[str] = ("proposed", "duan"), split: str = "test", pairs_per_clip: int = 3,
        train_missing: bool = True) -> dict[str, Any]:
    """Table 4.8: per-style ω / direction / scale errors of proposed, Duan et al. and constant motion.

    A found motion run is tested with the extractor it was trained on; otherwise the FG+BG+Att extractor
    of the seed is found or trained, and the predictor trained on it."""
    run_dir = Path(run_dir)
    (run_dir / "motion").mkdir(parents=True, exist_ok=True)
    seed_list = list(range(int(seeds)))
    episodes, used_split = eval_episodes(dataset["root"], dataset["repo_id"], KEYS, split)
    runs: dict[str, list[dict]] = {m: [] for m in list(methods) + ["constant"]}
    used: dict[str, list[dict[str, str]]] = {m: [] for m in methods}
    pairs_cache: dict[str, W.MotionData] = {}
    for seed in tqdm(seed_list, desc="motion seeds"):
        first_style = None
        for m in methods:
            hit = find_motion_run(m, seed, ckpt_root, run_dir)
            if hit is None:
                style = style_checkpoints(["fg_bg_att"], [seed], ckpt_root=ckpt_root, run_dir=run_dir, dataset=dataset,
                                          size=size, train_missing=train_missing)["fg_bg_att"][seed]
                hit = (motion_checkpoint(m, seed, style, ckpt_root=ckpt_root, run_dir=run_dir, dataset=dataset,
                                         size=size, train_missing=train_missing), style)
            path, style = hit
            key = _ckpt_root_of(style)
            if key not in pairs_cache:
                pairs_cache[key] = eval_pairs(style, episodes, pairs_per_clip, seed)
            first_style = first_style or key
            runs[m].append(per_style(pair_errors(ck.load_model(path), pairs_cache[key])))
            used[m].append({"motion": str(ck.resolve_checkpoint(path)), "style": str(ck.resolve_checkpoint(style))})
        if first_style is None:  # no learned method: the constant baseline still needs the matched pairs
            style = style_checkpoints(["fg_bg_att"], [seed], ckpt_root=ckpt_root, run_dir=run_dir, dataset=dataset,
                                      size=size, train_missing=train_missing)["fg_bg_att"][seed]
            first_style = _ckpt_root_of(style)
            pairs_cache[first_style] = eval_pairs(style, episodes, pairs_per_clip, seed)
        runs["constant"].append(per_style(pair_errors(ConstantMotionBaseline(), pairs_cache[first_style])))
    result = {"split": used_split, "requested_split": split, "seeds": seed_list, "checkpoints": used,
              "methods": {m: {"label": LABELS[m], "per_seed": r, "mean_std": M.aggregate_seeds(r)}
                          for m, r in runs.items()}, "plots": {}}
    for m, r in result["methods"].items():
        for k in ERRORS:
            log.log_scalar(f"eval/motion/{m}/{k}", r["mean_std"]["all"][k]["mean"])
    for k, unit in (("omega", "rad/s"), ("direction", "rad"), ("scale", "of H")):
        vals = {LABELS[m]: {s: (v[k]["mean"], v[k]["std"]) for s, v in r["mean_std"].items()}
                for m, r in result["methods"].items()}
        result["plots"][k] = _save(log, f"motion/{k}", P.grouped_bars(vals, f"{k} error ({unit})",
                                                                     f"next camera-motion error: {k}"))
    (run_dir / "motion" / "metrics.json").write_text(json.dumps(result, indent=2, default=_json_default))
    return result


def run_heldout(*, run_dir: str | Path, log, dataset: dict, size, ckpt_root: str | None = None,
                styles: Sequence[str] = STYLE_NAMES, seeds: int = 1, methods: Sequence[str] = ("proposed",),
                split: str = "test", pairs_per_clip: int = 3, train_missing: bool = True) -> dict[str, Any]:
    """Held-out styles: per held-out style h, train on the other four and test one-shot on all five."""
    run_dir = Path(run_dir)
    (run_dir / "heldout").mkdir(parents=True, exist_ok=True)
    episodes, used_split = eval_episodes(dataset["root"], dataset["repo_id"], KEYS, split)
    unknown = [s for s in styles if s not in STYLE_NAMES]
    if unknown:
        raise EvalError(f"unknown held-out styles {unknown}; known: {', '.join(STYLE_NAMES)}")
    result: dict[str, Any] = {"split": used_split, "seeds": list(range(int(seeds))), "held_out": {}, "plots": {}}
    for name in tqdm(list(styles), desc="held-out styles"):
        h = STYLE_NAMES.index(name)
        per_method: dict[str, list[dict]] = {m: [] for m in list(methods) + ["constant"]}
        for seed in range(int(seeds)):
            style_ckpt = _heldout_style_ckpt(h, seed, ckpt_root=ckpt_root, run_dir=run_dir, dataset=dataset,
                                             size=size, train_missing=train_missing)
            pairs = eval_pairs(style_ckpt, episodes, pairs_per_clip, seed)
            for m in methods:
                path = motion_checkpoint(m, seed, style_ckpt, ckpt_root=ckpt_root, run_dir=run_dir, dataset=dataset,
                                         size=size, exclude=[h], train_missing=train_missing,
                                         tag=f"heldout_{name}/")
                per_method[m].append(_seen_unseen(per_style(pair_errors(ck.load_model(path), pairs)), name))
            per_method["constant"].append(_seen_unseen(per_style(pair_errors(ConstantMotionBaseline(), pairs)), name))
        result["held_out"][name] = {m: {"per_seed": r, "mean_std": M.aggregate_seeds(r)} for m, r in per_method.items()}
        for m in methods:
            for k in ERRORS:
                log.log_scalar(f"eval/heldout/{name}/{m}/unseen_{k}",
                               result["held_out"][name][m]["mean_std"]["unseen"][k]["mean"])
    m0 = list(methods)[0]
    for k in ERRORS:
        vals = {grp: {n: (r[m0]["mean_std"][grp][k]["mean"], r[m0]["mean_std"][grp][k]["std"])
                      for n, r in result["held_out"].items()} for grp in ("unseen", "seen")}
        result["plots"][k] = _save(log, f"heldout/{k}", P.grouped_bars(
            vals, f"{k} error", f"{LABELS[m0]}: held-out (unseen) style vs the four seen styles"))
    (run_dir / "heldout" / "metrics.json").write_text(json.dumps(result, indent=2, default=_json_default))
    return result


def _seen_unseen(ps: dict[str, dict[str, float]], held: str) -> dict[str, Any]:
    """Unseen-style error and the pair-weighted mean over the seen styles."""
    if held not in ps:
        raise EvalError(f"no test pairs of the held-out style {held}: it needs two test clips")
    seen = [v for s, v in ps.items() if s not in (held, "all")]
    n = np.array([v["n_pairs"] for v in seen], np.float64)
    return {"unseen": {k: ps[held][k] for k in ERRORS},
            "seen": {k: float((np.array([v[k] for v in seen]) * n).sum() / max(n.sum(), 1)) for k in ERRORS},
            "per_style": ps}


def _heldout_style_ckpt(h: int, seed: int, *, ckpt_root, run_dir: Path, dataset: dict, size,
                        train_missing: bool) -> str:
    for run in find_runs(ckpt_root, "style") + find_runs(run_dir / "checkpoints", "style"):
        if excluded_styles(run) == [h] and int(run["seed"] or 0) == seed:
            return run["path"]
    if not train_missing:
        raise EvalError(f"no style checkpoint trained without {STYLE_NAMES[h]} (seed {seed}) under {ckpt_root}")
    over = ["stage=style", "model=style_fg_bg_att", f"seed={seed}", f"dataset.root={dataset['root']}",
            f"dataset.repo_id={dataset['repo_id']}", "stage.data._target_=mimicam.eval.runs.style_data",
            f"+stage.data.exclude_styles=[{h}]"]
    name = STYLE_NAMES[h]
    return train_stage(over, run_dir / "checkpoints" / "style" / f"heldout_{name}" / f"seed_{seed}",
                       run_dir / "train_logs" / f"style_heldout_{name}_{seed}", size)
