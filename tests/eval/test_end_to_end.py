"""`task=all` at debug size on tiny hand-written LeRobot datasets: every stage is trained for a few steps
through mimicam.train.loop.train, every evaluation runs, and the outputs are checked against numbers
computed independently from the datasets."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from mimicam.datasets.windows import load_episodes
from mimicam.eval.main import CONFIG_DIR, run_eval

REPO = Path(__file__).resolve().parents[2]


def _numbers(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield x


@pytest.fixture(scope="session")
def eval_run(eval_datasets, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("eval_run")
    over = ["debug=default", "task=all", f"dataset.root={eval_datasets['main']}",
            f"dataset.repo_id={eval_datasets['repo_id']}",
            f"tasks.viewpoint.random_root={eval_datasets['random']}", "tasks.viewpoint.max_tuples_per_clip=40",
            f"tasks.planner.root={eval_datasets['maps']}", "tasks.planner.mn=[[2,2],[4,3]]",
            "tasks.heldout.styles=[orbiting]", "tasks.style.seeds=2", "torch_threads=1",
            "~tasks.flight"]  # flight has its own tests (test_flight.py)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="eval", overrides=over)
        results = run_eval(cfg, run_dir)
    return run_dir, results


def _load(run_dir, task):
    return json.loads((run_dir / task / "metrics.json").read_text())


def test_every_task_writes_finite_numbers(eval_run):
    run_dir, results = eval_run
    for task in ("style", "motion", "heldout", "viewpoint", "planner"):
        r = _load(run_dir, task)
        nums = list(_numbers({k: v for k, v in r.items() if k != "plots"}))
        assert nums and all(math.isfinite(v) for v in nums), task
        for rel in r["plots"].values():
            assert (run_dir / rel).stat().st_size > 1000, rel


def test_style_confusion_counts_every_test_clip(eval_run):
    r = _load(eval_run[0], "style")
    assert set(r["variants"]) == {"fg_only", "bg_only", "fg_bg", "fg_bg_att"}
    assert r["seeds"] == [0, 1]
    for v in r["variants"].values():
        cm = np.array(v["confusion_sum"])
        assert cm.sum() == r["n_clips"] * len(r["seeds"]) == 20           # 2 test clips x 5 styles x 2 seeds
        assert (cm.sum(1) == 4).all()                                     # every true style twice per seed
        accs = [s["accuracy"] for s in v["per_seed"]]
        assert accs == [np.trace(np.array(s["confusion"])) / 10 for s in v["per_seed"]]
        assert v["mean_std"]["accuracy"]["mean"] == pytest.approx(np.mean(accs))
        assert v["mean_std"]["accuracy"]["std"] == pytest.approx(np.std(accs, ddof=1))
        assert len({s["checkpoint"] for s in v["per_seed"]}) == 2         # one training per seed
        assert v["mixed"]["n_clips"] == 2


def test_constant_motion_error_matches_the_dataset(eval_run, eval_datasets):
    """The constant baseline's ω error equals mean ‖ω_{t+1} - ω_t‖ at the snippet ends, from the raw data."""
    r = _load(eval_run[0], "motion")
    eps = load_episodes(eval_datasets["main"], eval_datasets["repo_id"], keys=["action.camera_motion", "style"])
    errs = []
    for e in eps:
        if e.split != "test" or e.single_style is None:
            continue
        a = e.data["action.camera_motion"]
        for t in range(7, e.length - 1, 4):                               # snippet ends: 8 frames, stride 4
            errs.append(np.linalg.norm(a[t + 1, :3] - a[t, :3]))
    assert r["methods"]["constant"]["mean_std"]["all"]["omega"]["mean"] == pytest.approx(np.mean(errs), rel=1e-5)
    for m in ("proposed", "duan", "literal"):
        assert r["methods"][m]["mean_std"]["all"]["direction"]["mean"] < math.pi


def test_heldout_trainings_never_see_the_held_out_style(eval_run, eval_datasets):
    from mimicam.eval.runs import excluded_styles, find_runs, style_data

    data = style_data(eval_datasets["main"], eval_datasets["repo_id"], exclude_styles=[3])
    assert 3 not in data["train"].tensors["style"].tolist() and 3 not in data["val"].tensors["style"].tolist()
    held = [r for r in find_runs(eval_run[0] / "checkpoints") if excluded_styles(r)]
    assert {r["stage"] for r in held} == {"style", "motion"} and all(excluded_styles(r) == [3] for r in held)


def test_heldout_and_viewpoint_and_planner(eval_run):
    run_dir = eval_run[0]
    h = _load(run_dir, "heldout")["held_out"]["orbiting"]
    assert set(h) == {"proposed", "constant"} and h["proposed"]["mean_std"]["unseen"]["omega"]["mean"] > 0
    v = _load(run_dir, "viewpoint")
    assert set(v["sources"]) == {"professional", "random"} and v["n_tuples"] > 0
    p = _load(run_dir, "planner")
    c = p["choices"]["M4_N3"]
    assert len(c["mean_std"]["flow_epe"]) == 3
    # fixture flow = per-clip constant + N(0, 0.02) per component: copy-last EPE = 0.02·√2·√(π/2) ≈ 0.0354
    assert c["copy_last_mean_over_steps"]["flow_epe"] == pytest.approx(0.02 * math.sqrt(math.pi), rel=0.1)


def test_report_and_recording(eval_run):
    run_dir, results = eval_run
    text = Path(results["report"]).read_text()
    for key in ("Fig. 4.16", "Table 4.8", "Table 4.2", "Held-out styles", "§4.3"):
        assert key in text
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) >= 12 and all((run_dir / l).exists() for l in links)
    rrd = run_dir / "eval_all.rrd"
    out = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_ckpt_finds_the_trained_runs(eval_run, eval_datasets, tmp_path):
    """ckpt=<folder of trained runs>: nothing is retrained and the numbers are the same."""
    run_dir = eval_run[0]
    over = ["debug=default", "task=motion", f"dataset.root={eval_datasets['main']}",
            f"dataset.repo_id={eval_datasets['repo_id']}", f"ckpt={run_dir / 'checkpoints'}", "torch_threads=1"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        run_eval(compose(config_name="eval", overrides=over), tmp_path)
    assert not (tmp_path / "checkpoints").exists()
    again, first = _load(tmp_path, "motion"), _load(run_dir, "motion")
    assert again["checkpoints"] == first["checkpoints"]
    assert again["methods"]["proposed"]["mean_std"] == first["methods"]["proposed"]["mean_std"]


def test_cli_rewrites_the_report(eval_run, tmp_path):
    run_dir = eval_run[0]
    (run_dir / "report.md").unlink()
    out = subprocess.run([sys.executable, "-m", "mimicam.eval.main", "task=report", f"tasks.report.source={run_dir}",
                          f"hydra.run.dir={tmp_path / 'hy'}"], capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (run_dir / "report.md").exists() and "Table 4.8" in (run_dir / "report.md").read_text()
    assert "report:" in out.stdout
