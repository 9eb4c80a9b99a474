"""`task=all` at debug size on tiny hand-written LeRobot datasets. Every run the evaluation needs is
trained first, by `mimicam.train.loop.train`, from exactly the `mimicam-train` command the evaluation
prints for it; then every evaluation runs on that checkpoint root (training nothing) and the outputs are
checked against numbers computed independently from the datasets and the checkpoints."""

import json
import math
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from mimicam.core.checkpoint import CheckpointError, load_model
from mimicam.core.runs import dataset_hash
from mimicam.datasets.windows import load_episodes
from mimicam.eval import runs as R
from mimicam.eval.main import CONFIG_DIR, ORDER, run_eval
from mimicam.eval.motion import KEYS as MOTION_KEYS
from mimicam.eval.motion import eval_pairs
from mimicam.eval.runs import eval_episodes

REPO = Path(__file__).resolve().parents[2]
EVAL_OVER = ["debug=default", "tasks.viewpoint.max_tuples_per_clip=40", "tasks.planner.mn=[[2,2],[4,3]]",
             "tasks.heldout.styles=[orbiting]", "tasks.style.seeds=2", "torch_threads=1",
             "~tasks.flight"]  # flight has its own tests (test_flight.py)


def _numbers(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield x


def _eval_cfg(ds, extra):
    over = EVAL_OVER + [f"dataset.root={ds['main']}", f"dataset.repo_id={ds['repo_id']}",
                        f"tasks.viewpoint.random_root={ds['random']}", f"tasks.planner.root={ds['maps']}"] + extra
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="eval", overrides=over)


def _eval(ds, run_dir, extra):
    return run_eval(_eval_cfg(ds, extra), run_dir)


def _required(ds):
    from omegaconf import OmegaConf

    cfg = _eval_cfg(ds, [])
    tasks = {k: dict(v) for k, v in OmegaConf.to_container(cfg.tasks, resolve=True).items()}
    return R.required_runs(tasks, [t for t in ORDER if t in tasks]), OmegaConf.to_container(cfg.dataset, resolve=True)


def _train_from_command(command: str, logs: Path) -> None:
    """What a user does with a printed command, in-process and at debug size."""
    from mimicam.train.loop import train

    argv = shlex.split(command)
    assert argv[0] == "mimicam-train"
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="train", overrides=argv[1:] + ["debug=default", "train.progress=false"])
    train(cfg, logs)


@pytest.fixture(scope="session")
def trained_root(eval_datasets, tmp_path_factory):
    """A checkpoint root holding every run the evaluation below needs, made from its commands."""
    root = tmp_path_factory.mktemp("ckpts")
    specs, dataset = _required(eval_datasets)
    for i, spec in enumerate(specs):
        index = R.RunIndex(root, dataset)
        assert index.find(spec) is None
        index.record_missing(spec)
        _train_from_command(index.missing[spec.ckpt_dir]["command"], root.parent / f"logs_{root.name}" / str(i))
        assert R.RunIndex(root, dataset).find(spec)["path"] == str(root / spec.ckpt_dir)
    return root


