"""Every configs/model/*.yaml composes under the train command and instantiates with hydra."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
MODEL_CONFIGS = sorted(p.stem for p in (CONFIGS / "model").glob("*.yaml"))

EXPECTED = {
    "viewpoint_lstm": "ViewpointLSTM", "convlstm_planner": "ConvLSTMPlanner", "style": "StyleExtractor",
    "style_fg_bg_att": "StyleExtractor", "style_fg_bg": "StyleExtractor", "style_fg_only": "StyleExtractor",
    "style_bg_only": "StyleExtractor", "motion_predictor": "MotionPredictor",
    "motion_predictor_duan": "MotionPredictor", "motion_predictor_literal": "MotionPredictor",
    "constant_motion": "ConstantMotionBaseline",
}


def _model_override(name: str) -> str:
    defaults = OmegaConf.to_container(OmegaConf.load(CONFIGS / "train.yaml")).get("defaults", [])
    has_model = any(isinstance(d, dict) and "model" in d for d in defaults)
    return f"model={name}" if has_model else f"+model={name}"


def test_all_expected_configs_exist():
    assert set(EXPECTED) <= set(MODEL_CONFIGS)


@pytest.mark.parametrize("name", MODEL_CONFIGS)
def test_compose_and_instantiate(name):
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[_model_override(name), "debug=default"])
    model = instantiate(cfg.model, _convert_="all")
    assert isinstance(model, torch.nn.Module)
    assert type(model).__name__ == EXPECTED.get(name, type(model).__name__)
    # kwargs are plain data and rebuild the same architecture (what config.json stores)
    kwargs = OmegaConf.to_container(cfg.model, resolve=True)
    again = instantiate(kwargs, _convert_="all")
    assert [k for k, _ in again.state_dict().items()] == [k for k, _ in model.state_dict().items()]


def test_thesis_defaults():
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        style = instantiate(compose(config_name="train", overrides=[_model_override("style")]).model)
        fg_only = instantiate(compose(config_name="train", overrides=[_model_override("style_fg_only")]).model)
        mp = instantiate(compose(config_name="train", overrides=[_model_override("motion_predictor")]).model)
        vp = instantiate(compose(config_name="train", overrides=[_model_override("viewpoint_lstm")]).model)
    assert style.style_dim == 160 and style.use_attention and fg_only.style_dim == 160 and not fg_only.use_bg
    assert mp.style_weight == 0.7 and mp.loss_kind == "proposed"
    assert vp.hidden_size == 512 and vp.history == 5
