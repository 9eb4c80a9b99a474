"""Per-stage training data: which windows each stage trains on, built from the LeRobot dataset.

Each builder returns {"train": StageData, "val": StageData}; the loop only sees those.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from mimicam.datasets import windows as W


def _episodes(root: str, repo_id: str, keys: list[str] | None, held_out: list[str] | None = None):
    eps = W.load_episodes(Path(root), repo_id, keys=keys)
    train = [e for e in eps if e.split == "train"]
    val = [e for e in eps if e.split == "val"]
    if not train:
        raise W.DatasetError(f"dataset {root} has no training clips")
    if not val:
        warnings.warn(f"dataset {root} has no validation clips; validating on the training clips")
        val = train
    return train, val


def viewpoint(root: str, repo_id: str, k: int = 5, min_window: int = 20, flip: bool = True,
              max_tuples_per_clip: int | None = None, seed: int = 0) -> dict[str, W.StageData]:
    """Shot tuples (s_≤t, s_d → s_e) of thesis §4.2."""
    train, val = _episodes(root, repo_id, ["observation.shot", "frame_valid", "style"])
    return {"train": W.ViewpointData(train, k, min_window, flip, max_tuples_per_clip, seed),
            "val": W.ViewpointData(val, k, min_window, False, max_tuples_per_clip, seed)}


def planner(root: str, repo_id: str, m: int, n: int, flip: bool = True) -> dict[str, W.StageData]:
    """M observed + N future frames of maps for the ConvLSTM planner (thesis §4.3)."""
    keys = ["observation.image", "observation.keypoint_maps", "observation.flow", "frame_valid", "style"]
    train, val = _episodes(root, repo_id, keys)
    return {"train": W.PlannerData(train, m, n, flip), "val": W.PlannerData(val, m, n, False)}


def style(root: str, repo_id: str, flip: bool = True, crops_per_clip: int = 4, min_snippets: int = 4,
          seed: int = 0) -> dict[str, W.StageData]:
    """Snippet sequences of single-style clips for the style extractor (thesis §4.4)."""
    keys = ["observation.fg", "observation.bg_motion", "style"]
    train, val = _episodes(root, repo_id, keys)
    return {"train": W.StyleData(train, flip, crops_per_clip, min_snippets, seed),
            "val": W.StyleData(val, False, 0, min_snippets, seed)}


def motion(root: str, repo_id: str, style_ckpt: str, pairs_per_clip: int = 3, flip: bool = True,
           seed: int = 0) -> dict[str, Any]:
    """DTW-matched content/style snippet pairs (thesis Eq. 4.15) from a frozen style extractor."""
    from mimicam.train.checkpoint import load_model

    if not style_ckpt:
        raise W.DatasetError("stage=motion needs a trained style extractor: pass "
                             "stage.data.style_ckpt=<checkpoint dir of stage=style>")
    style_model = load_model(style_ckpt)
    if not hasattr(style_model, "embed_snippets"):
        raise W.DatasetError(f"{style_ckpt} is a {type(style_model).__name__}, not a style extractor "
                             "(it has no embed_snippets)")
    keys = ["observation.fg", "observation.bg_motion", "action.camera_motion", "style"]
    train, val = _episodes(root, repo_id, keys)
    return W.motion_train_val(train, val, style_model, pairs_per_clip, flip, seed, root)
