"""The demo's step list (eval/demo.py plan): the DAgger round sits between the exports and the evaluation."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from mimicam.eval.demo import CONFIG_DIR, DemoError, merge_overrides, plan, run_steps, step_dependencies


def _steps(tmp_path, overrides):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="demo", overrides=overrides)
        return plan(cfg, tmp_path)


def test_dagger_round_after_the_exports_and_before_the_evaluation(tmp_path):
    steps = _steps(tmp_path, ["demo.dagger.per_style=4", "demo.dagger.rounds=1", "demo.dagger.horizon=null"])
    names = [n for n, _ in steps]
    i = names.index("rollouts")
    assert names[i:i + 3] == ["rollouts", "train_motion_dagger", "export_motion_dagger"]
    assert names.index("export_motion") < i and names[-1] == "eval"
    argv = dict(steps)
    assert "task=rollouts" in argv["rollouts"] and "tasks.rollouts.per_style=4" in argv["rollouts"]
    assert not any(a.startswith("tasks.rollouts.horizon=") for a in argv["rollouts"])  # the config's
    roots = [a for a in argv["train_motion_dagger"] if a.startswith("recipe.data.extra_roots=")]
    assert roots == [f"recipe.data.extra_roots=[{'data/demo/rollouts'}]"]
    assert "model=motion_predictor_dagger" in argv["train_motion_dagger"]
    assert any(a.startswith("dagger_ckpt=") and a.endswith("motion/dagger/seed_0") for a in argv["eval"])
    flown = [a for a in argv["eval"] if a.startswith("tasks.flight.policies=")]
    assert flown == ["tasks.flight.policies=[proposed,duan,literal,constant,follow,best-view,expert,dagger]"]  # once, dagger last


def test_dagger_rounds_fly_the_previous_rounds_predictor_and_aggregate(tmp_path):
    steps = _steps(tmp_path, ["demo.dagger.per_style=2", "demo.dagger.rounds=2", "demo.dagger.horizon=0"])
    names = [n for n, _ in steps]
    i = names.index("rollouts_0")
    assert names[i:i + 5] == ["rollouts_0", "train_motion_dagger_0", "rollouts_1", "train_motion_dagger",
                              "export_motion_dagger"]
    argv = dict(steps)
    assert "motion_ckpt=checkpoints/demo/motion/proposed/seed_0" in argv["rollouts_0"]
    assert "motion_ckpt=data/demo/dagger_round_0/motion/dagger/seed_0" in argv["rollouts_1"]
    assert "tasks.rollouts.horizon=0" in argv["rollouts_1"]
    seeds = [[a for a in argv[n] if a.startswith("seed=")] for n in ("rollouts_0", "rollouts_1")]
    assert seeds == [["seed=0"], ["seed=1"]]  # new scenes each round
    assert "ckpt_dir=data/demo/dagger_round_0/motion/dagger/seed_0" in argv["train_motion_dagger_0"]
    assert "ckpt_dir=checkpoints/demo/motion/dagger/seed_0" in argv["train_motion_dagger"]
    assert "recipe.data.extra_roots=[data/demo/rollouts_0,data/demo/rollouts_1]" in argv["train_motion_dagger"]
    assert "recipe.data.style_ckpt=checkpoints/demo/style/fg_bg_att/seed_0" in argv["train_motion_dagger_0"]
    deps = step_dependencies(steps)
    assert "train_motion_dagger_0" in deps["rollouts_1"] and "rollouts_0" in deps["train_motion_dagger"]

def test_dagger_trainings_take_their_own_overrides_over_the_motion_runs(tmp_path):
    """demo.dagger.train replaces the keys it sets in demo.train.motion (60 epochs, not 20) for the DAgger
    trainings only; each key is given once."""
    argv = dict(_steps(tmp_path, []))
    for name in ("train_motion_dagger_0", "train_motion_dagger"):
        assert [a for a in argv[name] if a.startswith("train.epochs=")] == ["train.epochs=60"]
    assert [a for a in argv["train_motion"] if a.startswith("train.epochs=")] == ["train.epochs=20"]
    argv = dict(_steps(tmp_path, ["demo.dagger.train=[]"]))
    assert [a for a in argv["train_motion_dagger"] if a.startswith("train.epochs=")] == ["train.epochs=20"]


def test_the_style_world_renders_its_own_number_of_clips(tmp_path):
    """demo.style_clips: the style world's synth and build take that many clips, the default world's size.n_clips;
    null (the default): both size.n_clips."""
    n = lambda argv: [a for a in argv if a.startswith("size.n_clips=")]  # noqa: E731
    argv = dict(_steps(tmp_path, ["size.n_clips=200", "demo.style_clips=50"]))
    assert n(argv["synth"]) == n(argv["build"]) == ["size.n_clips=200"]
    assert n(argv["synth_style"]) == n(argv["build_style"]) == ["size.n_clips=50"]
    argv = dict(_steps(tmp_path, ["size.n_clips=30"]))
    assert n(argv["synth_style"]) == n(argv["synth"]) == ["size.n_clips=30"]



def test_full_demo_style_runs_train_on_both_worlds_at_one_budget(tmp_path):
    """demo=full: every style run (main, ablations, held-out styles, curves) reads the default world's build as an
    extra root at the same epochs, so it waits for that build; the other recipes do not get the extra root, and the
    default demo's style runs have none."""
    steps = _steps(tmp_path, ["demo=full"])
    argv, deps = dict(steps), step_dependencies(steps)
    style = [n for n in argv if n.startswith(("train_style", "train_curve_style"))
             or n.startswith("train_heldout") and "_style_" in n]
    assert "train_style" in style and "train_style_fg_only_seed_2" in style and "train_curve_style_n12" in style
    assert any(n.startswith("train_heldout") for n in style)
    for n in style:
        assert "recipe.data.extra_roots=[data/demo_full/built/lerobot]" in argv[n], n
        assert [a for a in argv[n] if a.startswith("train.epochs=")] == ["train.epochs=20"], n
        assert {"build", "build_style"} <= deps[n], n
    assert not any(a.startswith("recipe.data.extra_roots=") for a in argv["train_viewpoint"] + argv["train_motion"])
    default = dict(_steps(tmp_path, []))
    assert not any(a.startswith("recipe.data.extra_roots=") for a in default["train_style"])


