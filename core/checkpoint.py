"""Checkpoints as plain data: no pickled classes anywhere.

```
<ckpt_root>/
  last                      text file: name of the newest checkpoint folder
  best                      text file: name of the best checkpoint folder (if any)
  step_000120/
    config.json             {"recipe", "step", "run": what the run is (core/runs.py),
                             "model": {"_target_", **kwargs}, "config": resolved Hydra cfg, "metrics"}
    model.safetensors       state dict, normalisation buffers included
    example_inputs.safetensors   optional: real forward inputs (input_0..input_k) for export parity checks
    training_state/
      tensors.safetensors   optimizer / scheduler / RNG tensors, flattened
      state.json            everything else (step, epoch, param groups, RNG states, ...)
```
A checkpoint folder is written under a temporary name and renamed, so it is complete or absent.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from mimicam.core.jsonio import atomic_write_text

LAST, BEST = "last", "best"


class CheckpointError(Exception):
    """A checkpoint that is absent, incomplete or does not match what the caller expects."""


# -- flattening nested state (optimizer, scheduler, rng) into tensors + JSON ------------------------
def _flatten(obj: Any, prefix: str, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(obj, torch.Tensor):
        key = prefix or "value"
        tensors[key] = obj.detach().cpu().contiguous()
        return {"__tensor__": key}
    if isinstance(obj, dict):
        return {"__dict__": [[_flatten(k, f"{prefix}.k{i}", tensors), _flatten(v, f"{prefix}.{i}", tensors)]
                             for i, (k, v) in enumerate(obj.items())]}
    if isinstance(obj, tuple):
        return {"__tuple__": [_flatten(v, f"{prefix}.{i}", tensors) for i, v in enumerate(obj)]}
    if isinstance(obj, list):
        return [_flatten(v, f"{prefix}.{i}", tensors) for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise CheckpointError(f"cannot store {type(obj).__name__} in a checkpoint (plain data only)")


def _unflatten(obj: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(obj, dict):
        if "__tensor__" in obj:
            return tensors[obj["__tensor__"]]
        if "__dict__" in obj:
            return {_unflatten(k, tensors): _unflatten(v, tensors) for k, v in obj["__dict__"]}
        if "__tuple__" in obj:
            return tuple(_unflatten(v, tensors) for v in obj["__tuple__"])
        if "__ndarray__" in obj:
            return np.asarray(obj["__ndarray__"], dtype=obj["dtype"])
        return {k: _unflatten(v, tensors) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unflatten(v, tensors) for v in obj]
    return obj


def save_state(folder: Path, state: dict[str, Any]) -> None:
    """Store a nested dict of tensors / plain data as tensors.safetensors + state.json."""
    folder.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {}
    meta = _flatten(state, "s", tensors)
    save_file(tensors if tensors else {"__empty__": torch.zeros(0)}, str(folder / "tensors.safetensors"))
    (folder / "state.json").write_text(json.dumps(meta))


def load_state(folder: Path) -> dict[str, Any]:
    tensors = load_file(str(folder / "tensors.safetensors"))
    meta = json.loads((folder / "state.json").read_text())
    return _unflatten(meta, tensors)


# -- RNG ----------------------------------------------------------------------------------------
def rng_state() -> dict[str, Any]:
    """Python, numpy and torch global RNG states as plain data."""
    np_state = np.random.get_state()
    return {"python": random.getstate(), "numpy": list(np_state), "torch": torch.get_rng_state()}


def set_rng_state(state: dict[str, Any]) -> None:
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    np_state = state["numpy"]
    np.random.set_state((np_state[0], np.asarray(np_state[1], dtype=np.uint32), *np_state[2:]))
    torch.set_rng_state(state["torch"])


# -- checkpoint folders -------------------------------------------------------------------------
def save_checkpoint(
    root: str | Path,
    step: int,
    model: torch.nn.Module,
    model_config: dict[str, Any],
    *,
    recipe: str = "",
    run: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
    training_state: dict[str, Any] | None = None,
    metrics: dict[str, float] | None = None,
    example_inputs: tuple[torch.Tensor, ...] | None = None,
    best: bool = False,
    keep_last: int = 2,
) -> Path:
    """Write `<root>/step_<step>/` atomically, point `last` (and `best`) at it, prune old ones.

    `model_config` is {"_target_": "module.Class", **constructor kwargs}: enough to rebuild the model.
    `run` is the run's identity (`mimicam.core.runs.make_run`), stored as the top-level "run" block.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    name = f"step_{int(step):06d}"
    final = root / name
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{name}."))
    try:
        meta = {"recipe": recipe, "step": int(step), **({"run": run} if run is not None else {}),
                "model": model_config, "config": config or {}, "metrics": metrics or {}}
        (tmp / "config.json").write_text(json.dumps(meta, indent=2, default=str))
        state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
        save_file(state, str(tmp / "model.safetensors"))
        if example_inputs is not None:
            save_file({f"input_{i}": t.detach().cpu().contiguous() for i, t in enumerate(example_inputs)},
                      str(tmp / "example_inputs.safetensors"))
        if training_state is not None:
            save_state(tmp / "training_state", training_state)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    atomic_write_text(root / LAST, name)
    if best:
        atomic_write_text(root / BEST, name)
    _prune(root, keep_last)
    return final


