import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from mimicam.core import checkpoint as ck


class Tiny(torch.nn.Module):
    def __init__(self, hidden: int = 4):
        super().__init__()
        self.lin = torch.nn.Linear(3, hidden)
        self.register_buffer("scale", torch.ones(hidden))

    def forward(self, x):
        return self.lin(x) * self.scale


TARGET = f"{Tiny.__module__}.Tiny"


def _trained(tmp_path):
    torch.manual_seed(0)
    model = Tiny(hidden=5)
    model.scale.fill_(2.5)
    opt = torch.optim.Adamax(model.parameters(), lr=1e-2)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=2, gamma=0.5)
    for _ in range(3):
        opt.zero_grad()
        model(torch.randn(7, 3)).pow(2).mean().backward()
        opt.step()
        sched.step()
    return model, opt, sched


def test_round_trip_is_exact(tmp_path):
    model, opt, sched = _trained(tmp_path)
    state = {"optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "step": 3, "rng": ck.rng_state()}
    path = ck.save_checkpoint(tmp_path / "ckpt", 3, model, {"_target_": TARGET, "hidden": 5},
                              recipe="tiny", training_state=state, metrics={"loss": 0.5})
    assert (tmp_path / "ckpt" / "last").read_text() == path.name
    meta = json.loads((path / "config.json").read_text())
    assert meta["model"] == {"_target_": TARGET, "hidden": 5} and meta["step"] == 3

    loaded = ck.load_model(tmp_path / "ckpt")
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k

    restored = ck.load_training_state(tmp_path / "ckpt")
    opt2 = torch.optim.Adamax(loaded.parameters(), lr=1e-2)
    opt2.load_state_dict(restored["optimizer"])
    sched2 = torch.optim.lr_scheduler.StepLR(opt2, step_size=2, gamma=0.5)
    sched2.load_state_dict(restored["scheduler"])
    for s1, s2 in zip(opt.state_dict()["state"].values(), opt2.state_dict()["state"].values()):
        for k in s1:
            assert torch.equal(torch.as_tensor(s1[k]), torch.as_tensor(s2[k]))
    assert sched2.get_last_lr() == sched.get_last_lr()


def test_rng_state_round_trip(tmp_path):
    import random

    state = ck.rng_state()
    ck.save_state(tmp_path / "s", {"rng": state})
    a = (random.random(), np.random.rand(), torch.rand(1).item())
    ck.set_rng_state(ck.load_state(tmp_path / "s")["rng"])
    b = (random.random(), np.random.rand(), torch.rand(1).item())
    assert a == b


def test_no_pickle_in_checkpoint(tmp_path):
    model, opt, _ = _trained(tmp_path)
    path = ck.save_checkpoint(tmp_path / "c", 1, model, {"_target_": TARGET, "hidden": 5},
                              training_state={"optimizer": opt.state_dict()})
    files = sorted(p.name for p in path.rglob("*") if p.is_file())
    assert files == ["config.json", "model.safetensors", "state.json", "tensors.safetensors"]


def test_mismatched_or_missing_checkpoint_is_clear(tmp_path):
    with pytest.raises(ck.CheckpointError, match="no checkpoint"):
        ck.load_model(tmp_path / "nothing")
    model, _, _ = _trained(tmp_path)
    ck.save_checkpoint(tmp_path / "c", 1, model, {"_target_": TARGET, "hidden": 5})
    with pytest.raises(ck.CheckpointError, match="expected"):
        ck.load_model(tmp_path / "c", expect_target="some.Other")
    meta = json.loads((tmp_path / "c" / "step_000001" / "config.json").read_text())
    meta["model"]["hidden"] = 6
    (tmp_path / "c" / "step_000001" / "config.json").write_text(json.dumps(meta))
    # torch's own error names the parameter (load_state_dict raises on shapes even when not strict)
    with pytest.raises((RuntimeError, ck.CheckpointError), match="size mismatch for lin.weight"):
        ck.load_model(tmp_path / "c")
    meta["model"]["hidden"] = 5
    (tmp_path / "c" / "step_000001" / "config.json").write_text(json.dumps(meta))
    weights = tmp_path / "c" / "step_000001" / "model.safetensors"
    state = load_file(str(weights))
    state["lin.w"] = state.pop("lin.weight")
    save_file(state, str(weights))
    with pytest.raises(ck.CheckpointError, match=r"do not match .*missing \['lin.weight'\], unexpected \['lin.w'\]"):
        ck.load_model(tmp_path / "c")


def test_prune_keeps_last_and_best(tmp_path):
    model, _, _ = _trained(tmp_path)
    cfg = {"_target_": TARGET, "hidden": 5}
    ck.save_checkpoint(tmp_path / "c", 1, model, cfg, best=True)
    for s in (2, 3, 4):
        ck.save_checkpoint(tmp_path / "c", s, model, cfg, keep_last=2)
    names = sorted(p.name for p in (tmp_path / "c").glob("step_*"))
    assert names == ["step_000001", "step_000003", "step_000004"]
    assert ck.resolve_checkpoint(tmp_path / "c", "best").name == "step_000001"


def _dataset(root):
    (root / "meta").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    (root / "meta" / "info.json").write_text('{"fps": 4}')
    (root / "data" / "chunk-000" / "episode_000000.parquet").write_bytes(b"\x00\x01rows")
    (root / "videos").mkdir()
    (root / "videos" / "ignored.mp4").write_bytes(b"not hashed")
    return root


def test_run_block_is_written_and_read_back(tmp_path):
    from mimicam.core.runs import make_run, read_run

    ds = _dataset(tmp_path / "ds")
    run = make_run("motion", "duan", 2, ds, "mimicam/x", heldout_styles=[3, 1, 3], style_ckpt=tmp_path / "st")
    assert run["heldout_styles"] == [1, 3] and run["seed"] == 2 and run["variant"] == "duan"
    assert run["dataset"]["root"] == str(ds.resolve()) and run["style_ckpt"] == str((tmp_path / "st").resolve())
    model, _, _ = _trained(tmp_path)
    ck.save_checkpoint(tmp_path / "c", 1, model, {"_target_": TARGET, "hidden": 5}, recipe="motion", run=run)
    assert read_run(tmp_path / "c") == run
    assert json.loads((tmp_path / "c" / "step_000001" / "config.json").read_text())["run"] == run
    assert run["style_checkpoint"] is None  # "st" is no checkpoint
    # a motion run on a trained style root records the folder its `last` pointed at while it trained
    styled = make_run("motion", "proposed", 0, ds, "mimicam/x", style_ckpt=tmp_path / "c")
    assert styled["style_checkpoint"] == str((tmp_path / "c" / "step_000001").resolve())


def test_missing_run_block_names_the_field_and_file(tmp_path):
    from mimicam.core.runs import read_run

    model, _, _ = _trained(tmp_path)
    path = ck.save_checkpoint(tmp_path / "c", 1, model, {"_target_": TARGET, "hidden": 5}, recipe="style")
    with pytest.raises(ck.CheckpointError, match=f"{path / 'config.json'} has no 'run' block"):
        read_run(tmp_path / "c")
    meta = json.loads((path / "config.json").read_text())
    meta["run"] = {"recipe": "style", "seed": 0}
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ck.CheckpointError, match=r"the 'run' block lacks \['variant', 'heldout_styles', 'dataset', "
                                                 r"'style_ckpt'\]"):
        read_run(tmp_path / "c")


def test_dataset_hash_covers_meta_and_data_only(tmp_path):
    import hashlib

    from mimicam.core.runs import dataset_hash

    ds = _dataset(tmp_path / "ds")
    h = dataset_hash(ds)
    want = hashlib.sha256()
    for rel in ("data/chunk-000/episode_000000.parquet", "meta/info.json"):   # sorted relative paths
        want.update(rel.encode() + b"\0" + (ds / rel).read_bytes() + b"\0")
    assert h == "sha256:" + want.hexdigest()
    (ds / "videos" / "ignored.mp4").write_bytes(b"changed")
    assert dataset_hash(ds) == h                                           # videos are not part of it
    (ds / "data" / "chunk-000" / "episode_000000.parquet").write_bytes(b"\x00\x02rows")
    assert dataset_hash(ds) != h                                           # same size, new bytes: new hash
    (ds / "meta" / "info.json").rename(ds / "meta" / "info2.json")
    assert dataset_hash(ds) != h
    with pytest.raises(ck.CheckpointError, match="no LeRobot dataset"):
        dataset_hash(tmp_path / "nothing")
