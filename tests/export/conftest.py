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
    for path, expected in zip(sys.argv[1::2], sys.argv[2::2]):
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
        print("FRESH-OK", json.loads(files["config.json"]).get("stage"), "methods", n_methods)

    assert "mimicam" not in sys.modules and not any(m.startswith("mimicam") for m in sys.modules)
    print("NO-MIMICAM")
""")


def _run_fresh(path, expected, cwd, *more):
    """Load and run exported files in one new interpreter that imports torch and numpy only.
    `more` = further (path, expected) pairs, all checked in the same process."""
    args = [str(path), str(expected)] + [str(x) for pair in more for x in pair]
    return subprocess.run([sys.executable, "-c", FRESH, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=180, check=False)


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




def _helpers():
    return SimpleNamespace(run=_run_fresh, save_expected=_save_expected, spec_inputs=_spec_inputs)


@pytest.fixture
def fresh_check():
    """`run(path, expected_npz, cwd, *more_pairs)` and `save_expected(model, path, dir)`."""
    return _helpers()


@pytest.fixture(scope="module")
def fresh_check_module():
    return _helpers()
