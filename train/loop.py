"""One training loop for every recipe: model, loss, data and optimiser are chosen by the config.

The model brings `compute_loss(batch) -> (loss, metrics)`, `compute_normalization` /
`set_normalization` and `forward_inputs(batch)`; the recipe's data builder brings
{"train": WindowSet, "val": WindowSet}. The loop adds seeding, Adamax, gradient clipping, validation
each epoch, best/last checkpoints, exact resume, rerun logging and DistributedDataParallel.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from mimicam.core import checkpoint as ck
from mimicam.core.run_log import RunLogger


class TrainError(Exception):
    """A training run that cannot start as configured."""


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class _LossModule(torch.nn.Module):
    """Routes DDP's forward to `compute_loss`, so gradients are all-reduced as usual."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch: dict[str, torch.Tensor]):
        return self.model.compute_loss(batch)


def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return rank, world


def _epoch_order(n: int, seed: int, epoch: int, rank: int, world: int, batch_size: int) -> list[torch.Tensor]:
    """The batches of one epoch for one rank: a seeded permutation, split evenly across ranks."""
    g = torch.Generator().manual_seed(seed * 100_003 + epoch)
    perm = torch.randperm(n, generator=g)
    per_rank = n // world if world > 1 else n
    perm = perm[rank * per_rank:(rank + 1) * per_rank] if world > 1 else perm
    return [perm[i:i + batch_size] for i in range(0, len(perm), batch_size)]


def _mean_metrics(acc: dict[str, float], count: int) -> dict[str, float]:
    return {k: v / max(count, 1) for k, v in acc.items()}


def _as_float(v: Any) -> float:
    return float(v.detach().item()) if isinstance(v, torch.Tensor) else float(v)


@torch.no_grad()
def evaluate(model: torch.nn.Module, data, batch_size: int) -> dict[str, float]:
    """Sample-weighted mean of the loss and metrics over a WindowSet."""
    model.eval()
    acc: dict[str, float] = {}
    n = 0
    for start in range(0, len(data), batch_size):
        idx = torch.arange(start, min(start + batch_size, len(data)))
        loss, metrics = model.compute_loss(data.batch(idx))
        b = len(idx)
        acc["loss"] = acc.get("loss", 0.0) + _as_float(loss) * b
        for k, v in metrics.items():
            acc[k] = acc.get(k, 0.0) + _as_float(v) * b
        n += b
    model.train()
    return _mean_metrics(acc, n)


def _run_identity(cfg: DictConfig, recipe: str, variant: str, seed: int) -> dict[str, Any]:
    """The checkpoint's `run` block (mimicam.core.runs): recipe, variant, held-out styles, seed, dataset."""
    from mimicam.core.runs import make_run

    data, dataset = cfg.recipe.get("data") or {}, cfg.get("dataset") or {}
    return make_run(recipe, variant, seed, data.get("root") or dataset.get("root"),
                    data.get("repo_id") or dataset.get("repo_id"), data.get("exclude_styles") or (),
                    data.get("style_ckpt") if recipe == "motion" else None)


def _clips_note(data: dict[str, Any]) -> str:
    c = data.get("clips")
    return f" (from {c['train']} / {c['val']} clips{', a subset' if c['subset'] else ''})" if c else ""


