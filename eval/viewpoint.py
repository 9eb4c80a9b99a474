"""Viewpoint prediction (thesis Table 4.2): predictors trained on style-conforming ("professional")
clips vs clips with random camera motion, both tested on the professional test clips.

Test tuples are the thesis' sliding windows (`ViewpointData` without flips): the last K shots and the
desired shot give the next shot. Errors per tuple: screen position of the skeleton centre in pixels
(x̂, ŷ are normalised by half the frame size, so pixels = x̂ · W/2, ŷ · H/2) and the camera position in
the subject frame in metres; mean per model and seed, then mean ± std over seeds. Baseline "keep the
current shot": the next shot = the last past shot, scored the same way on the same tuples. Per-clip means
(`per_clip`) feed the bootstrap intervals of report.md.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mimicam.core import checkpoint as ck
from mimicam.core.jsonio import json_default
from mimicam.datasets import windows as W
from mimicam.eval import metrics as M
from mimicam.eval import plots as P
from mimicam.eval.runs import EvalError, RunIndex, eval_episodes, viewpoint_specs
from mimicam.eval.style import _save, budget_of

KEYS = ["observation.shot", "frame_valid", "style"]
SOURCES = {"professional": "style-conforming clips", "random": "random camera motion"}


@torch.no_grad()
def shot_errors(model, data: W.ViewpointData, width: int, height: int, batch_size: int = 1024) -> dict[str, np.ndarray]:
    """Per-tuple screen error (px) and camera-position error (m) of a viewpoint predictor."""
    model.eval()
    preds = []
    for s in range(0, len(data), batch_size):
        b = data.batch(torch.arange(s, min(s + batch_size, len(data))))
        preds.append(model.predict(b)["shot_next"].numpy())
    pred = np.concatenate(preds)                                           # (N, 5)
    true = data.tensors["shot_next"].numpy()                               # (N, 5)
    return {"screen_px": M.screen_position_error_px(pred, true, width, height),
            "position_m": M.camera_position_error_m(pred[:, 2:], true[:, 2:])}


def keep_current_errors(data: W.ViewpointData, width: int, height: int) -> dict[str, np.ndarray]:
    """Per-tuple errors of the "keep the current shot" baseline: shot_next = the last past shot, scored
    as the model is (screen px, camera position m)."""
    pred = data.tensors["shot_past"][:, -1].numpy()                       # (N, 5)
    true = data.tensors["shot_next"].numpy()                               # (N, 5)
    return {"screen_px": M.screen_position_error_px(pred, true, width, height),
            "position_m": M.camera_position_error_m(pred[:, 2:], true[:, 2:])}


def eval_tuples(episodes, k: int, min_window: int, max_tuples_per_clip: int | None) -> W.ViewpointData:
    """The test tuples (no flips), with the clip id of each tuple (`clip_ids`, None if not recoverable):
    tuples are cut clip by clip, in order, so each tuple's K past shots are K consecutive shots of its clip."""
    data = W.ViewpointData(episodes, k, min_window, False, max_tuples_per_clip, 0)
    def windows(shot: np.ndarray) -> np.ndarray:                            # (T - K + 1, K * 5)
        shot = np.asarray(shot, np.float32)
        return np.lib.stride_tricks.sliding_window_view(shot, (k, shot.shape[1])).reshape(-1, k * shot.shape[1])

    try:
        data.clip_ids = M.assign_clips(data.tensors["shot_past"].numpy().reshape(len(data), -1),
                                       [(e.clip_id, windows(e.data["observation.shot"])) for e in episodes
                                        if len(e.data["observation.shot"]) >= k])
    except ValueError as e:
        print(f"[eval] viewpoint tuples without clip ids ({e}): no per-clip values, no intervals")
        data.clip_ids = None
    return data


def _per_clip(data: W.ViewpointData, err: dict[str, np.ndarray]) -> dict[str, Any] | None:
    return None if data.clip_ids is None else M.per_clip_means(data.clip_ids, err)


