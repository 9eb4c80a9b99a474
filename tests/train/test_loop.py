"""The generic loop on a toy recipe: learning, exact resume, clear errors, DDP gradient averaging."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from mimicam.core import checkpoint as ck
from mimicam.datasets.windows import WindowSet
from mimicam.train.loop import TrainError, train


class ToyData(WindowSet):
    def __init__(self, n: int, seed: int):
        g = torch.Generator().manual_seed(seed)
        x = torch.randn(n, 4, generator=g)
        self.tensors = {"x": x, "y": x @ torch.tensor([1.0, -2.0, 0.5, 3.0]) + 0.1}


def toy_data(n: int = 64, clips: int | None = None):
    out = {"train": ToyData(n, 0), "val": ToyData(16, 1)}
    return out | ({"clips": {"train": clips, "val": 2, "subset": True}} if clips else {})


class ToyModel(torch.nn.Module):
    def __init__(self, hidden: int = 8, dropout: float = 0.1):
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(4, hidden), torch.nn.Tanh(), torch.nn.Dropout(dropout),
                                       torch.nn.Linear(hidden, 1))
        self.register_buffer("mean", torch.zeros(4))

    @staticmethod
    def compute_normalization(batches):
        xs = torch.cat([b["x"] for b in batches])
        return {"mean": xs.mean(0)}

    def set_normalization(self, stats):
        self.mean.copy_(stats["mean"])

    def forward(self, x):
        return self.net(x - self.mean).squeeze(-1)

    def forward_inputs(self, batch):
        return (batch["x"],)

    def compute_loss(self, batch):
        err = self(batch["x"]) - batch["y"]
        return err.pow(2).mean(), {"mae": err.abs().mean()}


MOD = ToyModel.__module__


def _cfg(tmp_path: Path, **over):
    cfg = {
        "seed": 3, "resume": False, "overwrite": False, "ckpt_dir": str(tmp_path / "ckpt"),
        "size": {"epochs": 50, "max_steps": None, "batch_size": 8},
        "recipe": {"name": "toy", "data": {"_target_": f"{MOD}.toy_data", "n": 64}},
        "model": {"_target_": f"{MOD}.ToyModel", "variant": "toy", "hidden": 8},
        "train": {"optimizer": {"_target_": "torch.optim.Adamax", "lr": 0.02},
                  "scheduler": {"_target_": "torch.optim.lr_scheduler.StepLR",
                                "step_size": 3, "gamma": 0.9},
                  "epochs": None, "max_steps": None, "batch_size": None, "grad_clip": 5.0,
                  "monitor": "val/loss", "monitor_mode": "min", "keep_last": 2, "log_every": 1,
                  "progress": False},
    }
    cfg = OmegaConf.create(cfg)
    cfg.merge_with(OmegaConf.create(over))
    return cfg


def test_loop_learns_and_writes_checkpoints(tmp_path):
    summary = train(_cfg(tmp_path, size={"epochs": 30}), tmp_path / "run")
    y_var = ToyData(16, 1).tensors["y"].var().item()
    assert summary["val"]["loss"] < 0.05 * y_var, summary
    model = ck.load_model(tmp_path / "ckpt")
    assert torch.allclose(model.mean, ToyData(64, 0).tensors["x"].mean(0))
    assert (tmp_path / "run" / "train_toy.rrd").exists()
    rows = [json.loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert any(r["name"] == "val/mae" for r in rows)
    assert ck.load_example_inputs(tmp_path / "ckpt")[0].shape == (2, 4)


def test_the_run_block_records_how_many_clips_a_run_trained_on(tmp_path):
    train(_cfg(tmp_path, size={"max_steps": 2}, recipe={"data": {"clips": 7}}), tmp_path / "run")
    run = json.loads((ck.resolve_checkpoint(tmp_path / "ckpt") / "config.json").read_text())["run"]
    assert run["train_clips"] == 7 and run["clip_subset"] is True
    train(_cfg(tmp_path / "b", size={"max_steps": 2}), tmp_path / "run_b")
    assert "train_clips" not in json.loads((ck.resolve_checkpoint(tmp_path / "b" / "ckpt") / "config.json").read_text())["run"]


def test_resume_matches_uninterrupted(tmp_path):
    # 13 steps is mid-epoch (8 steps/epoch): resume must continue inside the epoch
    full = _cfg(tmp_path / "a", size={"max_steps": 26})
    train(full, tmp_path / "run_a")
    half = _cfg(tmp_path / "b", size={"max_steps": 13})
    train(half, tmp_path / "run_b1")
    resumed = _cfg(tmp_path / "b", size={"max_steps": 26}, resume=True)
    train(resumed, tmp_path / "run_b2")
    a, b = ck.load_model(tmp_path / "a" / "ckpt"), ck.load_model(tmp_path / "b" / "ckpt")
    for (k, va), (_, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.allclose(va, vb, atol=1e-6), k
    # the learning curve: one entry per validation (each epoch's end, and where a run stopped), kept across the resume
    ha = ck.load_training_state(tmp_path / "a" / "ckpt")["history"]
    hb = ck.load_training_state(tmp_path / "b" / "ckpt")["history"]
    assert [h["step"] for h in ha] == [8, 16, 24, 26] and [h["step"] for h in hb] == [8, 13, 16, 24, 26]
    assert [h["epoch"] for h in ha] == [1, 2, 3, 3]
    assert [h["val/loss"] for h in ha] == pytest.approx([h["val/loss"] for h in hb if h["step"] != 13], rel=1e-5)
    assert ha[0]["train_loss"] > ha[-1]["train_loss"] > 0


def test_existing_run_needs_resume_or_overwrite(tmp_path):
    train(_cfg(tmp_path, size={"max_steps": 2}), tmp_path / "r1")
    with pytest.raises(TrainError, match="resume=true"):
        train(_cfg(tmp_path, size={"max_steps": 2}), tmp_path / "r2")
    with pytest.raises(TrainError, match="no 'last'"):
        train(_cfg(tmp_path / "other", resume=True), tmp_path / "r3")


DDP_WORKER = """
import copy, os, sys, importlib.util
import torch, torch.distributed as dist
from omegaconf import OmegaConf
spec = importlib.util.spec_from_file_location("toy_loop_mod", {here!r})
mod = importlib.util.module_from_spec(spec); sys.modules["toy_loop_mod"] = mod; spec.loader.exec_module(mod)
from mimicam.core import checkpoint as ck
from mimicam.train.loop import train

