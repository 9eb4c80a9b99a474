"""Every configs/model/*.yaml composes under the train command and instantiates with hydra; the variant
configs inherit their family's base through Hydra `defaults` and compose to known values."""

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from mimicam.core.checkpoint import build_model

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
MODEL_CONFIGS = sorted(p.stem for p in (CONFIGS / "model").glob("*.yaml"))

EXPECTED = {
    "viewpoint_lstm": "ViewpointLSTM", "convlstm_planner": "ConvLSTMPlanner", "style": "StyleExtractor",
    "style_fg_bg_att": "StyleExtractor", "style_fg_bg": "StyleExtractor", "style_fg_only": "StyleExtractor",
    "style_bg_only": "StyleExtractor", "motion_predictor": "MotionPredictor",
    "motion_predictor_duan": "MotionPredictor", "motion_predictor_literal": "MotionPredictor",
    "motion_predictor_dagger": "MotionPredictor", "constant_motion": "ConstantMotionBaseline",
}


def _model_override(name: str) -> str:
    defaults = OmegaConf.to_container(OmegaConf.load(CONFIGS / "train.yaml")).get("defaults", [])
    has_model = any(isinstance(d, dict) and "model" in d for d in defaults)
    return f"model={name}" if has_model else f"+model={name}"


def test_all_expected_configs_exist():
    # equality: a new model config needs its class here (the instantiate test below checks it)
    assert set(EXPECTED) == set(MODEL_CONFIGS)


@pytest.mark.parametrize("name", MODEL_CONFIGS)
def test_compose_and_instantiate(name):
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[_model_override(name), "debug=default"])
    model = build_model(OmegaConf.to_container(cfg.model, resolve=True))
    assert isinstance(model, torch.nn.Module)
    assert type(model).__name__ == EXPECTED[name]
    # kwargs are plain data and rebuild the same architecture (what config.json stores)
    kwargs = OmegaConf.to_container(cfg.model, resolve=True)
    again = build_model(kwargs)
    assert [k for k, _ in again.state_dict().items()] == [k for k, _ in model.state_dict().items()]


def _build(cfg):
    return build_model(OmegaConf.to_container(cfg, resolve=True))


def test_thesis_defaults():
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        style = _build(compose(config_name="train", overrides=[_model_override("style")]).model)
        fg_only = _build(compose(config_name="train", overrides=[_model_override("style_fg_only")]).model)
        mp = _build(compose(config_name="train", overrides=[_model_override("motion_predictor")]).model)
        vp = _build(compose(config_name="train", overrides=[_model_override("viewpoint_lstm")]).model)
    assert style.style_dim == 160 and style.use_attention and fg_only.style_dim == 160 and not fg_only.use_bg
    assert mp.style_weight == 0.7 and mp.loss_kind == "proposed"
    assert vp.hidden_size == 512 and vp.history == 5


# Known answers: what each variant composes to (the values before the variants inherited their base;
# the full before/after comparison of every composed model node was exact).
FAMILY_BASE = {"style": "style", "style_fg_bg_att": "style", "style_fg_bg": "style", "style_fg_only": "style",
               "style_bg_only": "style", "motion_predictor": "motion_predictor",
               "motion_predictor_duan": "motion_predictor", "motion_predictor_literal": "motion_predictor",
               "motion_predictor_dagger": "motion_predictor"}
KNOWN = {
    "style": dict(variant="fg_bg_att", use_fg=True, use_bg=True, use_attention=True, video_hidden=80),
    "style_fg_bg_att": dict(variant="fg_bg_att", use_fg=True, use_bg=True, use_attention=True, video_hidden=80),
    "style_fg_bg": dict(variant="fg_bg", use_fg=True, use_bg=True, use_attention=False, video_hidden=80),
    "style_fg_only": dict(variant="fg_only", use_fg=True, use_bg=False, use_attention=False, video_hidden=160),
    "style_bg_only": dict(variant="bg_only", use_fg=False, use_bg=True, use_attention=False, video_hidden=160),
    "motion_predictor": dict(variant="proposed", loss="proposed", residual=True, motion_history=2,
                             context_dropout=0.5),
    "motion_predictor_duan": dict(variant="duan", loss="duan", residual=True, motion_history=2,
                                  context_dropout=0.5),
    "motion_predictor_literal": dict(variant="literal", loss="proposed", residual=False, motion_history=1,
                                     context_dropout=0.0),
    "motion_predictor_dagger": dict(variant="dagger", loss="proposed", residual=True, motion_history=2,
                                    context_dropout=0.5),
}
#: values every member of a family shares with its base
SHARED = {
    "style": dict(_target_="mimicam.models.style_extractor.StyleExtractor", fg_hidden=64, bg_hidden=128,
                  n_styles=5, lambda_fg=0.01, lambda_bg=0.01, recon_weight=1.0),
    "motion_predictor": dict(_target_="mimicam.models.motion_predictor.MotionPredictor", style_dim=160, fg_dim=64,
                             bg_dim=128, context_sizes=[128, 64], action_hidden=32, style_weight=0.7,
                             style_context="content", dir_weight=1.0),
}


def _composed(name: str) -> dict:
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[_model_override(name)])
    return OmegaConf.to_container(cfg.model, resolve=True)


@pytest.mark.parametrize("name", sorted(KNOWN))
def test_variant_composes_to_known_values(name):
    got = _composed(name)
    base = FAMILY_BASE[name]
    expect = {**SHARED[base], **KNOWN[name]}
    assert {k: got.get(k) for k in expect} == expect
    assert list(got) == list(_composed(base)), "a variant has exactly its base's keys, in the base's order"
    assert "defaults" not in got


def test_variants_inherit_instead_of_copying():
    """A variant file lists its base in `defaults`, names its own `variant` (so a new file cannot pass
    as its base's method), and sets nothing else that equals the base."""
    for name, base in FAMILY_BASE.items():
        raw = OmegaConf.to_container(OmegaConf.load(CONFIGS / "model" / f"{name}.yaml"))
        if name == base:
            assert "defaults" not in raw and "_target_" in raw
            continue
        assert raw.get("defaults") == [base, "_self_"], name
        assert "variant" in raw and "_target_" not in raw, name
        base_raw = OmegaConf.to_container(OmegaConf.load(CONFIGS / "model" / f"{base}.yaml"))
        copied = [k for k, v in raw.items() if k not in ("defaults", "variant") and base_raw.get(k) == v]
        assert not copied, f"{name} repeats its base's {copied}"


def test_variant_names_are_unique_per_model_class():
    seen: dict[tuple[str, str], list[str]] = {}
    for name in MODEL_CONFIGS:
        cfg = _composed(name)
        seen.setdefault((cfg["_target_"], cfg["variant"]), []).append(name)
    dupes = {k: v for k, v in seen.items() if len(v) > 1}
    # style.yaml is the style family's base and default; style_fg_bg_att names the same model by its table name
    assert dupes == {("mimicam.models.style_extractor.StyleExtractor", "fg_bg_att"): ["style", "style_fg_bg_att"]}
