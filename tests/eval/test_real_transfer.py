"""Issue 16's bar, measured by the commands a user runs (slow: about 40 min on 2 cores): the style
extractor of the default config, trained only on rendered clips of both worlds, names the dev clips of
../shared/data/real and keeps its accuracy on unseen rendered clips. The sets and sizes are the
README's session-42 recipe: 200 clips of the wider world (`dataset=synthetic_real`, seed 5) plus 200 of
the default world (seed 6, `recipe.data.extra_roots`), 30 epochs, the background motion normalised per
snippet (`model.bg_floor=0.2`); 110 unseen single-style default-world
clips of seed 7; the dev clips built with the default yolo backend. Beside ../shared its clips hold
CMU walkers (README: two rendered worlds)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real"
BIN = Path(sys.executable).parent
ENV = dict(os.environ, HF_HUB_OFFLINE="1")


def _run(tool: str, *args: str) -> None:
    argv = [str(BIN / tool), *args]
    done = subprocess.run(argv, env=ENV, capture_output=True, text=True)
    if done.returncode:  # not an AssertionError: the xfail below covers the bar only, not a broken command
        raise RuntimeError(f"{' '.join(argv)}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")


def _rendered(tmp: Path, name: str, n: int, seed: int, *extra: str, test: bool = False) -> Path:
    """`mimicam-synth` + `mimicam-build` of n clips at 4 fps with GT poses; `test`: every clip in the test split."""
    size = [f"size.n_clips={n}", "size.clip_seconds=12.0", "size.workers=2", f"seed={seed}"]
    _run("mimicam-synth", f"out_dir={tmp / name}", "dataset.fps=4", *extra, *size, f"hydra.run.dir={tmp / 'runs' / name}")
    split = ["dataset.splits.val_fraction=0", f"dataset.splits.test_fraction={1.0 if test else 0.0}"]
    _run("mimicam-build", f"paths.synthetic={tmp / name}", f"build_root={tmp / (name + '_built')}",
         "dataset.stages.camera.pose_source=gt", *(split if test else []), *size,
         f"hydra.run.dir={tmp / 'runs' / ('build_' + name)}")
    return tmp / (name + "_built") / "lerobot"


@pytest.mark.slow
@pytest.mark.xfail(reason="issue 16 not met (README, sessions 42-43): the `other` clip is called follow at 1.00. "
                          "This test's run in session 43: 7 of 7, bike1 both styles, rendered 0.991 (29.9 min). "
                          "Seeds 0-4 trained by the same commands outside this test: 7 / 6 / 7 / 7 / 7 of 7, bike1 "
                          "both in all, rendered 0.991 / 0.955 / 0.964 / 0.964 / 0.964", raises=AssertionError,
                   strict=True)
def test_rendered_training_names_the_real_dev_clips(tmp_path):
    if not (REAL / "styles.csv").is_file():
        pytest.skip(f"the real dev clips are not at {REAL}")
    from mimicam.core import checkpoint as ck
    from mimicam.datasets import windows as W
    from mimicam.datasets.geometry import STYLE_NAMES
    from mimicam.eval.real import classify

    train = _rendered(tmp_path, "train", 200, 5, "dataset=synthetic_real")
    default_world = _rendered(tmp_path, "default_world", 200, 6)
    unseen = _rendered(tmp_path, "unseen", 110, 7, "dataset.mixed_fraction=0", test=True)
    ckpt = tmp_path / "style"
    _run("mimicam-train", "recipe=style", f"dataset.root={train}", f"recipe.data.extra_roots=[{default_world}]",
         "model.bg_floor=0.2", "seed=0",
         "train.epochs=30", "train.progress=false", f"ckpt_dir={ckpt}", f"hydra.run.dir={tmp_path / 'runs' / 'train'}")
    real = tmp_path / "real"
    _run("mimicam-build", "dataset=build_folder", f"source={REAL}", f"build_root={real}",
         f"hydra.run.dir={tmp_path / 'runs' / 'build_real'}")
    _run("mimicam-eval", "task=real", f"dataset.root={real / 'lerobot'}", "dataset.repo_id=mimicam/real",
         f"labels={REAL / 'styles.csv'}", f"style_ckpt={ckpt}", f"hydra.run.dir={tmp_path / 'eval'}")
    m = json.loads((tmp_path / "eval" / "real" / "metrics.json").read_text())
    eps = [e for e in W.load_episodes(unseen, "mimicam/synthetic", keys=["observation.fg", "observation.bg_motion",
                                                                           "style"]) if e.single_style is not None]
    calls = classify(ck.load_model(ckpt), eps, 0.0)
    rendered = sum(STYLE_NAMES[e.single_style] == c["top"] for e, c in zip(eps, calls)) / len(eps)
    print(f"real: {m['single']['n_correct']}/{m['single']['n']} single-style, other right "
          f"{m['other']['n_right']}/{m['other']['n']}, mixed both found {m['mixed']['n_found_all']}/"
          f"{m['mixed']['n']}; rendered {rendered:.3f} on {len(eps)} unseen clips")
    assert m["single"]["n_correct"] >= 6 and m["constant_guess"]["n_correct"] == 5
    assert m["other"]["n_right"] == m["other"]["n"] == 1  # uncertain, or `other` by a six-way extractor
    assert m["mixed"]["n_found_all"] == m["mixed"]["n"] == 1
    assert rendered >= 0.95
