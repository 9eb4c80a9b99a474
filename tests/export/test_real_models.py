"""Every model of models/ exports (scripted, normalisation inside) and runs in a torch-only process."""

import importlib

import pytest
import torch
from mimicam.export.torchscript import export_model, read_extra_files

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
                                    torch.randn(B, 128, generator=g), torch.randn(B, 7, generator=g)), ["context"]),
}


def build_model(module: str):
    """A model of models/ with random, non-trivial normalisation buffers, and its example inputs."""
    cls_name, kwargs, make_inputs, methods = MODELS[module]
    try:
        mod = importlib.import_module(f"mimicam.models.{module}")
    except ImportError as e:
        pytest.skip(f"mimicam.models.{module} not importable yet: {e}")
    if not hasattr(mod, cls_name):
        pytest.skip(f"mimicam.models.{module} has no {cls_name} yet")
    model = getattr(mod, cls_name)(**kwargs)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for name, buf in model.named_buffers():
            if buf.is_floating_point():
                buf.copy_(0.5 + torch.rand(buf.shape, generator=g))
    return model, make_inputs(g), methods


@pytest.fixture(scope="module")
def exported(tmp_path_factory, fresh_check_module):
    """Each importable model exported once (parity-checked by export_model), with expected outputs."""
    out = {}
    for module in MODELS:
        try:
            model, inputs, _ = build_model(module)
        except pytest.skip.Exception as e:
            out[module] = str(e)
            continue
        d = tmp_path_factory.mktemp(module)
        path = export_model(model, inputs, d / f"{module}.pt", {"config": {"stage": module}})
        out[module] = (path, fresh_check_module.save_expected(model, path, d))
    return out


@pytest.mark.parametrize("module", list(MODELS))
def test_model_exports_with_parity(module, exported):
    if isinstance(exported[module], str):
        pytest.skip(exported[module])
    path, _ = exported[module]
    spec = read_extra_files(path)["input_spec.json"]
    assert spec["method"] == "script"
    assert spec["inputs"][0]["shape"][0] == B
    for m in MODELS[module][3]:
        assert spec["methods"][m]["checked"], f"{module}.{m} must be exported and parity-checked"


def test_all_models_run_in_one_fresh_process(tmp_path, exported, fresh_check):
    pairs = [v for v in exported.values() if not isinstance(v, str)]
    if not pairs:
        pytest.skip("no model of models/ importable")
    res = fresh_check.run(*pairs[0], tmp_path, *pairs[1:])
    assert res.returncode == 0, res.stderr[-3000:]
    for path, _ in pairs:
        assert f"FRESH-OK {path.stem}" in res.stdout
    assert "NO-MIMICAM" in res.stdout
