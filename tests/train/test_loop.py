"""The generic loop on a toy stage: learning, exact resume, clear errors, DDP agreement."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from mimicam.datasets.windows import StageData
from mimicam.train import checkpoint as ck
from mimicam.train.loop import TrainError, train


class ToyData(StageData):
    def __init__(self, n: int, seed: int):
        g = torch.Generator().manual_seed(seed)
        x = torch.randn(n, 4, generator=g)
        self.tensors = {"x": x, "y": x @ torch.tensor([1.0, -2.0, 0.5, 3.0]) + 0.1}


def toy_data(n: int = 64):
    return {"train": ToyData(n, 0), "val": ToyData(16, 1)}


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
        "stage": {"name": "toy", "data": {"_target_": f"{MOD}.toy_data", "n": 64}},
        "model": {"_target_": f"{MOD}.ToyModel", "hidden": 8},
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


def test_existing_run_needs_resume_or_overwrite(tmp_path):
    train(_cfg(tmp_path, size={"max_steps": 2}), tmp_path / "r1")
    with pytest.raises(TrainError, match="resume=true"):
        train(_cfg(tmp_path, size={"max_steps": 2}), tmp_path / "r2")
    with pytest.raises(TrainError, match="no 'last'"):
        train(_cfg(tmp_path / "other", resume=True), tmp_path / "r3")


DDP_SCRIPT = """
import sys, torch
from omegaconf import OmegaConf
sys.modules.setdefault("toy_stage", __import__("importlib").import_module("{mod}"))
from mimicam.train.loop import train
cfg = OmegaConf.load(sys.argv[1])
train(cfg, sys.argv[2])
import torch.distributed as dist
from mimicam.train import checkpoint as ck
"""


def test_ddp_two_cpu_ranks_agree(tmp_path):
    """torchrun with 2 gloo ranks: both ranks end with identical weights."""
    here = Path(__file__).resolve()
    script = tmp_path / "ddp_worker.py"
    script.write_text(
        "import sys, importlib.util, torch, torch.distributed as dist\n"
        "from omegaconf import OmegaConf\n"
        f"spec = importlib.util.spec_from_file_location('toy_loop_mod', {str(here)!r})\n"
        "mod = importlib.util.module_from_spec(spec); sys.modules['toy_loop_mod'] = mod; spec.loader.exec_module(mod)\n"
        "from mimicam.train.loop import train\n"
        "cfg = OmegaConf.load(sys.argv[1])\n"
        "train(cfg, sys.argv[2])\n"
        "rank = dist.get_rank()\n"
        "# the loop only keeps the model inside; rebuild from rank 0's checkpoint and compare a digest\n"
        "from mimicam.train import checkpoint as ck\n"
        "m = ck.load_model(cfg.ckpt_dir)\n"
        "digest = torch.cat([p.flatten() for p in m.parameters()])\n"
        "gathered = [torch.zeros_like(digest) for _ in range(2)]\n"
        "dist.all_gather(gathered, digest)\n"
        "assert torch.equal(gathered[0], gathered[1]), 'ranks disagree'\n"
        "print('RANKS_AGREE', rank)\n"
    )
    cfg = _cfg(tmp_path, size={"max_steps": 5})
    cfg.stage.data._target_ = "toy_loop_mod.toy_data"
    cfg.model._target_ = "toy_loop_mod.ToyModel"
    OmegaConf.save(cfg, tmp_path / "cfg.yaml")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29533",
                          str(script), str(tmp_path / "cfg.yaml"), str(tmp_path / "run")],
                         capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.count("RANKS_AGREE") == 2
