"""Every config composes, every `_target_` resolves and instantiates (lightning-hydra-template style)."""

import inspect
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import get_object, instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf

from mimicam.core.checkpoint import build_model

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
COMMANDS = ["synth", "build", "train", "eval", "export", "demo"]
# nodes whose target reads data from disk when called: checked by signature binding only
# (eval tasks get run_dir, log, dataset, size, ckpt_root at call time: partial binding)
BIND_ONLY = ("recipe.data", "tasks.", "dataset.discover")


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def _cases():
    cases = []
    required = {"export": ["ckpt=some/checkpoint"]}  # mandatory (???) values a user must give
    for cmd in COMMANDS:
        cases.append((cmd, required.get(cmd, [])))
        cases.append((cmd, required.get(cmd, []) + ["debug=default"]))
    for opt in _options("recipe"):
        cases.append(("train", [f"recipe={opt}", "debug=default"]))
    for opt in _options("model"):
        cases.append(("train", [f"model={opt}"]))
    for opt in _options("dataset"):
        cmd = "synth" if opt.startswith("synthetic") else "build" if opt.startswith("build") else "train"
        cases.append((cmd, [f"dataset={opt}"]))
    for opt in _options("demo"):
        cases.append(("demo", [f"demo={opt}"]))
    for opt in _options("experiment"):
        cases.append(("train" if "train" in opt else "eval", [f"experiment={opt}"]))
    return cases


def _compose(cmd: str, overrides: list[str]) -> DictConfig:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=cmd, overrides=overrides)


def _target_nodes(node, path=""):
    if isinstance(node, DictConfig):
        if "_target_" in node:
            yield path, node
            return
        for k in node:
            yield from _target_nodes(node[k], f"{path}.{k}" if path else str(k))
    elif isinstance(node, ListConfig):
        for i, v in enumerate(node):
            yield from _target_nodes(v, f"{path}[{i}]")


def _bind(path: str, node: DictConfig, loop_kwargs: dict | None = None) -> None:
    obj = get_object(node._target_)
    kwargs = {k: v for k, v in OmegaConf.to_container(node, resolve=True).items() if not k.startswith("_")}
    kwargs.update(loop_kwargs or {})
    sig = inspect.signature(obj)
    sig.bind_partial(**kwargs) if path.startswith("tasks.") else sig.bind(**kwargs)


@pytest.mark.parametrize("cmd,overrides", _cases(), ids=lambda x: x if isinstance(x, str) else " ".join(x))
def test_config_composes_and_instantiates(cmd, overrides):
    cfg = _compose(cmd, overrides)
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)  # every interpolation resolves
    assert cfg.command == cmd
    model = None
    # what train/loop.py adds when it calls the recipe's data builder: the model's window_spec
    loop_kwargs = {}
    if "_target_" in cfg.get("model", {}):
        spec = getattr(build_model(OmegaConf.to_container(cfg.model, resolve=True)), "window_spec", None)
        loop_kwargs = {"window_spec": spec} if spec is not None else {}
    for path, node in _target_nodes(cfg):
        if path.startswith(BIND_ONLY):
            _bind(path, node, loop_kwargs if path == "recipe.data" else None)
            continue
        if path.endswith("optimizer"):
            params = list(model.parameters()) if model is not None else []
            params = params or [torch.nn.Parameter(torch.zeros(1))]  # parameter-free baselines
            obj = instantiate(node, params=params)
        elif path.endswith("scheduler"):
            continue  # needs an optimizer; checked in tests/train/test_loop.py
        elif path == "model":
            obj = build_model(OmegaConf.to_container(node, resolve=True))
            assert node.get("variant"), "every model config names its variant"
        else:
            obj = instantiate(node, _convert_="all")
        if path == "model":
            model = obj
            assert isinstance(obj, torch.nn.Module)
        assert obj is not None, path


def test_debug_shrinks_sizes():
    full, small = _compose("train", []), _compose("train", ["debug=default"])
    assert small.size.n_clips < full.size.n_clips and small.size.max_steps is not None


def test_run_dir_is_per_command():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="synth", return_hydra_config=True)
    assert cfg.hydra.run.dir.startswith("outputs/${command}/") or cfg.hydra.run.dir.startswith("outputs/synth/")


@pytest.mark.parametrize("recipe,model_cls,variant", [
    ("viewpoint", "mimicam.models.viewpoint_lstm.ViewpointLSTM", "default"),
    ("planner", "mimicam.models.convlstm_planner.ConvLSTMPlanner", "default"),
    ("style", "mimicam.models.style_extractor.StyleExtractor", "fg_bg_att"),
    ("motion", "mimicam.models.motion_predictor.MotionPredictor", "proposed"),
])
def test_recipe_selects_its_model(recipe, model_cls, variant):
    """Each recipe overrides the model default with its own model; `model=...` still overrides the recipe."""
    cfg = _compose("train", [f"recipe={recipe}"])
    assert (cfg.recipe.name, cfg.model._target_, cfg.model.variant) == (recipe, model_cls, variant)
    if recipe == "motion":
        other = _compose("train", ["recipe=motion", "model=motion_predictor_duan"])
        assert (other.model._target_, other.model.variant, other.model.loss) == (model_cls, "duan", "duan")
