"""ConvLSTM planner (thesis §4.3): future flow end-point error and keypoint-map error per horizon step,
for several numbers of observed (M) and predicted (N) frames, against a copy-last-frame baseline
(every future frame = the last observed frame's maps).

Errors per test window and horizon step k = 1..N: flow EPE (cells per frame interval, the unit of
`observation.flow`), keypoint-map MSE, and the distance (cells) between predicted and true keypoint
peaks of the present keypoints; per (M, N) the mean per step, then mean ± std over seeds. Per-clip
means per step (`per_clip` per seed, `copy_last_per_clip`) feed the bootstrap intervals of report.md.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mimicam.core import checkpoint as ck
from mimicam.core.jsonio import json_default
from mimicam.datasets import windows as W
from mimicam.eval import metrics as M
from mimicam.eval import plots as P
from mimicam.eval.runs import EvalError, RunIndex, eval_episodes, planner_specs
from mimicam.eval.style import _save, budget_of

KEYS = ["observation.image", "observation.keypoint_maps", "observation.flow", "frame_valid", "style"]
ERRORS = ("flow_epe", "keypoint_mse", "keypoint_peak_cells")


def _step_errors(kp_pred, flow_pred, batch) -> dict[str, np.ndarray]:
    kp_true, flow_true = batch["future_keypoint_maps"].numpy(), batch["future_flow"].numpy()
    return {"flow_epe": M.flow_epe(flow_pred, flow_true),                       # (B, N)
            "keypoint_mse": M.keypoint_map_mse(kp_pred, kp_true),                # (B, N)
            "keypoint_peak_cells": M.keypoint_peak_error(kp_pred, kp_true)}      # (B, N)


@torch.no_grad()
def window_errors(model, data: W.PlannerData, n: int, batch_size: int = 16) -> dict[str, dict[str, np.ndarray]]:
    """Error of every window and horizon step (windows, N) of the model (None: skipped) and of the
    copy-last-frame baseline; keypoint peak error NaN where no keypoint is present."""
    acc: dict[str, dict[str, list[np.ndarray]]] = {"model": {}, "copy_last": {}}
    bg, past = None, torch.tensor(data.past)
    if model is not None:
        model.eval()
        if hasattr(model, "background_maps"):  # each frame encoded once, not once per window it is in
            bg = [model.background_maps(_frames(ep)) for ep in data.episodes]
    for s in range(0, len(data), batch_size):
        idx = torch.arange(s, min(s + batch_size, len(data)))
        b = data.batch(idx)
        last_kp = b["keypoint_maps"][:, -1:].numpy()                               # (B, 1, 13, 20, 40)
        last_flow = b["flow"][:, -1:].numpy()                                       # (B, 1, 2, 20, 40)
        outs = {"copy_last": (np.repeat(last_kp, n, 1), np.repeat(last_flow, n, 1))}
        if model is not None:
            if bg is not None:
                maps = torch.stack([bg[e][t + past] for e, t in (data.index[i] for i in idx.tolist())])
                kp, flow = model.forward_maps(maps, b["keypoint_maps"], b["flow"])
            else:
                kp, flow = model(b["image"], b["keypoint_maps"], b["flow"])
            outs["model"] = (kp.numpy(), flow.numpy())
        for name, (kp, flow) in outs.items():
            for k, v in _step_errors(kp, flow, b).items():
                acc[name].setdefault(k, []).append(v)
    return {name: {k: np.concatenate(v) for k, v in d.items()} for name, d in acc.items() if d}


def _frames(ep: W.Episode) -> torch.Tensor:
    """The clip's RGB frames (T, 3, H, W) in [0, 1], as PlannerData.batch gives them."""
    img = torch.from_numpy(ep.data[W.PlannerData.KEYS["image"]])
    return img.float() / 255.0 if img.dtype == torch.uint8 else img.float()


def horizon_errors(model, data: W.PlannerData, n: int, batch_size: int = 16,
                   windows: dict[str, dict[str, np.ndarray]] | None = None) -> dict[str, dict[str, list[float]]]:
    """Mean error per horizon step (N,) of the model and of the copy-last-frame baseline (from
    `windows`, the output of `window_errors`, when given)."""
    windows = window_errors(model, data, n, batch_size) if windows is None else windows
    return {name: {k: np.nanmean(v, axis=0).tolist() for k, v in d.items()} for name, d in windows.items()}