def train(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Train one recipe as configured; returns a summary (best/last checkpoints, metrics)."""
    from hydra.utils import instantiate

    rank, world = _dist_info()
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)
    is_main = rank == 0
    tcfg = cfg.train
    seed = int(cfg.seed)
    seed_everything(seed)

    recipe = str(cfg.recipe.name)
    ckpt_root = Path(str(cfg.ckpt_dir))
    has_ckpt = (ckpt_root / ck.LAST).exists()
    if has_ckpt and not cfg.resume and not cfg.overwrite:
        raise TrainError(f"{ckpt_root} already holds checkpoints of a run: pass resume=true to continue it, "
                         f"overwrite=true to start over, or ckpt_dir=<new dir>")
    if cfg.resume and not has_ckpt:
        raise TrainError(f"resume=true but {ckpt_root} has no 'last' checkpoint")
    variant, model_cfg = ck.split_model_config(OmegaConf.to_container(cfg.model, resolve=True))
    if not variant:
        raise TrainError(f"model config {model_cfg.get('_target_')} has no 'variant' key: every configs/model/*.yaml "
                         "names the method / ablation it is (variant: <name>), checkpoints record it")

    t0 = time.time()
    # The model declares its windows (window_spec: K / min_window, M / N, snippet length / stride) and
    # the recipe's data builder reads them. The instance that declares them is built under a forked
    # RNG and the model is built again after the data, so the seeded RNG stream (data, e.g. loading the
    # frozen style extractor, then model init) and hence the initial weights are those of before.
    with torch.random.fork_rng(devices=[]):
        window_spec = getattr(ck.build_model(model_cfg), "window_spec", None)
    data = instantiate(cfg.recipe.data, _convert_="all",
                       **({"window_spec": window_spec} if window_spec is not None else {}))
    train_set, val_set = data["train"], data["val"]
    run_info = _run_identity(cfg, recipe, variant, seed)
    if data.get("clips"):  # eval/curves.py draws the metric against it; a subset run is no default run
        run_info |= {"train_clips": int(data["clips"]["train"]), "clip_subset": bool(data["clips"]["subset"])}
    model = ck.build_model(model_cfg)
    batch_size = int(cfg.size.batch_size if tcfg.batch_size is None else tcfg.batch_size)

    # Normalisation statistics of the training split, stored inside the model (and its exports).
    # (a window set may offer its frames once instead of every window: the planner's image stacks)
    norm_batches = train_set.normalization_batches() if hasattr(train_set, "normalization_batches") else \
        (train_set.batch(torch.arange(s, min(s + 256, len(train_set)))) for s in range(0, len(train_set), 256))
    model.set_normalization(model.compute_normalization(norm_batches))

    optimizer = instantiate(tcfg.optimizer, params=model.parameters())
    scheduler = instantiate(tcfg.scheduler, optimizer=optimizer) if tcfg.get("scheduler") else None
    step, epoch, start_batch = 0, 0, 0
    best = math.inf if tcfg.monitor_mode == "min" else -math.inf
    # the learning curve (eval/curves.py): one entry per validation, kept in the training state
    history: list[dict[str, float]] = []
    if cfg.resume:
        state = ck.load_training_state(ckpt_root)
        model_resumed = ck.load_model(ckpt_root, expect_target=model_cfg["_target_"])
        model.load_state_dict(model_resumed.state_dict())
        optimizer.load_state_dict(state["optimizer"])
        if scheduler is not None and state.get("scheduler") is not None:
            scheduler.load_state_dict(state["scheduler"])
        step, epoch, start_batch = int(state["step"]), int(state["epoch"]), int(state["batch_in_epoch"])
        best = float(state["best"])
        history = list(state.get("history") or [])
        ck.set_rng_state(state["rng"])

    wrapped = _LossModule(model)
    if world > 1:
        wrapped = torch.nn.parallel.DistributedDataParallel(wrapped, find_unused_parameters=True)

    epochs = int(cfg.size.epochs if tcfg.epochs is None else tcfg.epochs)
    max_steps = cfg.size.max_steps if tcfg.max_steps is None else tcfg.max_steps
    max_steps = int(max_steps) if max_steps is not None else None
    steps_per_epoch = len(_epoch_order(len(train_set), seed, 0, rank, world, batch_size))
    total = min(epochs * steps_per_epoch, max_steps) if max_steps else epochs * steps_per_epoch
    log = RunLogger(run_dir, name=f"train_{recipe}", enabled=is_main)
    if is_main:
        log.log_text("config", "```yaml\n" + OmegaConf.to_yaml(cfg, resolve=True) + "\n```")
        print(f"[train] recipe={recipe} model={model_cfg['_target_']} train={len(train_set)} val={len(val_set)} "
              f"samples{_clips_note(data)}, {steps_per_epoch} steps/epoch, {total} steps, data ready in {time.time() - t0:.1f}s")
    example = tuple(t[:2] for t in model.forward_inputs(val_set.batch(torch.arange(min(2, len(val_set))))))
    resolved_cfg = OmegaConf.to_container(cfg, resolve=True)

    def save(is_best: bool, metrics: dict[str, float]) -> Path | None:
        if not is_main:
            return None
        state = {"optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict() if scheduler else None,
                 "step": step, "epoch": epoch, "batch_in_epoch": batch_in_epoch, "best": best,
                 "rng": ck.rng_state(), "history": history}
        return ck.save_checkpoint(ckpt_root, step, model, model_cfg, recipe=recipe, run=run_info, config=resolved_cfg,
                                  training_state=state, metrics=metrics, example_inputs=example,
                                  best=is_best, keep_last=int(tcfg.keep_last))

    grad_clip = float(tcfg.grad_clip) if tcfg.grad_clip else None
    val_metrics: dict[str, float] = {}
    bar = tqdm(total=total, initial=step, desc=f"train {recipe}", disable=not is_main or not tcfg.progress,
               dynamic_ncols=True)
    batch_in_epoch = start_batch
    done = max_steps is not None and step >= max_steps
    model.train()
    loss_sum, loss_n = 0.0, 0  # training loss since the last validation
    while epoch < epochs and not done:
        order = _epoch_order(len(train_set), seed, epoch, rank, world, batch_size)
        for batch_in_epoch in range(start_batch, len(order)):
            batch = train_set.batch(order[batch_in_epoch])
            loss, metrics = wrapped(batch)
            if not torch.isfinite(loss):
                raise TrainError(f"non-finite loss {loss.item()} at step {step} (recipe {recipe})")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
            optimizer.step()
            step += 1
            loss_value = _as_float(loss)  # one device sync per step, for the curve, the log and the bar
            loss_sum, loss_n = loss_sum + loss_value, loss_n + 1
            if is_main and step % int(tcfg.log_every) == 0:
                log.log_scalar("train/loss", loss_value, step)
                log.log_scalars({k: _as_float(v) for k, v in metrics.items()}, step, prefix="train/")
                log.log_scalar("train/lr", optimizer.param_groups[0]["lr"], step)
            bar.update(1)
            bar.set_postfix(loss=f"{loss_value:.4f}")
            if max_steps is not None and step >= max_steps:
                done = True
                batch_in_epoch += 1
                break
        else:
            batch_in_epoch = len(order)
        epoch_finished = batch_in_epoch >= len(order)
        if epoch_finished:
            epoch, start_batch, batch_in_epoch = epoch + 1, 0, 0
            if scheduler is not None:
                scheduler.step()
        else:
            start_batch = batch_in_epoch
        val_metrics = evaluate(model, val_set, batch_size)
        key = str(tcfg.monitor).removeprefix("val/")
        value = val_metrics.get(key, val_metrics["loss"])
        improved = value < best if tcfg.monitor_mode == "min" else value > best
        if improved:
            best = value
        history.append({"step": step, "epoch": epoch, "train_loss": loss_sum / max(loss_n, 1)}
                       | {f"val/{k}": float(v) for k, v in val_metrics.items()})
        loss_sum, loss_n = 0.0, 0
        if is_main:
            log.log_scalars(val_metrics, step, prefix="val/")
            tqdm.write(f"[train] epoch {epoch} step {step}: " +
                       " ".join(f"val/{k}={v:.4f}" for k, v in val_metrics.items()))
        save(improved, {f"val/{k}": v for k, v in val_metrics.items()})
    bar.close()
    summary = {"recipe": recipe, "steps": step, "epochs": epoch, "checkpoints": str(ckpt_root),
               "last": str(ck.resolve_checkpoint(ckpt_root)) if is_main else None,
               "val": val_metrics, "best": best, "monitor": str(tcfg.monitor),
               "seconds": time.time() - t0}
    if is_main:
        Path(run_dir, "train_summary.json").write_text(json.dumps(summary, indent=2))
        log.close()
    if world > 1:
        torch.distributed.barrier()
    return summary
