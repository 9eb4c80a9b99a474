"""Every model of models/ exports (scripted, normalisation inside) and runs in a torch-only process.
The models are exported once per session by the `exported_models` fixture (conftest.py)."""

import pytest

from mimicam.export.torchscript import read_extra_files

MODULES = ["viewpoint_lstm", "convlstm_planner", "style_extractor", "motion_predictor"]


@pytest.mark.parametrize("module", MODULES)
def test_model_exports_with_parity(module, exported_models):
    info = exported_models[module]
    spec = read_extra_files(info["path"])["input_spec.json"]
    assert spec["method"] == "script"
    assert spec["inputs"][0]["shape"][0] == info["batch"]
    for m in info["methods"]:
        assert spec["methods"][m]["checked"], f"{module}.{m} must be exported and parity-checked"


def test_all_models_run_in_one_fresh_process(tmp_path, exported_models, fresh_check):
    assert sorted(exported_models) == sorted(MODULES)
    pairs = [(v["path"], v["expected"]) for v in exported_models.values()]
    res = fresh_check.run(*pairs[0], tmp_path, *pairs[1:])
    assert res.returncode == 0, res.stderr[-3000:]
    for path, _ in pairs:
        assert f"FRESH-OK {path.stem}" in res.stdout
    assert "NO-MIMICAM" in res.stdout