@pytest.fixture(scope="session")
def eval_run(eval_datasets, trained_root, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("eval_run")
    results = _eval(eval_datasets, run_dir, ["task=all", f"ckpt={trained_root}"])
    return run_dir, results


def _load(run_dir, task):
    return json.loads((run_dir / task / "metrics.json").read_text())


def _last_files(*roots):
    return sorted(str(p) for r in roots for p in Path(r).rglob("last"))


def test_the_required_runs_and_their_layout(eval_datasets, trained_root):
    specs, _ = _required(eval_datasets)
    dirs = [s.ckpt_dir for s in specs]
    assert dirs == ["style/fg_only/seed_0", "style/fg_only/seed_1", "style/bg_only/seed_0", "style/bg_only/seed_1",
                    "style/fg_bg/seed_0", "style/fg_bg/seed_1", "style/fg_bg_att/seed_0", "style/fg_bg_att/seed_1",
                    "motion/proposed/seed_0", "motion/duan/seed_0", "motion/literal/seed_0",
                    "heldout_orbiting/style/fg_bg_att/seed_0", "heldout_orbiting/motion/proposed/seed_0",
                    "viewpoint/professional/seed_0", "viewpoint/random/seed_0",
                    "planner/M2_N2/seed_0", "planner/M4_N3/seed_0"]
    for spec in specs:  # what each trained run says it is
        run = json.loads(next((trained_root / spec.ckpt_dir).glob("step_*/config.json")).read_text())["run"]
        assert {k: run[k] for k in ("recipe", "variant", "seed", "heldout_styles")} == spec.identity()
        root = eval_datasets["random"] if spec.source == "random" else (
            eval_datasets["maps"] if spec.recipe == "planner" else eval_datasets["main"])
        assert run["dataset"]["root"] == str(Path(root).resolve())
        assert run["dataset"]["hash"] == dataset_hash(root)
        if spec.recipe == "motion":
            assert run["style_ckpt"] == str((trained_root / spec.style.ckpt_dir).resolve())
        else:
            assert run["style_ckpt"] is None


def test_every_task_writes_finite_numbers(eval_run):
    run_dir, results = eval_run
    assert results["missing_runs"] == [] and not (run_dir / "missing_runs.md").exists()
    for task in ("style", "motion", "heldout", "viewpoint", "planner"):
        r = _load(run_dir, task)
        nums = list(_numbers({k: v for k, v in r.items() if k != "plots"}))
        assert nums and all(math.isfinite(v) for v in nums), task
        for rel in r["plots"].values():
            assert (run_dir / rel).stat().st_size > 1000, rel
    assert not (run_dir / "checkpoints").exists()                        # nothing trained by the evaluation


def test_style_confusion_counts_every_test_clip(eval_run, trained_root):
    r = _load(eval_run[0], "style")
    assert set(r["variants"]) == {"fg_only", "bg_only", "fg_bg", "fg_bg_att"}
    assert r["seeds"] == [0, 1]
    for name, v in r["variants"].items():
        cm = np.array(v["confusion_sum"])
        assert cm.sum() == r["n_clips"] * len(r["seeds"]) == 20           # 2 test clips x 5 styles x 2 seeds
        assert (cm.sum(1) == 4).all()                                     # every true style twice per seed
        accs = [s["accuracy"] for s in v["per_seed"]]
        assert accs == [np.trace(np.array(s["confusion"])) / 10 for s in v["per_seed"]]
        assert v["mean_std"]["accuracy"]["mean"] == pytest.approx(np.mean(accs))
        assert v["mean_std"]["accuracy"]["std"] == pytest.approx(np.std(accs, ddof=1))
        assert [Path(s["checkpoint"]).parent for s in v["per_seed"]] == [trained_root / "style" / name / f"seed_{k}"
                                                                          for k in (0, 1)]
        assert [s["run"]["variant"] for s in v["per_seed"]] == [name, name]
        assert v["mixed"]["n_clips"] == 2


def _snippet_end_motions(eval_datasets):
    """(a_t, a_{t+1}) at every snippet end (8 frames, stride 4) of the single-style test clips."""
    eps = load_episodes(eval_datasets["main"], eval_datasets["repo_id"], keys=["action.camera_motion", "style"])
    now, nxt = [], []
    for e in eps:
        if e.split != "test" or e.single_style is None:
            continue
        a = e.data["action.camera_motion"].astype(np.float64)
        for t in range(7, e.length - 1, 4):
            now.append(a[t])
            nxt.append(a[t + 1])
    return np.array(now), np.array(nxt)


def _angle(a, b):
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.arccos(np.clip((a * b).sum(1), -1, 1))


def test_constant_motion_errors_match_the_dataset(eval_run, eval_datasets):
    """Constant motion's ω, direction and scale errors are mean ‖ω_{t+1} - ω_t‖, the mean angle between
    consecutive label directions and mean |s_{t+1} - s_t| over the evaluated pairs, and every pair is an
    (a_t, a_{t+1}) of a snippet end of the raw data. A content snippet whose DTW match is the demo's last
    snippet has no demo a_{t+1} and is left out, so which snippet ends are evaluated depends on the extractor:
    the pairs are made again with the eval's own extractor and seed."""
    r = _load(eval_run[0], "motion")
    now_raw, nxt_raw = _snippet_end_motions(eval_datasets)
    raw = np.concatenate([now_raw, nxt_raw], axis=1)
    eps, _ = eval_episodes(eval_datasets["main"], eval_datasets["repo_id"], MOTION_KEYS, "test")
    per_seed = []
    for used in r["checkpoints"]["proposed"]:
        data = eval_pairs(used["style"], eps, 3, used["seed"])
        now, nxt = data.tensors["motion"].double().numpy(), data.tensors["motion_next"].double().numpy()
        pairs = np.concatenate([now, nxt], axis=1)
        assert 0.7 * len(raw) <= len(pairs) <= 3 * len(raw)  # up to 3 demos a snippet; few left out
        assert (np.abs(pairs[:, None, :] - raw[None]).max(-1).min(1) < 1e-6).all()  # raw snippet-end pairs
        per_seed.append([np.linalg.norm(nxt[:, :3] - now[:, :3], axis=1).mean(), _angle(now[:, 3:6], nxt[:, 3:6]).mean(),
                         np.abs(nxt[:, 6] - now[:, 6]).mean()])
    omega, direction, scale = np.mean(per_seed, axis=0)
    const = r["methods"]["constant"]["mean_std"]["all"]
    assert const["omega"]["mean"] == pytest.approx(omega, rel=1e-5)
    assert const["direction"]["mean"] == pytest.approx(direction, rel=1e-5)
    assert const["scale"]["mean"] == pytest.approx(scale, rel=1e-5)


def test_learned_motion_errors_match_their_checkpoints(eval_run, eval_datasets, trained_root):
    """Each method's direction error equals the angle, computed here, between the predictions of the
    checkpoint it names (tested on pairs embedded by the extractor its run was trained on) and the labels."""
    import torch

    from mimicam.eval.motion import KEYS, eval_pairs

    r = _load(eval_run[0], "motion")
    assert set(r["methods"]) == {"proposed", "duan", "literal", "constant"}
    eps = [e for e in load_episodes(eval_datasets["main"], eval_datasets["repo_id"], keys=KEYS) if e.split == "test"]
    for m in ("proposed", "duan", "literal"):
        (used,) = r["checkpoints"][m]
        assert Path(used["motion"]).parent == trained_root / "motion" / m / "seed_0"
        assert Path(used["style"]).parent == trained_root / "style" / "fg_bg_att" / "seed_0"
        assert used["run"]["variant"] == m
        pairs = eval_pairs(used["style"], eps, 3, 0)
        with torch.no_grad():
            pred = load_model(used["motion"]).eval().predict(pairs.batch(torch.arange(len(pairs))))["motion_next"]
        true = pairs.tensors["motion_next"].numpy().astype(np.float64)
        want = _angle(pred.numpy().astype(np.float64)[:, 3:6], true[:, 3:6]).mean()
        assert r["methods"][m]["mean_std"]["all"]["direction"]["mean"] == pytest.approx(want, rel=1e-4, abs=1e-6)


def test_heldout_runs_never_see_the_held_out_style(eval_run, eval_datasets, trained_root):
    from hydra.utils import instantiate

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):   # the experiment's own data builder
        cfg = compose(config_name="train", overrides=[
            "experiment=train_heldout_style", "recipe.data.exclude_styles=[3]",
            f"dataset.root={eval_datasets['main']}", f"dataset.repo_id={eval_datasets['repo_id']}"])
    from omegaconf import OmegaConf

    from mimicam.core.checkpoint import build_model

    spec = build_model(OmegaConf.to_container(cfg.model, resolve=True)).window_spec   # as the loop hands it over
    data = instantiate(cfg.recipe.data, window_spec=spec, _convert_="all")
    assert 3 not in data["train"].tensors["style"].tolist() and 3 not in data["val"].tensors["style"].tolist()
    assert {0, 1, 2, 4} == set(data["train"].tensors["style"].tolist())
    held = [r for r in R.find_runs(trained_root) if r["run"]["heldout_styles"]]
    assert {r["recipe"] for r in held} == {"style", "motion"} and all(r["run"]["heldout_styles"] == [3] for r in held)
    h = _load(eval_run[0], "heldout")
    assert Path(h["checkpoints"]["orbiting"]["proposed"][0]["style"]).parent == \
        trained_root / "heldout_orbiting" / "style" / "fg_bg_att" / "seed_0"


