"""Camera-motion prediction (thesis Table 4.8) and held-out styles (one-shot on an unseen style).

Test pairs: as in training (`MotionData`), each test clip is a content video and another test clip of
the same style the demo (style) video; content snippets are matched to demo snippets by DTW on the
frozen extractor's snippet embeddings. The predictor sees the demo's style feature, the content
snippet's embeddings and the current motion a_t, and predicts a_{t+1}. Errors per pair: ‖ω̂ - ω‖
(rad/s), angle between directions (rad), |ŝ - s|; per style the mean over its pairs, then mean ± std
over seeds. Methods: the proposed loss (Eq. 4.15), Duan et al.'s content-only loss, and the
constant-motion baseline a_{t+1} = a_t (no training). Per seed, `per_clip` holds each content clip's
mean error over its pairs (with the pair count, its style and the pair set) for the bootstrap intervals
of report.md, and each learned run's `budget` (steps, epochs) is recorded with its checkpoint.

Held-out styles: for each style h, the extractor and the predictors trained on the clips of the other
four styles only (`mimicam-train experiment=train_heldout_style|train_heldout_motion
recipe.data.exclude_styles=[h]`, found by their `run.heldout_styles`) are tested on every style's test
pairs; the unseen style's error is reported next to the seen ones. Runs are found, never trained
(`mimicam.eval.runs`).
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
from mimicam.datasets import windows as W
from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval import metrics as M
from mimicam.eval import plots as P
from mimicam.eval import runs as R
from mimicam.eval.runs import EvalError, RunIndex, RunSpec, eval_episodes, heldout_ids, motion_specs
from mimicam.eval.style import _save, budget_of
from mimicam.models.motion_predictor import ConstantMotionBaseline, motion_loss_terms

KEYS = ["observation.fg", "observation.bg_motion", "action.camera_motion", "style"]
METHODS = R.MOTION_METHODS  # method (the model config's variant) -> model config
LABELS = {"proposed": "proposed (Eq. 4.15)", "duan": "Duan et al.", "literal": "Eq. 4.15, thesis-literal net",
          "constant": "constant motion"}
ERRORS = ("omega", "direction", "scale")
#: the 7-dim error in the loss' units (issue 15: ≥ 30 % below constant motion), beside ERRORS where measured
LOSS_UNITS = "loss_units"


def loss_unit(model) -> tuple[torch.Tensor, float] | None:
    """(training std (7,), direction weight) of a learned predictor: the units of the thesis' loss (Eq. 4.15's
    content term; `model.loss_units=delta` trains in other units, scored in these all the same); None without them."""
    std = getattr(model, "motion_std", None)
    return None if std is None else (std.detach().clone(), float(getattr(model, "dir_weight", 1.0)))


@torch.no_grad()
def pair_errors(model, data: W.MotionData, batch_size: int = 512,
                unit: tuple[torch.Tensor, float] | None = None) -> dict[str, np.ndarray]:
    """Per-pair errors (N,) of a motion predictor on MotionData, plus the style id of each pair; with
    `unit` (`loss_unit` of a learned predictor) also the error in that loss' units (`LOSS_UNITS`)."""
    model.eval()
    preds = []
    for s in range(0, len(data), batch_size):
        b = data.batch(torch.arange(s, min(s + batch_size, len(data))))
        preds.append(model.predict(b)["motion_next"].numpy())
    pred = np.concatenate(preds)                                           # (N, 7)
    err = M.camera_motion_errors(pred, data.tensors["motion_next"].numpy())
    if unit is not None:
        terms, _ = motion_loss_terms(torch.from_numpy(pred).double(), data.tensors["motion_next"].double(),
                                     unit[0].double(), unit[1])
        err[LOSS_UNITS] = terms.numpy()
    err["style_id"] = data.tensors["style_id"].numpy()
    if getattr(data, "clip_ids", None) is not None:
        err["clip_id"] = np.asarray(data.clip_ids)
    return err


def clip_record(err: dict[str, np.ndarray], pairs: str) -> dict[str, Any] | None:
    """Per content clip: mean error over its pairs and their count (`M.per_clip_means`), its style id,
    and `pairs` (which pair set: the extractor that embedded it), for the bootstrap over
    clips in report.md; None when the pairs carry no clip ids."""
    if "clip_id" not in err:
        return None
    rec = M.per_clip_means(err["clip_id"].tolist(), {k: err[k] for k in _measured(err)})
    style = {str(c): int(s) for c, s in zip(err["clip_id"].tolist(), err["style_id"].tolist())}  # one per clip
    return rec | {"style_id": [style[c] for c in rec["clip_ids"]], "pairs": pairs}