# keep the initial weights of each model the loop builds, the model it trains, and every training batch
init, trained, seen = {{}}, {{}}, []
_build, _loss = ck.build_model, mod.ToyModel.compute_loss
def build_model(cfg):
    model = _build(cfg)
    init[id(model)] = copy.deepcopy(model.state_dict())
    return model
def compute_loss(self, batch):
    if self.training:
        trained[id(self)] = self
        seen.append({{k: v.detach().clone() for k, v in batch.items()}})
    return _loss(self, batch)
ck.build_model, mod.ToyModel.compute_loss = build_model, compute_loss

cfg = OmegaConf.load(sys.argv[1])
train(cfg, sys.argv[2])
rank, world = dist.get_rank(), dist.get_world_size()
(model,) = trained.values()  # one model trained, built by the loop
flat = torch.cat([p.detach().flatten() for p in model.parameters()])
gathered = [torch.zeros_like(flat) for _ in range(world)]
dist.all_gather(gathered, flat)  # the weights each rank holds in memory after training
torch.save({{"init": init[id(model)], "final": model.state_dict(), "batches": seen, "gathered": gathered}},
           os.path.join(sys.argv[3], f"rank{{rank}}.pt"))
dist.destroy_process_group()
print("RANK_DONE", rank, flush=True)
"""


def _sgd_steps(model: ToyModel, batches: list[dict[str, torch.Tensor]], lr: float) -> ToyModel:
    opt = torch.optim.SGD(model.parameters(), lr=lr)
    for batch in batches:
        loss, _ = model.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model


def test_ddp_two_ranks_equal_one_process_on_the_union_batch(tmp_path):
    """torchrun, 2 gloo ranks, each on its own shard: DDP averages the gradients, so the weights after
    6 SGD steps (across an epoch boundary) equal one process trained on the union of both ranks' batches;
    both ranks hold the same weights in memory. Plain SGD (no clipping, no scheduler): an update
    proportional to the gradient, so summed instead of averaged gradients, or unsynchronised ranks, show."""
    steps, lr = 6, 0.05
    script = tmp_path / "ddp_worker.py"
    script.write_text(DDP_WORKER.format(here=str(Path(__file__).resolve())))
    cfg = _cfg(tmp_path, size={"max_steps": steps, "batch_size": 8}, model={"dropout": 0.0},
               train={"optimizer": {"_target_": "torch.optim.SGD", "lr": lr}, "scheduler": None,
                      "grad_clip": None})
    cfg.recipe.data._target_ = "toy_loop_mod.toy_data"
    cfg.model._target_ = "toy_loop_mod.ToyModel"
    OmegaConf.save(cfg, tmp_path / "cfg.yaml")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                          str(script), str(tmp_path / "cfg.yaml"), str(tmp_path / "run"), str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=180)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.count("RANK_DONE") == 2
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))

    # the two ranks agree in memory (each rank's own weights, gathered, not rank 0's checkpoint)
    for g in (r0["gathered"], r1["gathered"]):
        assert torch.equal(g[0], g[1]), "ranks hold different weights"
    for k in r0["final"]:
        assert torch.equal(r0["final"][k], r1["final"][k]), k

    # each step the ranks trained on different samples (8 each)
    assert len(r0["batches"]) == len(r1["batches"]) == steps
    for b0, b1 in zip(r0["batches"], r1["batches"]):
        assert len(b0["x"]) == len(b1["x"]) == 8
        assert torch.cdist(b0["x"], b1["x"]).min() > 0, "the two ranks got overlapping shards"

    def fresh() -> ToyModel:
        m = ToyModel(hidden=8, dropout=0.0)
        m.load_state_dict(r0["init"])
        m.set_normalization(m.compute_normalization([ToyData(64, 0).tensors]))
        return m

    union = [{k: torch.cat([b0[k], b1[k]]) for k in b0} for b0, b1 in zip(r0["batches"], r1["batches"])]
    ref = _sgd_steps(fresh(), union, lr).state_dict()
    solo = _sgd_steps(fresh(), r0["batches"], lr).state_dict()  # rank 0's shard alone: what no averaging gives
    for k, v in r0["final"].items():
        assert torch.allclose(v, ref[k], rtol=1e-5, atol=1e-6), (k, (v - ref[k]).abs().max().item())
    gap = max((r0["final"][k] - solo[k]).abs().max().item() for k in solo)
    assert gap > 1e-3, f"the check cannot tell the union batch from one shard (gap {gap:.2e})"
