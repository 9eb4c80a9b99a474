"""Evaluation episodes, and the runs an evaluation needs: RunSpec layout, commands, identity matching."""

import json
import shutil
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from mimicam.core import checkpoint as ck
from mimicam.core.runs import dataset_hash, make_run
from mimicam.datasets.windows import DatasetError
from mimicam.eval import runs as R
from mimicam.eval.main import CONFIG_DIR
from mimicam.eval.runs import RunSpec, eval_episodes

KEYS = ["action.camera_motion", "style"]


def test_eval_episodes_split_and_all(eval_datasets):
    root, repo = eval_datasets["main"], eval_datasets["repo_id"]
    test, used = eval_episodes(root, repo, KEYS, "test")
    every, used_all = eval_episodes(root, repo, KEYS, "all")
    assert used == "test" and {e.split for e in test} == {"test"}
    assert used_all == "all" and len(every) > len(test) and {e.split for e in every} >= {"train", "val", "test"}


def test_eval_episodes_falls_back_when_the_split_is_empty(eval_datasets):
    eps, used = eval_episodes(eval_datasets["maps"], eval_datasets["repo_id"], KEYS, "val")
    assert used == "train" and eps and all(e.split == "train" for e in eps)
    missing = str(eval_datasets["maps"]) + "_missing"
    with pytest.raises(DatasetError, match=f"no LeRobot dataset at {missing} .missing meta/info.json"):
        eval_episodes(missing, eval_datasets["repo_id"], KEYS, "all")


STYLE0 = RunSpec("style", "fg_bg_att", 0)
SPECS = {
    "style/fg_only/seed_1": RunSpec("style", "fg_only", 1),
    "motion/duan/seed_0": RunSpec("motion", "duan", 0, style=STYLE0),
    "heldout_orbiting/style/fg_bg_att/seed_2": RunSpec("style", "fg_bg_att", 2, (3,)),
    "heldout_orbiting/motion/literal/seed_0": RunSpec("motion", "literal", 0, (3,),
                                                     style=RunSpec("style", "fg_bg_att", 0, (3,))),
    "viewpoint/random/seed_0": RunSpec("viewpoint", "default", 0, source="random", data_root="/data/rnd"),
    "planner/M3_N2/seed_1": RunSpec("planner", "default", 1, mn=(3, 2)),
}


def test_layout_of_the_commands():
    for rel, spec in SPECS.items():
        assert spec.ckpt_dir == rel
    argv = SPECS["heldout_orbiting/motion/literal/seed_0"].argv("ck", "/data/main", "mimicam/x", ["debug=default"])
    assert argv == ["mimicam-train", "experiment=train_heldout_motion", "model=motion_predictor_literal",
                    "recipe.data.exclude_styles=[3]", "seed=0", "dataset.root=/data/main", "dataset.repo_id=mimicam/x",
                    "ckpt_dir=ck/heldout_orbiting/motion/literal/seed_0",
                    "recipe.data.style_ckpt=ck/heldout_orbiting/style/fg_bg_att/seed_0", "debug=default"]
    assert SPECS["viewpoint/random/seed_0"].argv("ck", "/data/main", "r")[1:4] == [
        "recipe=viewpoint", "seed=0", "dataset.root=/data/rnd"]
    assert "recipe.data.style_ckpt=/elsewhere" in SPECS["motion/duan/seed_0"].argv("ck", "/d", "r", style_ckpt="/elsewhere")


