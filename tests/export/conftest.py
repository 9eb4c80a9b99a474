"""Helpers for the export tests: run an exported file in a fresh torch-only interpreter."""

import importlib
import os
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from mimicam.export.torchscript import export_model, read_extra_files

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
        assert not any(m == "mimicam" or m.startswith("mimicam.") for m in sys.modules)
        print("FRESH-OK", json.loads(files["config.json"]).get("recipe"), "methods", n_methods, flush=True)

    assert "mimicam" not in sys.modules and not any(m.startswith("mimicam") for m in sys.modules)
    print("NO-MIMICAM")
""")


def _run_fresh(path, expected, cwd, *more):
    """Load and run exported files in one new interpreter that imports torch and numpy only.
    `more` = further (path, expected) pairs, all checked in the same process."""
    args = [str(path), str(expected)] + [str(x) for pair in more for x in pair]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", FRESH, *args], cwd=cwd, env=env, capture_output=True, text=True,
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




@pytest.fixture(autouse=True)
def one_torch_thread():
    """Export tests run TorchScript's first (profiling) calls: on 2 shared cores one thread was ~3x faster."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _helpers():
    return SimpleNamespace(run=_run_fresh, save_expected=_save_expected, spec_inputs=_spec_inputs)


@pytest.fixture
def fresh_check():
    """`run(path, expected_npz, cwd, *more_pairs)` and `save_expected(model, path, dir)`."""
    return _helpers()



B = 2
# module: (class, kwargs, forward inputs per docs/interface.md §4, exported methods the runtime uses)
MODELS = {
    "viewpoint_lstm": ("ViewpointLSTM", {"hidden_size": 32},
                       lambda g: (torch.randn(B, 5, 5, generator=g), torch.randn(B, 5, generator=g)), []),
    "convlstm_planner": ("ConvLSTMPlanner", {},
                         lambda g: (torch.rand(B, 5, 3, 160, 320, generator=g),
                                    torch.rand(B, 5, 13, 20, 40, generator=g),
                                    torch.randn(B, 5, 2, 20, 40, generator=g)), []),
    "style_extractor": ("StyleExtractor", {},
                        lambda g: (torch.randn(B, 4, 8, 6, generator=g), torch.randn(B, 4, 8, 128, generator=g),
                                   torch.tensor([[True, True, True, False], [True, True, False, False]])),
                        ["embed_snippets", "style_feature"]),
    "motion_predictor": ("MotionPredictor", {},
                         lambda g: (torch.randn(B, 160, generator=g), torch.randn(B, 64, generator=g),
                                    torch.randn(B, 128, generator=g), torch.randn(B, 7, generator=g),
                                    torch.randn(B, 7, generator=g)), ["context"]),
}


def build_model(module: str):
    """A model of models/ with random, non-trivial normalisation buffers, and its example inputs."""
    cls_name, kwargs, make_inputs, methods = MODELS[module]
    # no skip when a model does not import: a broken model must fail the export tests, not hide them
    model = getattr(importlib.import_module(f"mimicam.models.{module}"), cls_name)(**kwargs)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for name, buf in model.named_buffers():
            if buf.is_floating_point():
                buf.copy_(0.5 + torch.rand(buf.shape, generator=g))
    return model, make_inputs(g), methods


@pytest.fixture(scope="session")
def exported_models(tmp_path_factory):
    """Each model of models/ exported once (parity-checked by export_model): module →
    {"path", "expected" (npz for the fresh-process check), "methods" the runtime needs, "batch"}."""
    out = {}
    n_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _export_all(out, tmp_path_factory)
    finally:
        torch.set_num_threads(n_threads)
    return out


def _export_all(out, tmp_path_factory):
    for module in MODELS:
        model, inputs, _ = build_model(module)
        d = tmp_path_factory.mktemp(module)
        path = export_model(model, inputs, d / f"{module}.pt", {"config": {"recipe": module}})
        out[module] = {"path": path, "expected": _save_expected(model, path, d), "methods": MODELS[module][3],
                       "batch": B}