def test_heldout_and_viewpoint_and_planner(eval_run, trained_root):
    run_dir = eval_run[0]
    h = _load(run_dir, "heldout")["held_out"]["orbiting"]
    assert set(h) == {"proposed", "constant"} and h["proposed"]["mean_std"]["unseen"]["omega"]["mean"] > 0
    v = _load(run_dir, "viewpoint")
    assert set(v["sources"]) == {"professional", "random"} and v["n_tuples"] > 0
    assert (v["k"], v["min_window"]) == (5, 20)                          # from the checkpoints' model configs
    for src, s in v["sources"].items():
        assert Path(s["per_seed"][0]["checkpoint"]).parent == trained_root / "viewpoint" / src / "seed_0"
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
    assert "Missing runs" not in text
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) >= 12 and all((run_dir / l).exists() for l in links)
    rrd = run_dir / "eval_all.rrd"
    out = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.fixture(scope="session")
def partial_root(trained_root, tmp_path_factory):
    """Two style runs and the proposed motion run of the full root, copied: the rest is missing."""
    root = tmp_path_factory.mktemp("partial")
    for rel in ("style/fg_bg_att/seed_0", "style/fg_only/seed_0", "motion/proposed/seed_0"):
        shutil.copytree(trained_root / rel, root / rel)
    return root


