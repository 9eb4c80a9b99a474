"""Viewpoint prediction (thesis Table 4.2): predictors trained on style-conforming ("professional")
clips vs clips with random camera motion, both tested on the professional test clips.

Test tuples are the thesis' sliding windows (`ViewpointData` without flips): the last K shots and the
desired shot give the next shot. Errors per tuple: screen position of the skeleton centre in pixels
(x̂, ŷ are normalised by half the frame size, so pixels = x̂ · W/2, ŷ · H/2) and the camera position in
the subject frame in metres; mean per model and seed, then mean ± std over seeds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mimicam.datasets import windows as W
from mimicam.eval import metrics as M
from mimicam.eval import plots as P
from mimicam.eval.runs import EvalError, eval_episodes, find_runs, train_stage
from mimicam.eval.style import _json_default, _save
from mimicam.train import checkpoint as ck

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


def _same(a: str | None, b: str | None) -> bool:
    return bool(a) and bool(b) and Path(a).resolve() == Path(b).resolve()


def run(*, run_dir: str | Path, log, dataset: dict, size, random_root: str | None = None,
        ckpt_root: str | None = None, seeds: int = 3, split: str = "test", width: int = 640, height: int = 480,
        k: int = 5, min_window: int = 20, max_tuples_per_clip: int | None = 400, train_missing: bool = True,
        ) -> dict[str, Any]:
    """Table 4.2: screen (px) / relative camera position (m) errors, professional vs random training."""
    run_dir = Path(run_dir)
    (run_dir / "viewpoint").mkdir(parents=True, exist_ok=True)
    roots = {"professional": dataset["root"], "random": random_root}
    result: dict[str, Any] = {"width": width, "height": height, "k": k, "min_window": min_window,
                              "sources": {}, "plots": {}}
    if not random_root or not (Path(random_root) / "meta" / "info.json").exists():
        result["missing"] = (f"no random-camera dataset (tasks.viewpoint.random_root={random_root}): "
                             "only the professional predictor is evaluated")
        roots.pop("random")
    episodes, used_split = eval_episodes(dataset["root"], dataset["repo_id"], KEYS, split)
    result["split"] = used_split
    test = W.ViewpointData(episodes, k, min_window, False, max_tuples_per_clip, 0)
    result["n_tuples"] = len(test)
    found = find_runs(ckpt_root, "viewpoint") + find_runs(run_dir / "checkpoints", "viewpoint")
    for src, root in roots.items():
        per_seed = []
        for seed in range(int(seeds)):
            path = next((r["path"] for r in found if int(r["seed"] or 0) == seed
                         and _same(r["config"].get("dataset", {}).get("root"), root)), None)
            if path is None:
                if not train_missing:
                    raise EvalError(f"no viewpoint checkpoint trained on {root} (seed {seed}) under {ckpt_root}")
                path = train_stage(["stage=viewpoint", f"seed={seed}", f"dataset.root={root}",
                                    f"dataset.repo_id={dataset['repo_id']}"],
                                   run_dir / "checkpoints" / "viewpoint" / src / f"seed_{seed}",
                                   run_dir / "train_logs" / f"viewpoint_{src}_{seed}", size)
            model = ck.load_model(path)
            if getattr(model, "history", k) != k:
                raise EvalError(f"{path}: viewpoint model has K={model.history} past shots, the evaluation K={k} "
                                "(set tasks.viewpoint.k)")
            err = shot_errors(model, test, width, height)
            per_seed.append({"screen_px": float(err["screen_px"].mean()), "position_m": float(err["position_m"].mean()),
                             "checkpoint": str(ck.resolve_checkpoint(path))})
        agg = M.aggregate_seeds([{k2: v for k2, v in s.items() if k2 != "checkpoint"} for s in per_seed])
        result["sources"][src] = {"label": SOURCES[src], "root": root, "per_seed": per_seed, "mean_std": agg}
        log.log_scalar(f"eval/viewpoint/{src}/screen_px", agg["screen_px"]["mean"])
        log.log_scalar(f"eval/viewpoint/{src}/position_m", agg["position_m"]["mean"])
    panels = {title: {src: (r["mean_std"][key]["mean"], r["mean_std"][key]["std"]) for src, r in result["sources"].items()}
              for key, title in (("screen_px", "screen position error (px)"),
                                 ("position_m", "relative camera position error (m)"))}
    result["plots"]["errors"] = _save(log, "viewpoint/errors", P.panel_bars(
        panels, f"next-shot error on professional test clips, by training data ({used_split})"))
    (run_dir / "viewpoint" / "metrics.json").write_text(json.dumps(result, indent=2, default=_json_default))
    return result