def test_merge_overrides_known_answers():
    assert merge_overrides(["train.epochs=20", "a=1"], ["train.epochs=60"]) == ["a=1", "train.epochs=60"]
    assert merge_overrides(["+b=1", "a=1"], ["b=2"]) == ["a=1", "b=2"]
    assert merge_overrides(["a=1"], []) == ["a=1"]


def test_dagger_rounds_by_default_and_none_when_off(tmp_path):
    names = [n for n, _ in _steps(tmp_path, [])]
    assert ["rollouts_0", "train_motion_dagger_0", "rollouts_1", "train_motion_dagger"] == [
        n for n in names if n.startswith(("rollouts", "train_motion_dagger"))]
    steps = _steps(tmp_path, ["demo.dagger.per_style=0"])
    names = [n for n, _ in steps]
    assert not any(n.startswith(("rollouts", "train_motion_dagger", "export_motion_dagger")) for n in names)
    assert not any(a.startswith("dagger_ckpt=") for a in dict(steps)["eval"])
    full = [n for n, _ in _steps(tmp_path, ["demo=full"])]
    assert "rollouts_1" in full and full.index("train_motion_dagger") < full.index("eval")


def test_the_clip_curve_trains_the_extractor_and_predictor_on_subsets_before_the_evaluation(tmp_path):
    assert not any(n.startswith("train_curve_") for n, _ in _steps(tmp_path, []))  # off in the default demo
    steps = _steps(tmp_path, ["demo.clip_curve=[5,10]"])
    names, argv = [n for n, _ in steps], dict(steps)
    for n in (5, 10):
        for recipe in ("style", "motion"):
            a = argv[f"train_curve_{recipe}_n{n}"]
            assert f"recipe.data.max_train_clips={n}" in a and f"recipe={recipe}" in a
            assert any(x.startswith("ckpt_dir=") and f"curves/n{n}/{recipe}/" in x for x in a)
        assert "recipe.data.style_ckpt=checkpoints/demo/style/fg_bg_att/seed_0" in argv[f"train_curve_motion_n{n}"]
    deps = step_dependencies(steps)
    assert "train_style" in deps["train_curve_motion_n5"] and "train_curve_style_n5" in deps["eval"]
    assert names.index("train_curve_motion_n10") < names.index("eval")
    assert not any(n.startswith("train_curve_") for n in deps["rollouts_0"])


