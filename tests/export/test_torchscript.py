import numpy as np
import pytest
import torch
from torch import nn

from mimicam.export.torchscript import ExportParityError, export_model, read_extra_files


class NormalisedHead(nn.Module):
    """Stand-in with the models' contract: tensors in/out, normalisation buffers inside, tuple output."""

    def __init__(self, d_in: int = 6, d_out: int = 3):
        super().__init__()
        self.register_buffer("mean", torch.linspace(-1, 1, d_in))
        self.register_buffer("std", torch.linspace(0.5, 2, d_in))
        self.fc = nn.Linear(d_in, d_out)

    def forward(self, x: torch.Tensor, mask: torch.Tensor):
        h = self.fc((x - self.mean) / self.std)  # (B, d_out)
        return h * mask[:, None].float(), h.softmax(-1)


class ScriptDiffers(nn.Module):
    """Broken on purpose: the scripted path computes something else than eager."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.jit.is_scripting():
            return x * 1.001
        return x


class TraceFreezesBranch(nn.Module):
    """Broken on purpose: not scriptable (varargs), and a data-dependent branch that tracing freezes."""

    def forward(self, *xs):
        x = xs[0]
        if float(x.mean()) > 0:
            return x * 2
        return -x


def _inputs():
    g = torch.Generator().manual_seed(0)
    return torch.randn(4, 6, generator=g), torch.tensor([True, False, True, True])


def test_export_writes_spec_and_reloads(tmp_path):
    model = NormalisedHead()
    out = export_model(model, _inputs(), tmp_path / "head.pt", {"config": {"recipe": "head", "k": 3}})
    assert out == tmp_path / "head.pt" and out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["head.pt"]  # no temp file left
    extra = read_extra_files(out)
    assert extra["config.json"] == {"recipe": "head", "k": 3}
    spec = extra["input_spec.json"]
    assert spec["method"] == "script"
    assert [(i["name"], i["shape"], i["dtype"]) for i in spec["inputs"]] == [("x", [4, 6], "float32"),
                                                                            ("mask", [4], "bool")]
    assert [o["name"] for o in spec["outputs"]] == ["output_0", "output_1"]
    assert extra["version.json"]["torch"] == torch.__version__
    loaded = torch.jit.load(str(out))
    x, m = _inputs()
    ref = model(x[:1], m[:1])
    got = loaded(x[:1], m[:1])  # batch of one, as on the drone
    assert torch.allclose(ref[0], got[0], atol=1e-6) and torch.allclose(ref[1], got[1], atol=1e-6)


def test_parity_error_when_script_differs_and_nothing_written(tmp_path):
    with pytest.raises(ExportParityError, match=r"output 'output' max abs diff .* > 1e-05"):
        export_model(ScriptDiffers(), (torch.full((2, 3), 5.0),), tmp_path / "bad.pt", {})
    assert list(tmp_path.iterdir()) == []


def test_parity_error_when_trace_freezes_a_branch(tmp_path):
    x = torch.tensor([[3.0, 3.0], [-1.0, -1.0]])  # batch mean > 0, last sample alone < 0
    with (pytest.warns(torch.jit.TracerWarning),
          pytest.raises(ExportParityError, match=r"trace, sample slice 2\): output 'output'")):
        export_model(TraceFreezesBranch(), (x,), tmp_path / "bad.pt", {})
    assert list(tmp_path.iterdir()) == []


def test_fresh_process_loads_with_torch_only(tmp_path, fresh_check):
    model = NormalisedHead()
    path = export_model(model, _inputs(), tmp_path / "head.pt", {"config": {"recipe": "head"}})
    expected = fresh_check.save_expected(model, path, tmp_path)
    bad = dict(np.load(expected))
    bad["output_1"] = bad["output_1"] + 1e-3  # the check can fail: perturbed expectations are caught
    np.savez(tmp_path / "bad.npz", **bad)
    res = fresh_check.run(path, expected, tmp_path, (path, tmp_path / "bad.npz"))  # one interpreter, both
    assert "FRESH-OK head methods 0" in res.stdout, res.stderr[-2000:]
    assert res.stdout.count("FRESH-OK") == 1 and res.returncode != 0
    assert "AssertionError" in res.stderr
