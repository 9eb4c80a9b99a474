"""Finding and training the checkpoints an evaluation needs.

An evaluation either finds trained checkpoints under a root (`ckpt=...`; every folder with a `last`
pointer is a run, identified by its stored config) or trains what is missing with
`mimicam.train.loop.train`, composing the `train` config with overrides and the evaluation's `size.*`
(so `debug=default` on the evaluation shrinks the trainings too).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from mimicam.datasets import windows as W
from mimicam.train import checkpoint as ck

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")

#: style-extractor ablations of the thesis' Table 4.7: key -> (model config, label)
STYLE_VARIANTS: dict[str, tuple[str, str]] = {
    "fg_only": ("style_fg_only", "FG-only"),
    "bg_only": ("style_bg_only", "BG-only"),
    "fg_bg": ("style_fg_bg", "FG+BG"),
    "fg_bg_att": ("style_fg_bg_att", "FG+BG+Att"),
}


class EvalError(Exception):
    """An evaluation that cannot run as configured (missing data or checkpoints)."""


# -- finding checkpoints -----------------------------------------------------------------------
def find_runs(root: str | Path | None, stage: str | None = None) -> list[dict[str, Any]]:
    """Every checkpoint root below `root` ({"path", "ckpt", "config", "stage", "seed"}), optionally of one stage."""
    if not root or not Path(root).exists():
        return []
    out = []
    for pointer in sorted(Path(root).rglob(ck.LAST)):
        if not pointer.is_file():
            continue
        try:
            ckpt = ck.resolve_checkpoint(pointer.parent)
            meta = json.loads((ckpt / "config.json").read_text())
        except (ck.CheckpointError, OSError, json.JSONDecodeError):
            continue
        if stage is not None and meta.get("stage") != stage:
            continue
        out.append({"path": str(pointer.parent), "ckpt": str(ckpt), "config": meta.get("config", {}),
                    "model": meta.get("model", {}), "stage": meta.get("stage"),
                    "seed": meta.get("config", {}).get("seed")})
    return out


def style_variant(model_cfg: dict[str, Any]) -> str:
    """Ablation key (fg_only, bg_only, fg_bg, fg_bg_att) of a style-extractor model config."""
    fg, bg, att = (bool(model_cfg.get(k, True)) for k in ("use_fg", "use_bg", "use_attention"))
    if fg and bg:
        return "fg_bg_att" if att else "fg_bg"
    return "fg_only" if fg else "bg_only"


def excluded_styles(run: dict[str, Any]) -> list[int]:
    return sorted(int(s) for s in (run["config"].get("stage", {}).get("data", {}).get("exclude_styles") or []))


# -- training ----------------------------------------------------------------------------------
def compose_train_config(overrides: Sequence[str], size: DictConfig | dict | None = None) -> DictConfig:
    """The `train` config with overrides; `size` (the evaluation's) replaces the size knobs."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():   # inside a Hydra app or a test's initialize block
        cfg = compose(config_name="train", overrides=list(overrides))
    else:
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose(config_name="train", overrides=list(overrides))
    if size is not None:
        OmegaConf.set_struct(cfg, False)
        cfg.size = OmegaConf.merge(cfg.size, OmegaConf.create(OmegaConf.to_container(size, resolve=True)
                                                             if isinstance(size, DictConfig) else size))
    return cfg


#: extra `mimicam-train` overrides per stage for the trainings evaluations run (eval.yaml `train_overrides`)
STAGE_OVERRIDES: dict[str, list[str]] = {}


def train_stage(overrides: Sequence[str], ckpt_dir: str | Path, run_dir: str | Path,
                size: DictConfig | dict | None = None, progress: bool = False) -> str:
    """Train one stage (resuming a finished run in `ckpt_dir` is skipped); returns the checkpoint root."""
    from mimicam.train.loop import train

    ckpt_dir = Path(ckpt_dir)
    if (ckpt_dir / ck.LAST).exists():
        return str(ckpt_dir)
    stage = next((o.split("=", 1)[1] for o in overrides if o.startswith("stage=")), "")
    extra = list(STAGE_OVERRIDES.get(stage, []))
    cfg = compose_train_config(list(overrides) + extra +
                               [f"ckpt_dir={ckpt_dir}", f"train.progress={str(progress).lower()}"], size)
    train(cfg, run_dir)
    return str(ckpt_dir)


# -- data builders with held-out styles (stage.data._target_ for the held-out trainings) ----------
def _without(episodes: list[W.Episode], exclude: Sequence[int]) -> list[W.Episode]:
    ex = {int(s) for s in exclude}
    return [e for e in episodes if e.single_style is not None and e.single_style not in ex]


def _train_val(root: str, repo_id: str, keys: list[str], exclude: Sequence[int]):
    from mimicam.train.data import _episodes

    train, val = _episodes(root, repo_id, keys)
    train, val = _without(train, exclude), _without(val, exclude)
    if not train:
        raise W.DatasetError(f"dataset {root} has no training clips outside the held-out styles {list(exclude)}")
    return train, val or train


def style_data(root: str, repo_id: str, exclude_styles: Sequence[int] = (), flip: bool = True,
               crops_per_clip: int = 4, min_snippets: int = 4, seed: int = 0) -> dict[str, W.StageData]:
    """`mimicam.train.data.style` without the clips of `exclude_styles` (held-out style evaluation)."""
    train, val = _train_val(root, repo_id, ["observation.fg", "observation.bg_motion", "style"], exclude_styles)
    return {"train": W.StyleData(train, flip, crops_per_clip, min_snippets, seed),
            "val": W.StyleData(val, False, 0, min_snippets, seed)}


def motion_data(root: str, repo_id: str, style_ckpt: str, exclude_styles: Sequence[int] = (),
                pairs_per_clip: int = 3, flip: bool = True, seed: int = 0) -> dict[str, W.StageData]:
    """`mimicam.train.data.motion` without the clips of `exclude_styles`; validates on the training pairs
    (with a warning) when the validation clips give none."""
    style_model = ck.load_model(style_ckpt)
    keys = ["observation.fg", "observation.bg_motion", "action.camera_motion", "style"]
    train, val = _train_val(root, repo_id, keys, exclude_styles)
    return W.motion_train_val(train, val, style_model, pairs_per_clip, flip, seed, root)


# -- evaluation data -----------------------------------------------------------------------------
def eval_episodes(root: str, repo_id: str, keys: list[str], split: str = "test") -> tuple[list[W.Episode], str]:
    """Episodes of the evaluation split; falls back to 'val' (then 'train') when it is empty, and says so.
    `split="all"`: every episode (a dataset built only for testing, none of it seen in training)."""
    eps = W.load_episodes(Path(root), repo_id, keys=keys)
    if split == "all":
        if not eps:
            raise EvalError(f"dataset {root} has no episodes")
        return eps, "all"
    for s in (split, "val", "train"):
        chosen = [e for e in eps if e.split == s]
        if chosen:
            return chosen, s
    raise EvalError(f"dataset {root} has no episodes")