def test_step_dependencies_follow_the_paths(tmp_path):
    steps = _steps(tmp_path, [])
    deps = step_dependencies(steps)
    assert deps["build"] == {"synth"} and deps["build_random"] == {"synth_random"}
    # every style run trains on the style world's clips (demo.style_dataset), every other run on the demo's own
    argv = dict(steps)
    assert "dataset=synthetic_real" in argv["synth_style"] and deps["build_style"] == {"synth_style"}
    assert not any(a.startswith("dataset=") for a in argv["synth"] + argv["synth_sfm"])
    style_root = "dataset.root=" + str(Path("data/demo/built_style/lerobot"))
    for name, a in steps:
        if name.startswith("train_"):
            is_style = "recipe=style" in a or "experiment=train_heldout_style" in a
            assert (style_root in a) == is_style, name
            assert is_style or "build_style" not in deps[name], name
    assert deps["train_style"] == {"build_style"}
    assert deps["train_motion"] == {"build", "train_style"}
    assert deps["export_motion"] == {"train_motion"}
    held = [n for n, _ in steps if n.startswith("train_heldout_orbiting_motion")]
    assert held and "train_heldout_orbiting_style_fg_bg_att_seed_0" in deps[held[0]]
    assert "train_style" not in deps["train_viewpoint"]
    assert {"build_random", "train_planner"} <= deps["eval"]  # (and eval runs alone, after every step)


def _py(code):
    return [sys.executable, "-c", code]


def test_run_steps_in_parallel_keeps_the_order_that_matters(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    # a writes a file that b reads (b names a path under a's ckpt_dir); c is independent and slow
    a = ("train_a", _py(f"import time, pathlib; time.sleep(0.5); pathlib.Path('{out}/a/x').parent.mkdir(); "
                        f"pathlib.Path('{out}/a/x').write_text('1')") + [f"ckpt_dir={out}/a"])
    b = ("train_b", _py(f"import pathlib; assert pathlib.Path('{out}/a/x').read_text() == '1'")
         + [f"ckpt_dir={out}/b", f"recipe.data.style_ckpt={out}/a"])
    c = ("train_c", _py("import time; time.sleep(1.0)") + [f"ckpt_dir={out}/c"])
    ev = ("eval", _py(f"import pathlib; assert pathlib.Path('{out}/a/x').exists()") + [f"ckpt={out}"])
    t0 = time.time()
    times = run_steps([a, b, c, ev], tmp_path / "logs", {}, jobs=2)  # c need not wait behind b
    assert set(times) == {"train_a", "train_b", "train_c", "eval"}
    assert time.time() - t0 < sum(times.values()) - 0.3  # a and c overlapped
    with pytest.raises(DemoError, match="train_bad"):
        run_steps([("train_bad", _py("raise SystemExit(3)")), c], tmp_path / "logs", {}, jobs=2)


def test_an_evaluation_set_is_rendered_apart_and_every_test_task_reads_all_of_it(tmp_path):
    """demo.eval_set (demo=full): a held-out set of another seed is rendered and built; the evaluation tests
    on all its clips, while every run still trains on the demo's own clips (the viewpoint's by train_root)."""
    assert not any(n.endswith("_eval") for n, _ in _steps(tmp_path, []))  # off in the default demo
    steps = _steps(tmp_path, ["demo=full"])
    argv, deps = dict(steps), step_dependencies(steps)
    assert "size.n_clips=125" in argv["synth_eval"] and "seed=100" in argv["synth_eval"]
    assert "dataset.mixed_fraction=0.2" in argv["synth_eval"] and deps["build_eval"] == {"synth_eval"}
    built = str(Path("data/demo_full/built_eval/lerobot"))
    ev = argv["eval"]
    assert f"dataset.root={built}" in ev and "build_eval" in deps["eval"]
    assert [a for a in ev if a.startswith("dataset.root=")] == [f"dataset.root={built}"]  # once
    assert {f"tasks.{t}.split=all" for t in ("style", "motion", "heldout", "viewpoint", "planner")} <= set(ev)
    assert f"tasks.viewpoint.train_root={Path('data/demo_full/built/lerobot')}" in ev
    assert "size.eval_seeds=3" in ev
    for name, a in steps:
        if name.startswith("train_"):
            assert not any(x.startswith("dataset.root=") and "built_eval" in x for x in a), name
    # 3 seeds of every evaluated run, e.g. the random-camera viewpoint runs
    assert {f"train_viewpoint_random_seed_{s}" for s in range(3)} <= set(argv)


def test_the_headline_names_where_the_subject_motions_came_from(tmp_path):
    import json

    from mimicam.eval.demo import headline
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "manifest.json").write_text(json.dumps({"subject_motions": {
        "bvh_dir": "/m", "bvh_files": ["w.bvh"], "bvh_clips": 3, "procedural_clips": 7}}))
    (b / "manifest.json").write_text(json.dumps({"subject_motions": {
        "bvh_dir": "/none", "bvh_files": [], "bvh_clips": 0, "procedural_clips": 5}}))
    out = headline(tmp_path / "report", None, {"training": a, "evaluation set": b, "absent": tmp_path / "c"})
    assert out["subject motions of the rendered clips"] == {
        "training": "3 of 10 clips from the BVH files w.bvh (/m), 7 procedural",
        "evaluation set": "procedural only (5 clips): no BVH files in /none"}
    (tmp_path / "report" / "flight").mkdir(parents=True)
    (tmp_path / "report" / "flight" / "metrics.json").write_text(json.dumps({"summary": {}, "config": {"subject_motions": {
        "bvh_files": ["w.bvh", "h.bvh"], "bvh_fraction": 0.4, "bvh_scenes": 21, "procedural_scenes": 35}}}))
    assert headline(tmp_path / "report")["subject motions of the flight scenes"] == (
        "21 of 56 demo and flight scenes from the BVH files w.bvh, h.bvh, 35 procedural")