def test_every_command_composes_into_the_run_it_names():
    """The overrides are valid `mimicam-train` overrides, and the composed config is that run."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        for spec in SPECS.values():
            cfg = compose(config_name="train", overrides=spec.argv("ck", "/data/main", "mimicam/x")[1:])
            assert (cfg.recipe.name, cfg.model.variant, cfg.seed) == (spec.recipe, spec.variant, spec.seed)
            assert list(cfg.recipe.data.get("exclude_styles", [])) == list(spec.heldout_styles)
            assert cfg.ckpt_dir == f"ck/{spec.ckpt_dir}"
            assert cfg.dataset.root == (spec.data_root or "/data/main")
            if spec.recipe == "motion":
                assert cfg.recipe.data.style_ckpt == f"ck/{spec.style.ckpt_dir}"
            if spec.mn:
                assert (cfg.model.n_input, cfg.model.n_output) == spec.mn


def test_required_runs_deduplicated_extractors_first():
    tasks = {"motion": {"methods": ["proposed"], "seeds": 1},
             "style": {"variants": ["fg_bg_att"], "seeds": 1},
             "heldout": {"styles": ["follow"], "seeds": 1, "methods": ["duan"]},
             "flight": {"policies": ["proposed", "duan", "expert"], "style_ckpt": None, "motion_ckpt": None,
                        "duan_ckpt": "/given/duan"}}
    dirs = [s.ckpt_dir for s in R.required_runs(tasks, ["style", "motion", "heldout", "flight"])]
    assert dirs == ["style/fg_bg_att/seed_0", "motion/proposed/seed_0", "heldout_follow/style/fg_bg_att/seed_0",
                    "heldout_follow/motion/duan/seed_0"]
    assert [s.ckpt_dir for s in R.required_runs({"motion": {"methods": ["duan"], "seeds": 1}})] == [
        "style/fg_bg_att/seed_0", "motion/duan/seed_0"]
    with pytest.raises(R.EvalError, match="unknown style ablations \\['fg_bg_xyz'\\]"):
        R.required_runs({"style": {"variants": ["fg_bg_xyz"], "seeds": 1}})
    with pytest.raises(R.EvalError, match="unknown held-out styles \\['hover'\\]"):
        R.required_runs({"heldout": {"styles": ["hover"], "seeds": 1}})


def _fake_run(root: Path, rel: str, run: dict, model: dict | None = None) -> Path:
    """A checkpoint with a given identity (the index reads config.json only, never the weights)."""
    import torch

    ck.save_checkpoint(root / rel, 1, torch.nn.Linear(1, 1), {"_target_": "torch.nn.Linear", "in_features": 1,
                                                              "out_features": 1, **(model or {})},
                       recipe=run["recipe"], run=run)
    return root / rel


def test_index_matches_on_identity_only(eval_datasets, tmp_path):
    main, rnd, repo = eval_datasets["main"], eval_datasets["random"], eval_datasets["repo_id"]
    root = tmp_path / "ck"
    # a held-out run and an ablation under names that say nothing: found by their run block
    _fake_run(root, "a", make_run("style", "fg_only", 1, main, repo))
    _fake_run(root, "b", make_run("style", "fg_bg_att", 2, main, repo, [3]))
    _fake_run(root, "c", make_run("viewpoint", "default", 0, rnd, repo))
    _fake_run(root, "d", make_run("planner", "default", 1, main, repo), {"n_input": 3, "n_output": 2})
    _fake_run(root, "e", make_run("style", "fg_only", 0, main, repo, [3]))           # held out: not an ablation
    index = R.RunIndex(root, {"root": main, "repo_id": repo})
    assert index.find(SPECS["style/fg_only/seed_1"])["path"] == str(root / "a")
    assert index.find(SPECS["heldout_orbiting/style/fg_bg_att/seed_2"])["path"] == str(root / "b")
    assert index.find(RunSpec("style", "fg_only", 0)) is None
    assert index.find(RunSpec("viewpoint", "default", 0, source="random", data_root=rnd))["path"] == str(root / "c")
    assert index.find(RunSpec("viewpoint", "default", 0, source="professional")) is None   # trained on rnd
    # tested on other clips: the professional runs are the ones trained on train_root
    prof = R.viewpoint_specs([0], train_root=rnd)[0]
    assert prof.source == "professional" and index.find(prof)["path"] == str(root / "c")
    assert index.find(R.viewpoint_specs([0])[0]) is None
    assert index.find(SPECS["planner/M3_N2/seed_1"])["path"] == str(root / "d")
    assert index.find(RunSpec("planner", "default", 1, mn=(3, 3))) is None
    # a moved dataset is the same dataset: matched by its content hash
    moved = tmp_path / "moved"
    shutil.copytree(rnd, moved)
    assert dataset_hash(moved) == dataset_hash(rnd)
    assert index.find(RunSpec("viewpoint", "default", 0, source="random", data_root=str(moved)))["path"] == str(root / "c")
    # the run at the stable place wins over an identical one elsewhere
    _fake_run(root, "style/fg_only/seed_1", make_run("style", "fg_only", 1, main, repo))
    assert R.RunIndex(root, {"root": main}).find(SPECS["style/fg_only/seed_1"])["path"] == str(root / "style/fg_only/seed_1")


def test_a_motion_run_needs_the_extractor_it_names(eval_datasets, tmp_path):
    main, repo = eval_datasets["main"], eval_datasets["repo_id"]
    root = tmp_path / "ck"
    five = _fake_run(root, "style/fg_bg_att/seed_0", make_run("style", "fg_bg_att", 0, main, repo))
    _fake_run(root, "m_ok", make_run("motion", "proposed", 0, main, repo, style_ckpt=five))
    _fake_run(root, "heldout_orbiting/motion/proposed/seed_0", make_run("motion", "proposed", 0, main, repo, [3],
                                                                        style_ckpt=five))   # leaks orbiting
    index = R.RunIndex(root, {"root": main, "repo_id": repo})
    hit, style = index.need_motion(RunSpec("motion", "proposed", 0, style=STYLE0))
    assert hit["path"] == str(root / "m_ok") and style == str(five.resolve())
    held = RunSpec("motion", "proposed", 0, (3,), style=RunSpec("style", "fg_bg_att", 0, (3,)))
    assert index.need_motion(held) is None
    entry = index.missing["heldout_orbiting/motion/proposed/seed_0"]
    assert "was trained without styles [], this run needs [3]" in entry["reason"]
    assert entry["command"].endswith("overwrite=true")                     # it replaces the run at that place
    assert list(index.missing) == ["heldout_orbiting/style/fg_bg_att/seed_0", "heldout_orbiting/motion/proposed/seed_0"]
    err = index.error("heldout")
    assert isinstance(err, R.MissingRunsError) and f"under {root}" in str(err)
    assert entry["command"] in str(err)


def test_find_runs_refuses_a_checkpoint_without_identity(tmp_path):
    import torch

    path = ck.save_checkpoint(tmp_path / "old", 3, torch.nn.Linear(1, 1),
                              {"_target_": "torch.nn.Linear", "in_features": 1, "out_features": 1}, recipe="style")
    assert "run" not in json.loads((path / "config.json").read_text())
    with pytest.raises(ck.CheckpointError, match=f"{path / 'config.json'} has no 'run' block .*retrain"):
        R.find_runs(tmp_path)