def _prune(root: Path, keep_last: int) -> None:
    protected = {(root / p).read_text().strip() for p in (LAST, BEST) if (root / p).exists()}
    steps = sorted(p for p in root.glob("step_*") if p.is_dir())
    for p in steps[:-keep_last] if keep_last > 0 else []:
        if p.name not in protected:
            shutil.rmtree(p, ignore_errors=True)


def resolve_checkpoint(path: str | Path, which: str = LAST) -> Path:
    """A checkpoint folder from either the folder itself or a checkpoint root (follows `last`/`best`)."""
    path = Path(path)
    if (path / "config.json").exists():
        return path
    for root in (path, path / "checkpoints"):
        pointer = root / which
        if pointer.exists():
            ckpt = root / pointer.read_text().strip()
            if (ckpt / "config.json").exists():
                return ckpt
            raise CheckpointError(f"{pointer} points at {ckpt}, which is missing or incomplete")
    raise CheckpointError(f"no checkpoint at {path} (expected config.json or a '{which}' pointer)")


def read_config(ckpt: str | Path) -> dict[str, Any]:
    return json.loads((resolve_checkpoint(ckpt) / "config.json").read_text())


#: key of a model config that names the method / ablation it is (configs/model/*.yaml); not a kwarg
VARIANT = "variant"


def split_model_config(model_config: dict[str, Any]) -> tuple[str | None, dict[str, Any]]:
    """(variant name, {"_target_", **kwargs}) of a model config: the variant is not passed to the class."""
    cfg = dict(model_config)
    return cfg.pop(VARIANT, None), cfg


def build_model(model_config: dict[str, Any]) -> torch.nn.Module:
    """Instantiate a model from {"_target_", **kwargs} (no pickles); a `variant` key is ignored."""
    from hydra.utils import instantiate

    return instantiate(split_model_config(model_config)[1], _convert_="all")


def load_model(ckpt: str | Path, expect_target: str | None = None, map_location: str = "cpu") -> torch.nn.Module:
    """Rebuild the model of a checkpoint and load its weights (strict)."""
    folder = resolve_checkpoint(ckpt)
    meta = json.loads((folder / "config.json").read_text())
    target = meta["model"].get("_target_")
    if expect_target is not None and target != expect_target:
        raise CheckpointError(f"{folder} holds a {target} model, expected {expect_target}")
    model = build_model(meta["model"])
    state = load_file(str(folder / "model.safetensors"), device=map_location)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(f"{folder}: weights do not match {target}: missing {sorted(missing)}, "
                              f"unexpected {sorted(unexpected)}")
    return model


def load_training_state(ckpt: str | Path) -> dict[str, Any]:
    folder = resolve_checkpoint(ckpt) / "training_state"
    if not (folder / "state.json").exists():
        raise CheckpointError(f"{folder.parent} has no training_state/ (was it exported weights only?)")
    return load_state(folder)


def load_example_inputs(ckpt: str | Path) -> tuple[torch.Tensor, ...] | None:
    path = resolve_checkpoint(ckpt) / "example_inputs.safetensors"
    if not path.exists():
        return None
    t = load_file(str(path))
    return tuple(t[f"input_{i}"] for i in range(len(t)))