def test_real_clips_are_built_beside_the_trainings_and_named_in_the_evaluation(tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "styles.csv").write_text("clip,style\na,follow\n")
    steps = _steps(tmp_path, [f"demo.real.source={clips}"])
    names = [n for n, _ in steps]
    argv = dict(steps)
    assert "dataset=build_folder" in argv["build_real"] and f"source={clips}" in argv["build_real"]
    assert "build_root=data/demo/built_real" in argv["build_real"] and "workers=1" in argv["build_real"]
    assert "dataset.stages.camera.num_threads=1" in argv["build_real"]  # one core beside the trainings
    assert "dataset.stages.camera.max_image_size=640" in argv["build_real"]
    # side by side with the trainings: in their block, after the DAgger chain's first step
    assert names.index("rollouts_0") < names.index("build_real") < names.index("eval")
    assert all(n.startswith(("train_", "export_", "rollouts", "build_real")) for n in
               names[names.index("rollouts_0"):names.index("eval")])
    assert f"labels={clips / 'styles.csv'}" in argv["eval"]
    assert "tasks.real.root=data/demo/built_real/lerobot" in argv["eval"]
    assert "tasks.real.repo_id=mimicam/real" in argv["eval"]
    assert "build_real" in step_dependencies(steps)["eval"]
    labels = tmp_path / "mine.csv"
    labels.write_text("clip,style\n")
    argv = dict(_steps(tmp_path, [f"demo.real.source={clips}", f"demo.real.labels={labels}"]))
    assert f"labels={labels}" in argv["eval"]


def test_no_real_clips_no_step_and_a_named_folder_must_hold_them(tmp_path, monkeypatch):
    import mimicam.eval.demo as demo

    steps = _steps(tmp_path, ["demo.real.source=null"])
    assert "build_real" not in dict(steps)
    assert not any(a.startswith(("labels=", "tasks.real.")) for a in dict(steps)["eval"])
    monkeypatch.setattr(demo, "SHARED_REAL", tmp_path / "absent")  # auto, and no clips beside the clone
    assert "build_real" not in dict(_steps(tmp_path, []))
    with pytest.raises(DemoError, match="no folder"):
        _steps(tmp_path, [f"demo.real.source={tmp_path / 'nope'}"])
    (tmp_path / "clips").mkdir()
    with pytest.raises(DemoError, match="styles.csv"):
        _steps(tmp_path, [f"demo.real.source={tmp_path / 'clips'}"])


def test_the_headline_counts_the_real_clips_beside_the_constant_guess(tmp_path):
    import json

    from mimicam.eval.demo import headline
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "metrics.json").write_text(json.dumps({
        "single": {"n": 7, "n_correct": 6, "n_uncertain": 1},
        "against_guess": {"diff": 1 / 7, "ci": [-0.143, 0.429], "n_clips": 7, "verdict": "not separable"},
        "constant_guess": {"style": "follow", "n_correct": 5},
        "other": {"n": 1, "n_right": 0}, "mixed": {"n": 1, "n_found_all": 1},
        "build": {"n_clips": 10, "n_built": 9, "n_rejected": 1, "n_errors": 0}}))
    assert headline(tmp_path)["real clips (style extractor against human labels)"] == {
        "single-style clips named right": "6 of 7 (1 uncertain)", "best constant guess": "follow: 5 of 7",
        "accuracy, extractor - constant guess":
            "+0.143 [-0.143, +0.429] (95 % bootstrap over the 7 single-style clips), not separable",
        "clips of no style called other or uncertain": "0 of 1", "mixed clips with every style found": "1 of 1",
        "clips built": "9 of 10 (1 rejected, 0 errors)"}
