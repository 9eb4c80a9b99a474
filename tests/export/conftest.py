"""Helpers for the export tests: run an exported file in a fresh torch-only interpreter."""

import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from mimicam.export.torchscript import read_extra_files

FRESH = textwrap.dedent("""
    import json, sys
    import numpy as np
    import torch
    path, expected = sys.argv[1], sys.argv[2]
    files = {"config.json": "", "input_spec.json": "", "version.json": ""}
    model = torch.jit.load(path, map_location="cpu", _extra_files=files)
    spec = json.loads(files["input_spec.json"])
    g = torch.Generator().manual_seed(123)
    inputs = []
    for s in spec["inputs"]:
        dtype = getattr(torch, s["dtype"])
        t = torch.randn(s["shape"], generator=g)
        inputs.append(t > 0 if dtype == torch.bool else t.to(dtype))
    with torch.no_grad():
        out = model(*inputs)
    out = out if isinstance(out, (tuple, list)) else (out,)
    ref = np.load(expected)
    for i, o in enumerate(out):
        diff = float(np.abs(o.numpy() - ref[f"output_{i}"]).max())
        assert diff <= 1e-6, (i, diff)
    by_name = {s["name"]: t for s, t in zip(spec["inputs"], inputs)}
    n_methods = 0
    for m, info in spec.get("methods", {}).items():
        if not info["checked"]:
            continue
        with torch.no_grad():
            res = getattr(model, m)(*[by_name[n] for n in info["inputs"]])
        res = res if isinstance(res, (tuple, list)) else (res,)
        for i, o in enumerate(res):
            diff = float(np.abs(o.numpy() - ref[f"{m}_{i}"]).max())
            assert diff <= 1e-6, (m, i, diff)
        n_methods += 1
    assert "mimicam" not in sys.modules and not any(m.startswith("mimicam") for m in sys.modules)
    print("FRESH-OK", json.loads(files["config.json"]).get("stage"), "methods", n_methods)
""")


def _run_fresh(path, expected, cwd):
    """Load and run an exported file in a new interpreter that imports torch and numpy only."""
    return subprocess.run([sys.executable, "-c", FRESH, str(path), str(expected)], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def _spec_inputs(spec):
    """The same inputs the fresh process builds from input_spec.json."""
    g = torch.Generator().manual_seed(123)
    out = []
    for s in spec["inputs"]:
        dtype = getattr(torch, s["dtype"])
        t = torch.randn(s["shape"], generator=g)
        out.append(t > 0 if dtype == torch.bool else t.to(dtype))
    return out


def _save_expected(model, path, tmp_path):
    spec = read_extra_files(path)["input_spec.json"]
    with torch.no_grad():
        out = model.eval()(*_spec_inputs(spec))
    out = out if isinstance(out, (tuple, list)) else (out,)
    arrays = {f"output_{i}": o.numpy() for i, o in enumerate(out)}
    inputs = _spec_inputs(spec)
    by_name = {s["name"]: t for s, t in zip(spec["inputs"], inputs)}
    for m, info in spec.get("methods", {}).items():
        if info["checked"]:
            with torch.no_grad():
                res = getattr(model, m)(*[by_name[n] for n in info["inputs"]])
            res = res if isinstance(res, (tuple, list)) else (res,)
            arrays.update({f"{m}_{i}": o.numpy() for i, o in enumerate(res)})
    np.savez(tmp_path / "expected.npz", **arrays)
    return tmp_path / "expected.npz"




@pytest.fixture
def fresh_check():
    """`run(path, expected_npz, cwd)` and `save_expected(model, path, dir)` for fresh-process checks."""
    return SimpleNamespace(run=_run_fresh, save_expected=_save_expected, spec_inputs=_spec_inputs)
