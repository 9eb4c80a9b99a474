"""Shared checks of the model contract (docs/interface.md §4), as fixtures (no package imports)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _seed_and_threads():
    torch.manual_seed(0)
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny models; 2 threads on the shared 2-core box were 40x slower
    yield
    torch.set_num_threads(n)


def _overfit(model, batch, steps=300, lr=1e-2, optim="adam"):
    """Train on one fixed batch; returns (first loss, last loss)."""
    cls = torch.optim.Adam if optim == "adam" else torch.optim.Adamax
    opt = cls(model.parameters(), lr=lr)
    first = last = None
    for _ in range(steps):
        loss, _ = model.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        last = float(loss.detach())
        first = last if first is None else first
    return first, last


def _check_grads(model, batch):
    """Every parameter gets a finite gradient and some are non-zero; the metrics are finite scalars."""
    model.zero_grad()
    loss, metrics = model.compute_loss(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    for k, v in metrics.items():
        assert torch.as_tensor(v).numel() == 1 and torch.isfinite(torch.as_tensor(v)), k
    loss.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, f"{name} got no gradient"
        assert torch.isfinite(p.grad).all(), f"{name} has a non-finite gradient"
        assert p.grad.abs().sum() > 0, f"{name} has an all-zero gradient"


def _check_script(model, inputs, tmp_path, atol=1e-5):
    """torch.jit.script matches eager, survives save/load and carries the normalisation buffers."""
    model.eval()
    scripted = torch.jit.script(model)
    path = tmp_path / f"{type(model).__name__}.pt"
    torch.jit.save(scripted, str(path))
    loaded = torch.jit.load(str(path))
    with torch.no_grad():
        eager = model(*inputs)
        outs = [scripted(*inputs), loaded(*inputs)]
    eager = eager if isinstance(eager, tuple) else (eager,)
    for out in outs:
        out = out if isinstance(out, tuple) else (out,)
        for e, o in zip(eager, out):
            assert e.shape == o.shape
            assert (e - o).abs().max().item() <= atol
    buffers = dict(loaded.named_buffers())
    for key in model.normalization_keys():
        assert key in buffers, f"exported module lacks buffer {key}"
        assert torch.equal(buffers[key], dict(model.named_buffers())[key])
    return loaded


@pytest.fixture
def overfit():
    return _overfit


@pytest.fixture
def check_grads():
    return _check_grads


@pytest.fixture
def check_script():
    return _check_script
