"""The demo's step list (eval/demo.py plan): the DAgger round sits between the exports and the evaluation."""

from __future__ import annotations

from hydra import compose, initialize_config_dir

from mimicam.eval.demo import CONFIG_DIR, plan


def _steps(tmp_path, overrides):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="demo", overrides=overrides)
        return plan(cfg, tmp_path)


def test_dagger_round_after_the_exports_and_before_the_evaluation(tmp_path):
    steps = _steps(tmp_path, ["demo.dagger.per_style=4"])
    names = [n for n, _ in steps]
    i = names.index("rollouts")
    assert names[i:i + 3] == ["rollouts", "train_motion_dagger", "export_motion_dagger"]
    assert names.index("export_motion") < i and names[-1] == "eval"
    argv = dict(steps)
    assert "task=rollouts" in argv["rollouts"] and "tasks.rollouts.per_style=4" in argv["rollouts"]
    roots = [a for a in argv["train_motion_dagger"] if a.startswith("recipe.data.extra_roots=")]
    assert roots == [f"recipe.data.extra_roots=[{'data/demo/rollouts'}]"]
    assert "model=motion_predictor_dagger" in argv["train_motion_dagger"]
    assert any(a.startswith("dagger_ckpt=") and a.endswith("motion/dagger/seed_0") for a in argv["eval"])
    assert "tasks.flight.policies=[proposed,duan,follow,best-view,expert,expert-labels,dagger]" in argv["eval"]


def test_no_dagger_round_by_default(tmp_path):
    steps = _steps(tmp_path, [])
    names = [n for n, _ in steps]
    assert not {"rollouts", "train_motion_dagger", "export_motion_dagger"} & set(names)
    assert not any(a.startswith("dagger_ckpt=") for a in dict(steps)["eval"])
    full = [n for n, _ in _steps(tmp_path, ["demo=full"])]
    assert "rollouts" in full and full.index("train_motion_dagger") < full.index("eval")