def test_all_on_a_root_with_missing_runs_trains_nothing(eval_run, eval_datasets, partial_root, tmp_path):
    before = _last_files(partial_root, tmp_path)
    res = _eval(eval_datasets, tmp_path, ["task=all", f"ckpt={partial_root}"])
    assert _last_files(partial_root, tmp_path) == before                 # no checkpoint appeared anywhere
    missing = {m["ckpt_dir"]: m for m in res["missing_runs"]}
    assert set(missing) == {"style/fg_only/seed_1", "style/bg_only/seed_0", "style/bg_only/seed_1",
                            "style/fg_bg/seed_0", "style/fg_bg/seed_1", "style/fg_bg_att/seed_1",
                            "motion/duan/seed_0", "motion/literal/seed_0",
                            "heldout_orbiting/style/fg_bg_att/seed_0", "heldout_orbiting/motion/proposed/seed_0",
                            "viewpoint/professional/seed_0", "viewpoint/random/seed_0",
                            "planner/M2_N2/seed_0", "planner/M4_N3/seed_0"}
    duan = R.RunSpec("motion", "duan", 0, style=R.RunSpec("style", "fg_bg_att", 0))
    assert missing["motion/duan/seed_0"]["command"] == shlex.join(duan.argv(
        partial_root, eval_datasets["main"], eval_datasets["repo_id"],
        style_ckpt=partial_root / "style" / "fg_bg_att" / "seed_0"))        # on the extractor that is there
    held = missing["heldout_orbiting/motion/proposed/seed_0"]["command"]
    assert "experiment=train_heldout_motion" in held and "'recipe.data.exclude_styles=[3]'" in held
    assert f"recipe.data.style_ckpt={partial_root}/heldout_orbiting/style/fg_bg_att/seed_0" in held
    text = (tmp_path / "missing_runs.md").read_text()
    report = (tmp_path / "report.md").read_text()
    assert "## Missing runs" in report
    for m in missing.values():
        assert m["command"] in text and m["command"] in report
    # what is there is evaluated, with the numbers of the full root (same checkpoints)
    style, full = _load(tmp_path, "style"), _load(eval_run[0], "style")
    assert set(style["variants"]) == {"fg_only", "fg_bg_att"}
    for v in ("fg_only", "fg_bg_att"):
        assert style["variants"][v]["seeds"] == [0]
        assert style["variants"][v]["per_seed"][0]["accuracy"] == full["variants"][v]["per_seed"][0]["accuracy"]
    motion, full = _load(tmp_path, "motion"), _load(eval_run[0], "motion")
    assert set(motion["methods"]) == {"proposed", "constant"}
    assert motion["methods"]["proposed"]["mean_std"] == full["methods"]["proposed"]["mean_std"]
    for task in ("heldout", "viewpoint", "planner"):                       # none of their runs: said, not run
        err = json.loads((tmp_path / task / "error.json").read_text())["error"]
        assert err.startswith("MissingRunsError") and "mimicam-train" in err
        assert not (tmp_path / task / "metrics.json").exists()