def run(*, run_dir: str | Path, log, dataset: dict, size, random_root: str | None = None,
        ckpt_root: str | None = None, seeds: int = 3, split: str = "test", width: int = 640, height: int = 480,
        max_tuples_per_clip: int | None = 400, train_root: str | None = None) -> dict[str, Any]:
    """Table 4.2: screen (px) / relative camera position (m) errors, professional vs random training, on
    the runs found under `ckpt_root` (`viewpoint/<professional|random>/seed_<s>`, matched by the dataset
    they were trained on; the missing ones are listed). K and the shortest window come from each
    checkpoint's model config. `train_root`: the professional runs' training dataset when the test clips are
    another dataset's (e.g. unseen clips with `split=all`); null: `dataset.root`."""
    run_dir = Path(run_dir)
    (run_dir / "viewpoint").mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"width": width, "height": height, "sources": {}, "plots": {}}
    if not random_root or not (Path(random_root) / "meta" / "info.json").exists():
        result["missing"] = (f"no random-camera dataset (tasks.viewpoint.random_root={random_root}): "
                             "only the professional predictor is evaluated")
        random_root = None
    episodes, used_split = eval_episodes(dataset["root"], dataset["repo_id"], KEYS, split)
    result["split"] = used_split
    index = RunIndex(ckpt_root, dataset)
    tests: dict[tuple[int, int], W.ViewpointData] = {}
    specs = viewpoint_specs(int(seeds), random_root, train_root)
    for src in SOURCES:
        per_seed = []
        for spec in (s for s in specs if s.source == src):
            hit = index.need(spec)
            if hit is None:
                continue
            k, min_window = _window(hit)
            if (k, min_window) not in tests:
                tests[(k, min_window)] = eval_tuples(episodes, k, min_window, max_tuples_per_clip)
            result.setdefault("k", k)
            result.setdefault("min_window", min_window)
            result.setdefault("n_tuples", len(tests[(k, min_window)]))
            err = shot_errors(ck.load_model(hit["path"]), tests[(k, min_window)], width, height)
            per_seed.append({"screen_px": float(err["screen_px"].mean()), "position_m": float(err["position_m"].mean()),
                             "seed": spec.seed, "k": k, "min_window": min_window,
                             "checkpoint": str(ck.resolve_checkpoint(hit["path"])), "run": hit["run"],
                             "budget": budget_of(hit["path"]), "per_clip": _per_clip(tests[(k, min_window)], err)})
        if not per_seed:
            continue
        agg = M.aggregate_seeds([{k2: s[k2] for k2 in ("screen_px", "position_m")} for s in per_seed])
        root = (train_root or dataset["root"]) if src == "professional" else random_root
        result["sources"][src] = {"label": SOURCES[src], "root": root, "per_seed": per_seed, "mean_std": agg}
        log.log_scalar(f"eval/viewpoint/{src}/screen_px", agg["screen_px"]["mean"])
        log.log_scalar(f"eval/viewpoint/{src}/position_m", agg["position_m"]["mean"])
    if not result["sources"]:
        raise index.error("viewpoint")
    data = tests[(result["k"], result["min_window"])]
    base = keep_current_errors(data, width, height)
    result["keep_current"] = {"label": "keep the current shot", "k": result["k"], "min_window": result["min_window"],
                              "n_tuples": len(data), "screen_px": float(base["screen_px"].mean()),
                              "position_m": float(base["position_m"].mean()), "per_clip": _per_clip(data, base)}
    log.log_scalar("eval/viewpoint/keep_current/screen_px", result["keep_current"]["screen_px"])
    log.log_scalar("eval/viewpoint/keep_current/position_m", result["keep_current"]["position_m"])
    result["missing_runs"] = index.missing_list()
    panels = {title: {src: (r["mean_std"][key]["mean"], r["mean_std"][key]["std"]) for src, r in result["sources"].items()}
              | {"keep current shot": (result["keep_current"][key], 0.0)}
              for key, title in (("screen_px", "screen position error (px)"),
                                 ("position_m", "relative camera position error (m)"))}
    result["plots"]["errors"] = _save(log, "viewpoint/errors", P.panel_bars(
        panels, f"next-shot error on professional test clips, by training data ({used_split})"))
    (run_dir / "viewpoint" / "metrics.json").write_text(json.dumps(result, indent=2, default=json_default))
    return result


def _window(hit: dict[str, Any]) -> tuple[int, int]:
    """(K past shots, shortest window) of a viewpoint run: its model config (the windows it trained on)."""
    model, data = hit["model"], hit["config"].get("recipe", {}).get("data", {})
    k = model.get("history", data.get("k"))
    min_window = model.get("min_window", data.get("min_window"))
    if k is None or min_window is None:
        raise EvalError(f"{hit['ckpt']}: its model config states no history / min_window")
    return int(k), int(min_window)
