"""Slow: `mimicam-synth` → `mimicam-build` (styles and random camera) → `mimicam-eval task=all`.

The real pipeline at a small size: rendering, perception, SfM labels and the LeRobot writer of the
other parts, then every evaluation on what they produce. Clips the builder rejects are its business;
the test needs at least one single-style test clip and checks the report.
"""

import json
import math
import re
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
    run_dir = tmp_path / "eval"
    out = _run([str(BIN / "mimicam-eval"), "task=all", *SIZE, f"dataset.root={styles}",
                f"tasks.viewpoint.random_root={random}", "tasks.planner.mn=[[3,3],[5,5]]", "torch_threads=1",
                "~tasks.flight",
                f"hydra.run.dir={run_dir}"], tmp_path, timeout=3600)
    assert "report:" in out
    style = json.loads((run_dir / "style" / "metrics.json").read_text())
    assert style["n_clips"] >= 1
    for v in style["variants"].values():
        assert 0.0 <= v["mean_std"]["accuracy"]["mean"] <= 1.0
    vp = json.loads((run_dir / "viewpoint" / "metrics.json").read_text())
    assert set(vp["sources"]) == {"professional", "random"}
    assert all(math.isfinite(s["mean_std"]["screen_px"]["mean"]) for s in vp["sources"].values())
    text = (run_dir / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links and all((run_dir / link).exists() for link in links)
    verify = subprocess.run([str(BIN / "rerun"), "rrd", "verify", str(run_dir / "eval_all.rrd")],
                            capture_output=True, text=True, timeout=300)
    assert verify.returncode == 0, verify.stderr