def test_one_task_with_all_runs_missing_is_an_error_listing_the_commands(eval_datasets, partial_root, tmp_path):
    argv = [sys.executable, "-m", "mimicam.eval.main", "task=heldout", f"ckpt={partial_root}",
            f"dataset.root={eval_datasets['main']}", f"dataset.repo_id={eval_datasets['repo_id']}",
            "tasks.heldout.styles=[orbiting]", "debug=default", f"hydra.run.dir={tmp_path / 'hy'}"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 2, out.stderr[-3000:]
    assert "task heldout: none of the runs it needs" in out.stderr
    assert (f"mimicam-train experiment=train_heldout_style model=style_fg_bg_att 'recipe.data.exclude_styles=[3]' "
            f"seed=0 dataset.root={eval_datasets['main']}") in out.stderr
    assert "experiment=train_heldout_motion" in out.stderr
    assert not list(partial_root.rglob("heldout_*"))


def test_plan_prints_the_commands_of_the_missing_runs(eval_datasets, partial_root, tmp_path):
    res = _eval(eval_datasets, tmp_path, ["task=plan", f"ckpt={partial_root}"])
    text = Path(res["plan"]).read_text()
    commands = [line for line in text.splitlines() if line and not line.startswith("#")]
    assert len(commands) == 14 and all(c.startswith("mimicam-train ") for c in commands)
    assert f"# found style fg_bg_att, seed 0 at {partial_root / 'style/fg_bg_att/seed_0'}" in text
    assert not (tmp_path / "style").exists() and not (tmp_path / "report.md").exists()


def test_an_old_checkpoint_without_run_identity_is_a_clear_error(eval_datasets, trained_root, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(trained_root / "style" / "fg_bg_att" / "seed_0", old / "style")
    for cfg in old.rglob("config.json"):
        meta = json.loads(cfg.read_text())
        del meta["run"]
        cfg.write_text(json.dumps(meta))
    (cfg_file,) = [p for p in old.rglob("config.json") if p.parent.name == (old / "style" / "last").read_text()]
    with pytest.raises(CheckpointError, match=re.escape(f"{cfg_file} has no 'run' block")):
        _eval(eval_datasets, tmp_path / "run", ["task=style", f"ckpt={old}"])


def test_cli_rewrites_the_report(eval_run, tmp_path):
    run_dir = eval_run[0]
    (run_dir / "report.md").unlink()
    out = subprocess.run([sys.executable, "-m", "mimicam.eval.main", "task=report", f"tasks.report.source={run_dir}",
                          f"hydra.run.dir={tmp_path / 'hy'}"], capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (run_dir / "report.md").exists() and "Table 4.8" in (run_dir / "report.md").read_text()
    assert "report:" in out.stdout


def _wmean(rec, key, step=None):
    v = np.array([x if step is None else x[step] for x in rec[key]], np.float64)
    n = np.array(rec["n"], np.float64)
    return float((v * n).sum() / n.sum())


def _steps(ckpt):
    return json.loads((Path(ckpt) / "config.json").read_text())["step"]


def test_baselines_per_clip_values_and_budgets(eval_run, eval_datasets):
    """The baselines beside every model, the per-clip values the report bootstraps (they give back each
    task's own means), and the training budgets read from the checkpoints."""
    run_dir = eval_run[0]
    s = _load(run_dir, "style")
    maj = s["majority"]   # fixture training split: 2 clips per style, a tie -> the lowest id; 2 of 10 test clips
    assert maj["source"] == f"training split of {Path(eval_datasets['main']).resolve()}"
    assert (maj["style"], maj["accuracy"], set(maj["counts"].values())) == ("fly-by", 0.2, {2})
    for v in s["variants"].values():
        for p in v["per_seed"]:
            assert np.mean(p["per_clip"]["correct"]) == p["accuracy"] and p["per_clip"]["clip_ids"] == maj["per_clip"]["clip_ids"]
            assert p["budget"]["steps"] == _steps(p["checkpoint"]) > 0
    m = _load(run_dir, "motion")
    test_clips = {e.clip_id: e.single_style for e in load_episodes(eval_datasets["main"], eval_datasets["repo_id"],
                                                                   keys=["style"]) if e.split == "test"}
    for name, x in m["methods"].items():
        (rec,) = x["per_clip"]
        assert sum(rec["n"]) == x["per_seed"][0]["all"]["n_pairs"]
        assert [test_clips[c] for c in rec["clip_ids"]] == rec["style_id"]
        for k in ("omega", "direction", "scale"):
            assert _wmean(rec, k) == pytest.approx(x["per_seed"][0]["all"][k], rel=1e-9)
        assert rec["pairs"] == m["methods"]["constant"]["per_clip"][0]["pairs"]    # the same pairs: paired
    for name, (used,) in m["checkpoints"].items():
        assert used["budget"]["steps"] == _steps(used["motion"])
    assert _load(run_dir, "heldout")["held_out"]["orbiting"]["proposed"]["per_clip"][0]["clip_ids"]
    v = _load(run_dir, "viewpoint")
    kc = v["keep_current"]
    assert sum(kc["per_clip"]["n"]) == kc["n_tuples"] == v["n_tuples"]
    assert _wmean(kc["per_clip"], "screen_px") == pytest.approx(kc["screen_px"], rel=1e-9)
    shots = {e.clip_id: e.data["observation.shot"].astype(np.float64)
             for e in load_episodes(eval_datasets["main"], eval_datasets["repo_id"], keys=["observation.shot", "style"])}
    for c, mean in zip(kc["per_clip"]["clip_ids"], kc["per_clip"]["screen_px"]):   # within the clip's frame-to-frame moves
        d = np.diff(shots[c], axis=0)[4:]                                             # targets at frames >= K = 5
        px = np.hypot(d[:, 0] * v["width"] / 2, d[:, 1] * v["height"] / 2)
        assert px.min() - 1e-3 <= mean <= px.max() + 1e-3
    for src in v["sources"].values():
        (p,) = src["per_seed"]
        assert _wmean(p["per_clip"], "screen_px") == pytest.approx(p["screen_px"], rel=1e-9)
        assert p["budget"]["steps"] == _steps(p["checkpoint"])
    c = _load(run_dir, "planner")["choices"]["M4_N3"]
    for i in range(3):
        assert _wmean(c["per_clip"][0], "flow_epe", i) == pytest.approx(c["per_seed"][0]["flow_epe"][i], rel=1e-9)
        assert _wmean(c["copy_last_per_clip"], "flow_epe", i) == pytest.approx(c["copy_last"]["flow_epe"][i], rel=1e-9)
    assert c["checkpoints"][0]["budget"]["steps"] == _steps(c["checkpoints"][0]["checkpoint"])
    text = (run_dir / "report.md").read_text()
    for want in ("| majority class (fly-by) baseline | 0.200 |", "| FG+BG+Att vs majority class |",
                 "| keep the current shot (baseline) |", "| professional vs keep the current shot |",
                 "| proposed (Eq. 4.15) |", "flow EPE verdict per step"):
        assert want in text, want
    assert "n/a (no per-clip values)" not in text
    assert len(re.findall(r"\*\*(lower|higher|not separable)\*\*", text)) > 20
