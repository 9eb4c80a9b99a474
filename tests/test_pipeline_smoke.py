"""End-to-end smoke test through the console commands a user types (the README's):
render → build → train a few steps → checkpoint → resume → evaluate → export → load the export in a
process that imports only torch."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def _run(args, tmp_path, name, timeout=600):
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    argv = [str(BIN / args[0])] + list(args[1:]) + [f"hydra.run.dir={tmp_path / 'runs' / name}"]
    out = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=timeout)
    assert out.returncode == 0, f"{' '.join(argv)}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pipeline")
    synth, built, ck = tmp / "synthetic", tmp / "built", tmp / "ck"
    size = ["size.n_clips=10", "size.clip_seconds=4", "size.width=320", "size.height=240"]
    _run(["mimicam-synth", "debug=default", f"out_dir={synth}", "progress=false"] + size, tmp, "synth")
    out = _run(["mimicam-build", "debug=default", f"paths.synthetic={synth}", f"build_root={built}",
                "dataset.stages.camera.pose_source=gt", "progress=false",
                "dataset.splits.val_fraction=0", "dataset.splits.test_fraction=0.5"] + size, tmp, "build")
    return {"tmp": tmp, "lerobot": built / "lerobot", "ck": ck, "build_stdout": out.stdout}


def test_build_writes_a_lerobot_dataset(pipeline):
    info = json.loads((pipeline["lerobot"] / "meta" / "info.json").read_text())
    assert info["total_episodes"] >= 4, pipeline["build_stdout"][-2000:]
    extra = (pipeline["lerobot"] / "meta" / "episodes_extra.jsonl").read_text().splitlines()
    assert {json.loads(x)["split"] for x in extra} >= {"train", "test"}


def test_a_training_clip_subset_keeps_each_style_and_is_recorded(pipeline):
    from mimicam.models.style_extractor import StyleExtractor
    from mimicam.train.data import style

    spec = StyleExtractor.window_spec
    whole = style(str(pipeline["lerobot"]), "mimicam/synthetic", spec)["clips"]
    some = style(str(pipeline["lerobot"]), "mimicam/synthetic", spec, max_train_clips=2)["clips"]
    assert whole["subset"] is False and whole["train"] > 2
    assert some["train"] == 2 and some["subset"] is True  # (no val split here: it validates on its training clips)
    assert style(str(pipeline["lerobot"]), "mimicam/synthetic", spec, max_train_clips=99)["clips"] == whole


def test_train_resume_export_load(pipeline):
    tmp, ck = pipeline["tmp"], pipeline["ck"] / "style"
    common = ["recipe=style", "debug=default", f"dataset.root={pipeline['lerobot']}", f"ckpt_dir={ck}",
              "train.progress=false", "size.epochs=100"]
    _run(["mimicam-train"] + common + ["size.max_steps=3"], tmp, "train1")
    assert (ck / "last").read_text().strip() == "step_000003"
    # a second run without resume=true must refuse to overwrite the checkpoints
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    refused = subprocess.run([str(BIN / "mimicam-train")] + common + ["size.max_steps=6",
                             f"hydra.run.dir={tmp / 'runs' / 'refused'}"], capture_output=True, text=True, env=env)
    assert refused.returncode == 2 and "resume=true" in refused.stderr
    _run(["mimicam-train"] + common + ["size.max_steps=6", "resume=true"], tmp, "train2")
    assert (ck / "last").read_text().strip() == "step_000006"
    # the checkpoint says what it is: recipe, variant, held-out styles, seed, dataset and its content hash
    from mimicam.core.runs import dataset_hash

    run = json.loads((ck / "step_000006" / "config.json").read_text())["run"]
    assert run.pop("clip_subset") is False and run.pop("train_clips") >= 1  # every training clip
    assert run == {"recipe": "style", "variant": "fg_bg_att", "heldout_styles": [], "seed": 0,
                   "dataset": {"root": str(pipeline["lerobot"].resolve()), "repo_id": "mimicam/synthetic",
                               "hash": dataset_hash(pipeline["lerobot"])}, "style_ckpt": None,
                               "style_checkpoint": None}

    out = _run(["mimicam-export", f"ckpt={ck}"], tmp, "export")
    pt = Path(out.stdout.strip().splitlines()[-1])
    assert pt.suffix == ".pt" and pt.exists()
    code = ("import sys, json, torch\n"
            "files = {'input_spec.json': ''}\n"
            f"m = torch.jit.load({str(pt)!r}, _extra_files=files)\n"
            "spec = json.loads(files['input_spec.json'])\n"
            "assert 'mimicam' not in sys.modules\n"
            "print('LOADED', type(m).__name__, len(spec.get('inputs', spec)))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp)
    assert res.returncode == 0 and "LOADED" in res.stdout, res.stderr[-2000:]


def test_eval_style_on_the_trained_checkpoint(pipeline):
    tmp = pipeline["tmp"]
    _run(["mimicam-eval", "task=style", "debug=default", f"dataset.root={pipeline['lerobot']}",
          f"ckpt={pipeline['ck']}", "tasks.style.variants=[fg_bg_att]", "torch_threads=1"], tmp, "eval")
    run = tmp / "runs" / "eval"
    metrics = json.loads((run / "style" / "metrics.json").read_text())
    assert metrics["n_clips"] >= 1
    (seed0,) = metrics["variants"]["fg_bg_att"]["per_seed"]                  # found by identity, not trained
    assert Path(seed0["checkpoint"]).parent == pipeline["ck"] / "style" and not (run / "checkpoints").exists()
    report = (run / "report.md").read_text()
    assert "Fig. 4.16" in report and (run / "eval_style.rrd").exists()


def test_torchrun_two_cpu_ranks_through_the_cli(pipeline):
    """The README's scale-out command: torchrun -m mimicam.train.main (gloo on CPU)."""
    tmp, ck = pipeline["tmp"], pipeline["ck"] / "style_ddp"
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1")
    argv = [str(BIN / "torchrun"), "--nproc_per_node=2", "--master_port=29541", "-m", "mimicam.train.main",
            "recipe=style", "debug=default", f"dataset.root={pipeline['lerobot']}", f"ckpt_dir={ck}",
            "size.max_steps=3", "size.epochs=100", "train.progress=false", f"hydra.run.dir={tmp / 'runs' / 'ddp'}"]
    out = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert (ck / "last").read_text().strip() == "step_000003"
