"""Every model of models/ exports (scripted, normalisation inside) and runs in a torch-only process."""

import importlib

import pytest
import torch

from mimicam.export.torchscript import export_model, read_extra_files

B = 2
# (module, class, forward inputs per docs/interface.md §4, exported methods the onboard runtime uses)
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


def _build(module: str):
    cls_name, kwargs, make_inputs, methods = MODELS[module]
    try:
        mod = importlib.import_module(f"mimicam.models.{module}")
    except ImportError as e:
        pytest.skip(f"mimicam.models.{module} not importable yet: {e}")
    if not hasattr(mod, cls_name):
        pytest.skip(f"mimicam.models.{module} has no {cls_name} yet")
    model = getattr(mod, cls_name)(**kwargs)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():  # non-trivial normalisation buffers, so the check covers them
        for name, buf in model.named_buffers():
            if buf.is_floating_point():
                buf.copy_(0.5 + torch.rand(buf.shape, generator=g))
    return model, make_inputs(g), methods


@pytest.mark.parametrize("module", list(MODELS))
def test_model_exports_and_runs_in_fresh_process(module, tmp_path, fresh_check):
    model, inputs, methods = _build(module)
    path = export_model(model, inputs, tmp_path / f"{module}.pt", {"config": {"stage": module}})
    spec = read_extra_files(path)["input_spec.json"]
    assert spec["method"] == "script"
    for m in methods:
        assert spec["methods"][m]["checked"], f"{module}.{m} must be exported and checked"
    expected = fresh_check.save_expected(model, path, tmp_path)
    res = fresh_check.run(path, expected, tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"FRESH-OK {module}" in res.stdout