def per_style(err: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Mean error per style name (and 'all') from per-pair errors."""
    out = {}
    for sid in sorted(np.unique(err["style_id"]).tolist()):
        sel = err["style_id"] == sid
        out[STYLE_NAMES[sid]] = {k: float(err[k][sel].mean()) for k in _measured(err)} | {"n_pairs": int(sel.sum())}
    out["all"] = {k: float(err[k].mean()) for k in _measured(err)} | {"n_pairs": len(err["style_id"])}
    return out


def _measured(err: dict[str, np.ndarray]) -> list[str]:
    return list(ERRORS) + ([LOSS_UNITS] if LOSS_UNITS in err else [])


def eval_pairs(style_ckpt: str, episodes: Sequence[W.Episode], pairs_per_clip: int, seed: int) -> W.MotionData:
    """DTW-matched content/demo pairs of the evaluation clips, embedded by the given extractor."""
    style_model = ck.load_model(style_ckpt)
    eps = list(episodes)
    embeddings = {e.clip_id: style_model.embed_clip(e.data["observation.fg"], e.data["observation.bg_motion"])
                  for e in eps if e.single_style is not None}  # the embedding step (no flips in evaluation)
    spec = style_model.window_spec
    data = W.MotionData(eps, embeddings, pairs_per_clip, flip=False, seed=seed,
                        snippet_length=spec["snippet_length"], snippet_stride=spec["snippet_stride"])
    try:  # content clip of every pair: pairs are cut clip by clip, in order, from the content embeddings
        data.clip_ids = M.assign_clips(data.tensors["fg_embed"].numpy(),
                                       [(e.clip_id, embeddings[e.clip_id]["fg"]) for e in eps if e.clip_id in embeddings])
    except ValueError as e:
        print(f"[eval] motion pairs without clip ids ({e}): no per-clip values, no intervals")
        data.clip_ids = None
    return data


def _ckpt_key(path: str) -> str:
    """One key per checkpoint folder (a root and the folder it points at are the same extractor)."""
    return str(ck.resolve_checkpoint(path).resolve())


def _seed_errors(index: RunIndex, specs: Sequence[RunSpec], const_style: RunSpec, episodes, pairs_per_clip: int,
                 seed: int, pairs_cache: dict[str, W.MotionData]) -> tuple[dict[str, dict], dict[str, dict], dict[str, dict]]:
    """Per-style errors {method: per_style} of the found runs of `specs` (one seed) and of constant motion,
    what was evaluated {method: {"motion", "style", "seed", "run", "budget"}} and the per-clip records
    {method: clip_record}. Each predictor is tested on pairs embedded by the extractor it was trained on;
    constant motion on the first one's pairs (else the pairs of `const_style`'s extractor)."""
    errs: dict[str, dict] = {}
    used: dict[str, dict] = {}
    clips: dict[str, dict | None] = {}
    first, unit = None, None
    for spec in specs:
        hit = index.need_motion(spec)
        if hit is None:
            continue
        run, style = hit
        key = _ckpt_key(style)
        if key not in pairs_cache:
            pairs_cache[key] = eval_pairs(style, episodes, pairs_per_clip, seed)
        first = first or key
        model = ck.load_model(run["path"])
        unit = unit or loss_unit(model)  # every method is scored in the first predictor's loss units
        err = pair_errors(model, pairs_cache[key], unit=unit)
        errs[spec.variant] = per_style(err)
        clips[spec.variant] = clip_record(err, key)
        used[spec.variant] = {"motion": str(ck.resolve_checkpoint(run["path"])), "style": str(ck.resolve_checkpoint(style)),
                              "seed": seed, "run": run["run"], "budget": budget_of(run["path"])}
    if first is None:  # no learned method: constant motion still needs the matched pairs
        hit = index.need(const_style)
        if hit is not None:
            first = _ckpt_key(hit["path"])
            if first not in pairs_cache:
                pairs_cache[first] = eval_pairs(hit["path"], episodes, pairs_per_clip, seed)
    if first is not None:
        err = pair_errors(ConstantMotionBaseline(), pairs_cache[first], unit=unit)
        errs["constant"] = per_style(err)
        clips["constant"] = clip_record(err, first)
    return errs, used, clips


def run(*, run_dir: str | Path, log, dataset: dict, size, ckpt_root: str | None = None, seeds: int = 3,
        methods: Sequence[str] = ("proposed", "duan"), split: str = "test", pairs_per_clip: int = 3) -> dict[str, Any]:
    """Table 4.8: per-style ω / direction / scale errors of proposed, Duan et al. and constant motion, on
    the runs found under `ckpt_root` (`motion/<method>/seed_<s>`; the missing ones are listed). Each
    predictor is tested with the extractor its run states it was trained on."""
    run_dir = Path(run_dir)
    (run_dir / "motion").mkdir(parents=True, exist_ok=True)
    seed_list = list(range(int(seeds)))
    index = RunIndex(ckpt_root, dataset)
    specs = motion_specs(methods, seed_list)
    episodes, used_split = eval_episodes(dataset["root"], dataset["repo_id"], KEYS, split)
    runs: dict[str, list[dict]] = {m: [] for m in list(methods) + ["constant"]}
    seeds_of: dict[str, list[int]] = {m: [] for m in runs}
    clips_of: dict[str, list[dict | None]] = {m: [] for m in runs}
    used: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
    pairs_cache: dict[str, W.MotionData] = {}
    for seed in tqdm(seed_list, desc="motion seeds"):
        errs, seed_used, seed_clips = _seed_errors(index, [s for s in specs if s.seed == seed],
                                                   RunSpec("style", R.MOTION_STYLE_VARIANT, seed), episodes,
                                                   pairs_per_clip, seed, pairs_cache)
        for m, e in errs.items():
            runs[m].append(e)
            seeds_of[m].append(seed)
            clips_of[m].append(seed_clips.get(m))
        for m, u in seed_used.items():
            used[m].append(u)
    if not any(runs[m] for m in methods) and (methods or not runs["constant"]):
        raise index.error("motion")
    result = {"split": used_split, "requested_split": split, "seeds": seed_list,
              "checkpoints": {m: u for m, u in used.items() if u},
              "methods": {m: {"label": LABELS[m], "seeds": seeds_of[m], "per_seed": r, "mean_std": M.aggregate_seeds(r)}
                          for m, r in runs.items() if r},
              "plots": {}, "missing_runs": index.missing_list()}
    for m, r in result["methods"].items():
        for k in ERRORS:
            log.log_scalar(f"eval/motion/{m}/{k}", r["mean_std"]["all"][k]["mean"])
    for k, unit in (("omega", "rad/s"), ("direction", "rad"), ("scale", "of H")):
        vals = {LABELS[m]: {s: (v[k]["mean"], v[k]["std"]) for s, v in r["mean_std"].items()}
                for m, r in result["methods"].items()}
        result["plots"][k] = _save(log, f"motion/{k}", P.grouped_bars(vals, f"{k} error ({unit})",
                                                                     f"next camera-motion error: {k}"))
    for m, r in result["methods"].items():  # per seed, for the bootstrap over clips (report.md)
        r["per_clip"] = clips_of[m]
    (run_dir / "motion" / "metrics.json").write_text(json.dumps(result, indent=2, default=json_default))
    return result


def run_heldout(*, run_dir: str | Path, log, dataset: dict, size, ckpt_root: str | None = None,
                styles: Sequence[str] = STYLE_NAMES, seeds: int = 1, methods: Sequence[str] = ("proposed",),
                split: str = "test", pairs_per_clip: int = 3) -> dict[str, Any]:
    """Held-out styles: per held-out style h, the runs trained on the other four
    (`heldout_<h>/style|motion/...`, found under `ckpt_root`), tested one-shot on all five."""
    run_dir = Path(run_dir)
    (run_dir / "heldout").mkdir(parents=True, exist_ok=True)
    held_ids = heldout_ids(styles)
    episodes, used_split = eval_episodes(dataset["root"], dataset["repo_id"], KEYS, split)
    index = RunIndex(ckpt_root, dataset)
    seed_list = list(range(int(seeds)))
    result: dict[str, Any] = {"split": used_split, "seeds": seed_list, "held_out": {}, "checkpoints": {},
                              "plots": {}}
    for h in tqdm(held_ids, desc="held-out styles"):
        name = STYLE_NAMES[h]
        specs = motion_specs(methods, seed_list, [h])
        per_method: dict[str, list[dict]] = {m: [] for m in list(methods) + ["constant"]}
        clips_of: dict[str, list[dict | None]] = {m: [] for m in per_method}
        used: dict[str, list[dict]] = {m: [] for m in methods}
        pairs_cache: dict[str, W.MotionData] = {}
        for seed in seed_list:
            errs, seed_used, seed_clips = _seed_errors(index, [s for s in specs if s.seed == seed],
                                                       RunSpec("style", R.MOTION_STYLE_VARIANT, seed, (h,)), episodes,
                                                       pairs_per_clip, seed, pairs_cache)
            for m, e in errs.items():
                per_method[m].append(_seen_unseen(e, name))
                clips_of[m].append(seed_clips.get(m))
            for m, u in seed_used.items():
                used[m].append(u)
        if not any(per_method[m] for m in methods) and (methods or not per_method["constant"]):
            continue
        result["held_out"][name] = {m: {"per_seed": r, "mean_std": M.aggregate_seeds(r), "per_clip": clips_of[m]}
                                    for m, r in per_method.items() if r}
        result["checkpoints"][name] = {m: u for m, u in used.items() if u}
        for m in methods:
            if m in result["held_out"][name]:
                for k in ERRORS:
                    log.log_scalar(f"eval/heldout/{name}/{m}/unseen_{k}",
                                   result["held_out"][name][m]["mean_std"]["unseen"][k]["mean"])
    if not result["held_out"]:
        raise index.error("heldout")
    result["missing_runs"] = index.missing_list()
    m0 = next((m for m in methods if any(m in r for r in result["held_out"].values())), "constant")
    for k in ERRORS:
        vals = {grp: {n: (r[m0]["mean_std"][grp][k]["mean"], r[m0]["mean_std"][grp][k]["std"])
                      for n, r in result["held_out"].items() if m0 in r} for grp in ("unseen", "seen")}
        result["plots"][k] = _save(log, f"heldout/{k}", P.grouped_bars(
            vals, f"{k} error", f"{LABELS[m0]}: held-out (unseen) style vs the four seen styles"))
    (run_dir / "heldout" / "metrics.json").write_text(json.dumps(result, indent=2, default=json_default))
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