def window_clip_ids(data: W.PlannerData) -> list[str]:
    """Clip id of every window of `data`."""
    return [data.episodes[e].clip_id for e, _ in data.index]


def run(*, run_dir: str | Path, log, dataset: dict, size, root: str | None = None, ckpt_root: str | None = None,
        mn: Sequence[Sequence[int]] = ((3, 3), (5, 5)), seeds: int = 1, split: str = "test") -> dict[str, Any]:
    """Per-step planner errors for every (M, N) in `mn`, with the copy-last-frame baseline, on the runs
    found under `ckpt_root` (`planner/M<m>_N<n>/seed_<s>`; the missing ones are listed)."""
    run_dir = Path(run_dir)
    (run_dir / "planner").mkdir(parents=True, exist_ok=True)
    root = root or dataset["root"]
    episodes, used_split = eval_episodes(root, dataset["repo_id"], KEYS, split)
    index = RunIndex(ckpt_root, dataset)
    specs = planner_specs(mn, int(seeds), root if root != dataset["root"] else None)
    result: dict[str, Any] = {"split": used_split, "root": root, "choices": {}, "plots": {}}
    curves: dict[str, dict[str, list[float]]] = {k: {} for k in ERRORS}
    for m, n in [tuple(int(x) for x in c) for c in mn]:
        try:
            data = W.PlannerData(episodes, m, n, flip=False)
        except W.DatasetError as e:
            result["choices"][f"M{m}_N{n}"] = {"m": m, "n": n, "skipped": str(e)}
            continue
        per_seed, base, used, clips_model, clips_base = [], None, [], [], None
        clip_ids = window_clip_ids(data)
        for spec in (s for s in specs if s.mn == (m, n)):
            hit = index.need(spec)
            if hit is None:
                continue
            windows = window_errors(ck.load_model(hit["path"]), data, n)
            errs = horizon_errors(None, data, n, windows=windows)
            per_seed.append(errs["model"])
            used.append({"seed": spec.seed, "checkpoint": str(ck.resolve_checkpoint(hit["path"])), "run": hit["run"],
                         "budget": budget_of(hit["path"])})
            base = errs["copy_last"]
            clips_model.append(M.per_clip_means(clip_ids, windows["model"]))
            clips_base = M.per_clip_means(clip_ids, windows["copy_last"])
        if not per_seed:
            result["choices"][f"M{m}_N{n}"] = {"m": m, "n": n, "skipped": "no trained run (see missing_runs)"}
            continue
        agg = {k: [M.mean_std([s[k][i] for s in per_seed]) for i in range(n)] for k in ERRORS}
        result["choices"][f"M{m}_N{n}"] = {"m": m, "n": n, "n_windows": len(data), "per_seed": per_seed,
                                           "checkpoints": used, "mean_std": agg, "copy_last": base,
                                           "mean_over_steps": {k: float(np.nanmean([s["mean"] for s in agg[k]]))
                                                               for k in ERRORS},
                                           "copy_last_mean_over_steps": {k: float(np.nanmean(base[k])) for k in ERRORS},
                                           "per_clip": clips_model, "copy_last_per_clip": clips_base}
        for k in ERRORS:
            curves[k][f"M={m}, N={n}"] = [s["mean"] for s in agg[k]]
            curves[k][f"copy-last baseline (N={n})"] = base[k]
        log.log_scalar(f"eval/planner/M{m}_N{n}/flow_epe", result["choices"][f"M{m}_N{n}"]["mean_over_steps"]["flow_epe"])
    if not any("mean_std" in c for c in result["choices"].values()):
        if index.missing:
            raise index.error("planner")
        raise EvalError(f"no (M, N) choice of {list(mn)} fits the test clips of {root}")
    result["missing_runs"] = index.missing_list()
    for k, unit in (("flow_epe", "EPE (cells / frame)"), ("keypoint_mse", "keypoint-map MSE"),
                    ("keypoint_peak_cells", "keypoint peak error (cells)")):
        result["plots"][k] = _save(log, f"planner/{k}", P.per_step_curves(curves[k], unit, f"planner: {k} per horizon step"))
    (run_dir / "planner" / "metrics.json").write_text(json.dumps(result, indent=2, default=json_default))
    return result
