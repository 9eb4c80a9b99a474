"""Learning curves from the history the training state keeps (eval/curves.py), and their report section."""

import json

import torch

from mimicam.core import checkpoint as ck
from mimicam.core.run_log import RunLogger
from mimicam.core.runs import make_run
from mimicam.eval import curves as C
from mimicam.eval.report import write_report

MODEL = {"_target_": "mimicam.models.motion_predictor.ConstantMotionBaseline"}


def _run(root, variant, seed, history):
    run = make_run("motion", variant, seed, None, None)
    state = {"step": 1, "history": history} if history is not None else {"step": 1}
    config = {"train": {"monitor": "val/loss", "monitor_mode": "min"}}
    ck.save_checkpoint(root / variant / f"seed_{seed}", 30, torch.nn.Module(), MODEL, recipe="motion", run=run,
                       config=config, training_state=state)


def test_curves_read_each_runs_history_and_say_where_its_best_fell(tmp_path):
    ckpts = tmp_path / "ckpts"
    hist = [{"step": s, "epoch": i + 1, "train_loss": 1.0 / (i + 1), "val/loss": v}
            for i, (s, v) in enumerate([(10, 0.9), (20, 0.5), (30, 0.7)])]
    _run(ckpts, "proposed", 0, hist)
    _run(ckpts, "duan", 0, None)  # trained before histories were kept
    _run(ckpts / "random", "proposed", 0, hist[:1])  # the same identity elsewhere (as the viewpoint's two sources)
    with RunLogger(tmp_path / "run", name="eval_curves") as log:
        r = C.run(run_dir=tmp_path / "run", log=log, ckpt_root=str(ckpts))
    c = r["recipes"]["motion"]["proposed/seed_0"]
    assert c["steps"] == [10, 20, 30] and c["values"] == [0.9, 0.5, 0.7] and c["train_loss"][0] == 1.0
    assert (c["best"], c["best_step"], c["first"], c["last"], c["last_step"]) == (0.5, 20, 0.9, 0.7, 30)
    assert "no history" in r["recipes"]["motion"]["duan/seed_0"]["note"]
    assert r["recipes"]["motion"]["random/proposed/seed_0"]["steps"] == [10]
    assert (tmp_path / "run" / r["plots"]["motion"]).is_file()
    saved = json.loads((tmp_path / "run" / "curves" / "metrics.json").read_text())
    assert saved["recipes"]["motion"]["proposed/seed_0"]["best_step"] == 20
    report = write_report(tmp_path / "run").read_text()
    assert "## Learning curves" in report and "0.5 at step 20" in report and "no history" in report


def test_runs_on_different_numbers_of_clips_give_the_best_value_against_clips(tmp_path):
    ckpts = tmp_path / "ckpts"
    for clips, seed, best in ((10, 0, 0.8), (20, 0, 0.6), (20, 1, 0.4), (40, 0, 0.3)):
        run = make_run("motion", "proposed", seed, None, None) | {"train_clips": clips, "clip_subset": clips < 40}
        hist = [{"step": 10, "epoch": 1, "train_loss": 1.0, "val/loss": best + 0.1},
                {"step": 20, "epoch": 2, "train_loss": 0.5, "val/loss": best}]
        ck.save_checkpoint(ckpts / f"n{clips}" / f"seed_{seed}", 20, torch.nn.Module(), MODEL, recipe="motion",
                           run=run, config={"train": {"monitor": "val/loss", "monitor_mode": "min"}},
                           training_state={"step": 20, "history": hist})
    _run(ckpts / "other", "duan", 0, [{"step": 5, "train_loss": 1.0, "val/loss": 0.5}])  # no train_clips: no line
    with RunLogger(tmp_path / "run", name="eval_curves") as log:
        r = C.run(run_dir=tmp_path / "run", log=log, ckpt_root=str(ckpts))
    d = r["data"]["motion"]["proposed"]
    assert d["clips"] == [10, 20, 20, 40] and d["best"] == [0.8, 0.6, 0.4, 0.3] and d["steps"] == [20] * 4
    assert list(r["data"]["motion"]) == ["proposed"]
    assert (tmp_path / "run" / r["plots"]["motion vs clips"]).is_file()
    report = write_report(tmp_path / "run").read_text()
    assert "10: 0.8, 20: 0.6, 20: 0.4, 40: 0.3" in report


def test_a_run_on_a_subset_of_clips_is_not_a_default_run(tmp_path):
    from mimicam.eval.runs import plain_runs

    for name, subset in (("all", False), ("few", True)):
        run = make_run("motion", "proposed", 0, None, None) | {"train_clips": 5, "clip_subset": subset}
        ck.save_checkpoint(tmp_path / name, 1, torch.nn.Module(), MODEL, recipe="motion", run=run, config={},
                           training_state={"step": 1})
    assert [r["path"] for r in plain_runs(tmp_path, "motion", "proposed")] == [str(tmp_path / "all")]
    from mimicam.eval.runs import RunIndex, RunSpec

    index = RunIndex(tmp_path, {})
    hits = [r["path"] for r in index.runs if index.matches(RunSpec("motion", "proposed", 0), r)]
    assert hits == [str(tmp_path / "all")]
