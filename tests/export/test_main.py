import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from mimicam.core.checkpoint import save_checkpoint
from mimicam.export.main import ExportInputError, export_checkpoint
from mimicam.export.torchscript import TorchScriptExporter, read_extra_files

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "configs")


def _checkpoint(root, example=True):
    model = torch.nn.Linear(7, 3)
    cfg = {"_target_": "torch.nn.Linear", "in_features": 7, "out_features": 3}
    x = torch.randn(5, 7)
    return model, save_checkpoint(root, 12, model, cfg, recipe="motion_predictor", config={"seed": 0},
                                  metrics={"val_loss": 0.5}, example_inputs=(x,) if example else None)


def test_config_composes_and_builds_the_exporter():
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="export", overrides=["ckpt=/x", "debug=default"])
    exporter = instantiate(cfg.export)
    assert isinstance(exporter, TorchScriptExporter) and exporter.atol == 1e-5
    assert cfg.out is None and cfg.command == "export"


def test_export_checkpoint_default_location(tmp_path):
    model, ckpt = _checkpoint(tmp_path / "ckpts")
    path = export_checkpoint(tmp_path / "ckpts", TorchScriptExporter())  # root: follows `last`
    assert path == ckpt / "export" / "motion_predictor.pt"
    extra = read_extra_files(path)
    assert extra["config.json"]["step"] == 12 and extra["config.json"]["metrics"] == {"val_loss": 0.5}
    assert extra["input_spec.json"]["inputs"][0]["shape"] == [5, 7]
    x = torch.randn(1, 7)
    assert torch.allclose(torch.jit.load(str(path))(x), model(x), atol=1e-6)


def test_missing_example_inputs_is_a_clear_error(tmp_path):
    _, ckpt = _checkpoint(tmp_path / "ckpts", example=False)
    with pytest.raises(ExportInputError, match="example_inputs.safetensors"):
        export_checkpoint(ckpt, TorchScriptExporter())


def test_cli_prints_the_path(tmp_path):
    _, ckpt = _checkpoint(tmp_path / "ckpts")
    out = tmp_path / "exported"
    res = subprocess.run([sys.executable, "-m", "mimicam.export.main", f"ckpt={ckpt}", f"out={out}",
                          f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=180, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == str(out / "motion_predictor.pt")
    assert (out / "motion_predictor.pt").exists()


def test_real_model_checkpoint_exports(tmp_path):
    from mimicam.models.motion_predictor import MotionPredictor

    model = MotionPredictor().eval()  # eval: no context dropout
    with torch.no_grad():
        model.motion_mean.uniform_(-0.5, 0.5)
        model.motion_std.uniform_(0.5, 2.0)
    x = (torch.randn(3, 160), torch.randn(3, 64), torch.randn(3, 128), torch.randn(3, 7), torch.randn(3, 7))
    ckpt = save_checkpoint(tmp_path / "ckpts", 1, model, {"_target_": "mimicam.models.motion_predictor.MotionPredictor"},
                           recipe="motion_predictor", example_inputs=x)
    path = export_checkpoint(ckpt, TorchScriptExporter())
    spec = read_extra_files(path)["input_spec.json"]
    assert [i["name"] for i in spec["inputs"]] == ["style_feature", "fg_embed", "bg_embed", "motion", "motion_prev"]
    loaded = torch.jit.load(str(path))
    one = tuple(t[:1] for t in x)
    assert torch.allclose(loaded(*one), model(*one), atol=1e-6)  # normalisation buffers travel inside
