"""Slow: `mimicam-synth` → `mimicam-build` (styles and random camera) → `mimicam-eval task=plan` →
every `mimicam-train` command it prints → `mimicam-eval task=all`.

The real pipeline at a small size: rendering, perception, SfM labels and the LeRobot writer of the
other parts, the runs the evaluation asks for, then every evaluation on what they produce. Clips the
builder rejects are its business; the test needs at least one single-style test clip and checks the
report.
"""

import json
import math
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
SIZE = ["size.clip_seconds=6", "size.workers=1", "size.max_steps=20", "size.epochs=2", "size.eval_seeds=2"]


def _run(cmd: list[str], cwd: Path, timeout: int = 1800) -> str:
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout)
    assert out.returncode == 0, " ".join(cmd) + "\n" + out.stdout[-3000:] + out.stderr[-3000:]
    return out.stdout


def _build(tmp: Path, name: str, n_clips: int, extra: list[str]) -> Path:
    _run([str(BIN / "mimicam-synth"), f"size.n_clips={n_clips}", *SIZE, *extra, f"out_dir={tmp / name}",
          f"hydra.run.dir={tmp / ('hy_synth_' + name)}", "progress=false"], tmp)
    _run([str(BIN / "mimicam-build"), *SIZE, f"dataset.source={tmp / name}", f"build_root={tmp / ('built_' + name)}",
          "dataset.splits.test_fraction=0.35", "dataset.splits.val_fraction=0.15",
          f"hydra.run.dir={tmp / ('hy_build_' + name)}", "progress=false"], tmp)
    return tmp / f"built_{name}" / "lerobot"


def test_eval_on_built_synthetic_datasets(tmp_path):
    if not (Path(__file__).resolve().parents[2] / ".." / "shared").exists():
        pytest.skip("shared/ (mocap data) is absent beside the repo")
    styles = _build(tmp_path, "styles", 30, [])
    random = _build(tmp_path, "random", 10, ["dataset=synthetic_random"])
    run_dir, ck = tmp_path / "eval", tmp_path / "ck"
    common = [*SIZE, f"dataset.root={styles}", f"tasks.viewpoint.random_root={random}",
              "tasks.planner.mn=[[3,3],[5,5]]", "~tasks.flight", f"ckpt={ck}"]
    _run([str(BIN / "mimicam-eval"), "task=plan", *common, f"hydra.run.dir={tmp_path / 'plan'}"], tmp_path)
    commands = [c for c in (tmp_path / "plan" / "train_plan.sh").read_text().splitlines() if c and c[0] != "#"]
    assert len(commands) == 4 * 2 + 3 * 2 + 5 * 2 + 2 * 2 + 2  # style, motion, held-out style+motion, viewpoint, planner
    for i, c in enumerate(commands):
        argv = shlex.split(c)
        _run([str(BIN / argv[0]), *argv[1:], *SIZE, "train.progress=false", f"hydra.run.dir={tmp_path / 'tr' / str(i)}"],
             tmp_path)
    out = _run([str(BIN / "mimicam-eval"), "task=all", *common, "torch_threads=1", f"hydra.run.dir={run_dir}"],
               tmp_path, timeout=3600)
    assert "report:" in out and "missing runs" not in out
    style = json.loads((run_dir / "style" / "metrics.json").read_text())
    assert style["n_clips"] >= 1
    for v in style["variants"].values():
        accs = [s["accuracy"] for s in v["per_seed"]]
        assert accs == [sum(c[i][i] for i in range(5)) / style["n_clips"] for c in (s["confusion"] for s in v["per_seed"])]
        assert v["mean_std"]["accuracy"]["mean"] == pytest.approx(sum(accs) / len(accs))
        assert sum(map(sum, v["confusion_sum"])) == style["n_clips"] * len(accs)
    vp = json.loads((run_dir / "viewpoint" / "metrics.json").read_text())
    assert set(vp["sources"]) == {"professional", "random"}
    assert all(math.isfinite(s["mean_std"]["screen_px"]["mean"]) for s in vp["sources"].values())
    text = (run_dir / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links and all((run_dir / link).exists() for link in links)
    verify = subprocess.run([str(BIN / "rerun"), "rrd", "verify", str(run_dir / "eval_all.rrd")],
                            capture_output=True, text=True, timeout=300)
    assert verify.returncode == 0, verify.stderr
