"""Run identity: what a checkpoint is, written by `mimicam-train` into every checkpoint's config.json.

```
"run": {"recipe": "motion", "variant": "proposed", "heldout_styles": [3], "seed": 0,
        "dataset": {"root": "/abs/data/built/lerobot", "repo_id": "mimicam/synthetic", "hash": "sha256:..."},
        "style_ckpt": "/abs/checkpoints/heldout_orbiting/style/fg_bg_att/seed_0"}
```
`variant` is the model config's `variant:` key (configs/model/*.yaml), `heldout_styles` the style ids the
run never saw (`recipe.data.exclude_styles`), `style_ckpt` the frozen style extractor of a motion run
(null otherwise) and `style_checkpoint` the checkpoint folder it resolved to when the run trained (what
the predictor's inputs came from: the onboard chain must embed with the same one). Evaluation matches
runs on the RUN_FIELDS only; nothing is inferred from model arguments. The dataset hash is sha256 over the relative path and bytes of every file under
`<root>/meta` and `<root>/data`, in sorted order.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mimicam.core.checkpoint import CheckpointError, resolve_checkpoint

RUN = "run"
RUN_FIELDS = ("recipe", "variant", "heldout_styles", "seed", "dataset", "style_ckpt")
HASHED_FOLDERS = ("meta", "data")


def _dataset_files(root: Path) -> list[tuple[str, Path]]:
    files = []
    for folder in HASHED_FOLDERS:
        base = root / folder
        if base.is_dir():
            files += [(p.relative_to(root).as_posix(), p) for p in base.rglob("*") if p.is_file()]
    return sorted(files)


def dataset_hash(root: str | Path) -> str:
    """Content hash ("sha256:<hex>") of a LeRobot dataset: relative path + bytes of every file under
    `meta/` and `data/`, sorted (read once per training run; `eval/runs.RunIndex` keeps one per root)."""
    root = Path(root).resolve()
    files = _dataset_files(root)
    if not files:
        raise CheckpointError(f"no LeRobot dataset at {root} (no files under meta/ or data/) to hash")
    h = hashlib.sha256()
    for rel, p in files:
        h.update(rel.encode() + b"\0")
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        h.update(b"\0")
    return "sha256:" + h.hexdigest()


def make_run(recipe: str, variant: str, seed: int, dataset_root: str | Path | None, repo_id: str | None,
             heldout_styles: Sequence[int] = (), style_ckpt: str | Path | None = None) -> dict[str, Any]:
    """The `run` block of one training run (absolute paths, sorted held-out ids, the dataset's hash);
    a recipe that reads no LeRobot dataset (`dataset_root` None) gets nulls in `dataset`."""
    if dataset_root:
        root = Path(dataset_root).resolve()
        dataset = {"root": str(root), "repo_id": None if repo_id is None else str(repo_id), "hash": dataset_hash(root)}
    else:
        dataset = {"root": None, "repo_id": None, "hash": None}
    return {"recipe": str(recipe), "variant": str(variant),
            "heldout_styles": sorted({int(s) for s in heldout_styles}), "seed": int(seed), "dataset": dataset,
            "style_ckpt": str(Path(style_ckpt).resolve()) if style_ckpt else None,
            "style_checkpoint": _resolved(style_ckpt)}


def _resolved(ckpt: str | Path | None) -> str | None:
    """The checkpoint folder a root resolves to now (its `last`), None when there is none."""
    if not ckpt:
        return None
    try:
        return str(resolve_checkpoint(ckpt).resolve())
    except CheckpointError:
        return None


def run_of(meta: dict[str, Any], where: str | Path) -> dict[str, Any]:
    """The validated `run` block of a checkpoint's config.json (`meta`, read from `where`)."""
    run = meta.get(RUN)
    if not isinstance(run, dict):
        raise CheckpointError(
            f"{where} has no '{RUN}' block (recipe, variant, held-out styles, seed, dataset hash; written by "
            "mimicam-train since the run-identity format of issue #12): retrain this checkpoint with "
            "mimicam-train (`mimicam-eval task=plan ckpt=<root>` prints the commands)")
    lacking = [k for k in RUN_FIELDS if k not in run]
    if lacking:
        raise CheckpointError(f"{where}: the '{RUN}' block lacks {lacking} (it has {sorted(run)}); "
                              "retrain this checkpoint with mimicam-train")
    return run


def read_run(ckpt: str | Path) -> dict[str, Any]:
    """The `run` block of a checkpoint (folder or checkpoint root); CheckpointError names what is missing."""
    path = resolve_checkpoint(ckpt) / "config.json"
    return run_of(json.loads(path.read_text()), path)
