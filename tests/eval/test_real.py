"""`task=real` (eval/real.py): a style extractor trained for a few steps on a tiny hand-written dataset
names the clips of a second tiny dataset ("real" clips); the outputs are checked against numbers
computed here from the per-clip predictions, the labels csv and the checkpoint itself."""

import csv
import importlib.util
import json
import shlex
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from mimicam.core.checkpoint import load_model
from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.datasets.windows import fg_bg_snippets, load_episodes
from mimicam.eval import real as R
from mimicam.eval.main import CONFIG_DIR, run_eval
from mimicam.eval.runs import EvalError, RunSpec
from mimicam.eval.style import predict_snippet_sets

# the tiny-dataset writer of this folder's conftest (a plain import does not reach it with importlib mode)
_spec = importlib.util.spec_from_file_location("_eval_conftest", Path(__file__).with_name("conftest.py"))
_conftest = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_conftest)
REPO_ID, clip_list, write_dataset = _conftest.REPO_ID, _conftest.clip_list, _conftest.write_dataset

T = 24
# the "real" clips: (clip id, per-frame style ids); human labels below disagree with some on purpose
REAL_CLIPS = [("uav_a", [2] * T), ("uav_b", [2] * T), ("uav_c", [0] * T), ("uav_d", [2] * T),
              ("uav_e", [4] * T), ("uav_other", [1] * T), ("uav_mixed", [3] * T + [4] * T),
              ("uav_nolabel", [3] * T), ("uav_short", [2] * 6)]
LABELS = [("uav_a", "follow"), ("uav_b", "follow"), ("uav_c", "fly-by"), ("uav_d", "orbiting"),
          ("uav_e", "follow"), ("uav_other", "other"), ("uav_mixed", "orbiting+super-dolly"),
          ("uav_short", "follow"), ("uav_ghost", "fly-by"), ("uav_gone", "follow")]
SINGLE = [c for c, s in LABELS if "+" not in s and s != "other" and c not in ("uav_ghost", "uav_gone")]


def _labels_csv(path: Path, rows=LABELS) -> Path:
    path.write_text("clip,style\n" + "".join(f"{c},{s}\n" for c, s in rows))
    return path


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """{"ckpt": checkpoint root with one fg_bg_att style run, "real": real dataset root, "labels": csv}."""
    from mimicam.train.loop import train

    base = tmp_path_factory.mktemp("real_eval")
    train_root = write_dataset(base / "train", clip_list(T=T, per_split=(("train", 2), ("val", 1)), mixed=0))
    ckpt = base / "ckpts"
    argv = RunSpec("style", "fg_bg_att", 0).argv(ckpt, train_root, REPO_ID)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="train", overrides=argv[1:] + ["debug=default", "train.progress=false"])
    train(cfg, base / "logs")
    (base / "real").mkdir()
    real = write_dataset(base / "real" / "lerobot",
                         [{"clip_id": c, "split": "train", "styles": s} for c, s in REAL_CLIPS])
    # the builder's summary beside the dataset: one labelled clip it rejected
    (base / "real" / "build_summary.json").write_text(json.dumps({
        "n_clips": 10, "n_built": 9, "n_rejected": 1, "n_errors": 0,
        "clips": [{"clip_id": c, "status": "built"} for c, _ in REAL_CLIPS]
        + [{"clip_id": "uav_gone", "status": "rejected", "stage": "perception", "reason": "person seen in 3 % of frames"}]}))
    return {"ckpt": str(ckpt), "real": str(real), "labels": str(_labels_csv(base / "styles.csv")),
            "style_run": str(ckpt / "style" / "fg_bg_att" / "seed_0")}


def _eval(setup, run_dir, *extra):
    over = dict(o.split("=", 1) for o in [
        "task=real", f"dataset.root={setup['real']}", f"dataset.repo_id={REPO_ID}", f"ckpt={setup['ckpt']}",
        f"labels={setup['labels']}", "torch_threads=1", *extra])
    over = [f"{k}={v}" for k, v in over.items()]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="eval", overrides=over)
    run_eval(cfg, run_dir)
    return json.loads((run_dir / "real" / "metrics.json").read_text())


def _checkpoint_probabilities(setup) -> tuple[list[str], np.ndarray]:
    """The clips of at least one snippet and their class probabilities (N, 5), straight from the checkpoint."""
    model = load_model(setup["style_run"])
    eps = {e.clip_id: e for e in load_episodes(setup["real"], REPO_ID, keys=R.KEYS)}
    ids = [c for c, s in REAL_CLIPS if len(s) >= 8]
    return ids, predict_snippet_sets(model, [fg_bg_snippets(eps[c]) for c in ids])["probabilities"]


@pytest.fixture(scope="module")
def result(setup, tmp_path_factory):
    """task=real with a threshold between the clips' top probabilities: some confident, some uncertain."""
    _, p = _checkpoint_probabilities(setup)
    top = np.sort(p.max(1))
    threshold = float((top[len(top) // 2 - 1] + top[len(top) // 2]) / 2)
    run_dir = tmp_path_factory.mktemp("real_run")
    return run_dir, _eval(setup, run_dir, f"tasks.real.min_confidence={threshold}")


def test_probabilities_are_the_checkpoints_and_the_calls_follow_the_threshold(setup, result):
    run_dir, r = result
    assert Path(r["checkpoint"]).parent == Path(setup["style_run"])  # found by identity, its last step
    ids, want = _checkpoint_probabilities(setup)
    thr = r["min_confidence"]
    assert 0 < (want.max(1) >= thr).sum() < len(ids)
    rows = {row["clip"]: row for row in csv.DictReader((run_dir / "real" / "predictions.csv").open())}
    assert set(rows) == {c for c, _ in REAL_CLIPS}
    for c, p in zip(ids, want):
        got = np.array([float(rows[c][f"p_{n}"]) for n in STYLE_NAMES])
        np.testing.assert_allclose(got, p, atol=1e-4)
        expect = STYLE_NAMES[int(p.argmax())] if p.max() >= thr else "uncertain"
        assert rows[c]["call"] == expect
    assert rows["uav_short"]["call"] == "uncertain" and "shorter than one snippet" in rows["uav_short"]["note"]


def test_confusion_and_accuracies_from_the_per_clip_predictions(result):
    run_dir, r = result
    rows = list(csv.DictReader((run_dir / "real" / "predictions.csv").open()))
    scored = [x for x in rows if x["label"] in STYLE_NAMES or x["label"] == "other"]
    cm = np.zeros((6, 7), int)  # columns: the five, other (a six-way extractor's call), uncertain
    for x in scored:
        cm[(list(STYLE_NAMES) + ["other"]).index(x["label"]),
           (list(STYLE_NAMES) + ["other", "uncertain"]).index(x["call"])] += 1
    assert r["confusion"]["counts"] == cm.tolist()
    single = [x for x in scored if x["label"] != "other"]
    assert sorted(x["clip"] for x in single) == sorted(SINGLE)
    right = sum(x["call"] == x["label"] for x in single)
    confident = [x for x in single if x["call"] != "uncertain"]
    s = r["single"]
    assert (s["n"], s["n_correct"], s["n_confident"]) == (len(single), right, len(confident))
    assert s["accuracy_all"] == pytest.approx(right / len(single))
    if confident:
        assert s["accuracy_confident"] == pytest.approx(sum(x["call"] == x["label"] for x in confident) / len(confident))
    else:
        assert s["accuracy_confident"] is None
    # the labels of the single-style clips: follow x4 (a, b, e, short), fly-by, orbiting -> 4 / 6
    assert r["constant_guess"] == {"style": "follow", "n_correct": 4, "accuracy": pytest.approx(4 / 6)}
    c = r["against_guess"]  # paired over the same single-style clips
    assert c["paired"] and c["n_clips"] == len(single) and c["diff"] == pytest.approx(right / len(single) - 4 / 6)
    assert c["ci"][0] <= c["diff"] <= c["ci"][1]
    other = next(x for x in rows if x["clip"] == "uav_other")
    assert r["other"]["n"] == 1 and r["other"]["n_uncertain"] == int(other["call"] == "uncertain")


def test_a_six_way_extractor_names_a_clip_of_no_style_other():
    """Scoring the calls of an extractor trained with the class of no style: `other` on the `other` clip is
    right (as uncertain is), on a single-style clip it is wrong; the probabilities carry the sixth class."""
    from mimicam.eval.real import call_of, score

    assert call_of([0.1, 0.0, 0.1, 0.0, 0.0, 0.8], 0.6) == ("other", "other", pytest.approx(0.8))
    assert call_of([0.1, 0.0, 0.5, 0.0, 0.0, 0.4], 0.6)[0] == "uncertain"
    labels = {"a": {"label": "follow", "styles": ["follow"], "kind": "single", "line": 2},
              "b": {"label": "fly-by", "styles": ["fly-by"], "kind": "single", "line": 3},
              "c": {"label": "other", "styles": [], "kind": "other", "line": 4},
              "d": {"label": "other", "styles": [], "kind": "other", "line": 5}}
    calls = [{"clip": "a", "call": "follow", "top": "follow", "confidence": 0.9},
             {"clip": "b", "call": "other", "top": "other", "confidence": 0.9},
             {"clip": "c", "call": "other", "top": "other", "confidence": 0.9},
             {"clip": "d", "call": "follow", "top": "follow", "confidence": 0.9}]
    r = score(calls, labels)
    assert (r["single"]["n_correct"], r["single"]["n"]) == (1, 2)
    assert (r["other"]["n_right"], r["other"]["n_other"], r["other"]["n_uncertain"]) == (1, 1, 0)
    cols = r["confusion"]["columns"]
    assert cols[-2:] == ["other", "uncertain"]
    assert r["confusion"]["counts"][r["confusion"]["rows"].index("other")][cols.index("other")] == 1


def test_mixed_unlabelled_missing_and_rejected_clips_are_listed(result):
    run_dir, r = result
    (m,) = r["mixed"]["clips"]
    assert m["clip"] == "uav_mixed" and m["label"] == "orbiting+super-dolly" and m["n_styles"] == 2
    assert m["found_all"] == ({"orbiting", "super-dolly"} <= set(m["segment_styles"]))
    assert m["n_found"] == len({"orbiting", "super-dolly"} & set(m["segment_styles"]))
    assert r["unlabelled_clips"] == ["uav_nolabel"]
    assert r["labels_without_clip"] == ["uav_ghost", "uav_gone"]
    assert r["labels_without_clip_why"]["uav_ghost"] == "not in the dataset"
    assert "rejected by the builder at perception" in r["labels_without_clip_why"]["uav_gone"]
    assert r["build"]["n_rejected"] == 1
    report = (run_dir / "report.md").read_text()
    assert "## Real clips" in report and "![confusion](real/confusion.png)" in report
    assert (run_dir / "real" / "confusion.png").stat().st_size > 0
    assert "uav_gone" in report and "best constant guess (follow)" in report


def test_a_threshold_above_one_makes_every_clip_uncertain(setup, tmp_path):
    r = _eval(setup, tmp_path, "tasks.real.min_confidence=1.01", f"tasks.real.style_ckpt={setup['style_run']}")
    assert {c["call"] for c in r["per_clip"]} == {"uncertain"}
    s = r["single"]
    assert (s["n_confident"], s["n_correct"], s["accuracy_all"], s["accuracy_confident"]) == (0, 0, 0.0, None)
    assert r["other"]["n_uncertain"] == r["other"]["n"] == 1
    assert r["confusion"]["counts"][0][:5] == [0] * 5  # nothing in a style column


@pytest.mark.parametrize("line,why", [
    ("uav_a,follow,extra", "expected 2 columns"),
    ("uav_a,flyby", "unknown style 'flyby'"),
    ("uav_b,follow", "labelled twice (first on line 2)"),
    ("uav_c,follow+follow", "repeats a style"),
    (",follow", "empty clip"),
])
def test_a_bad_csv_line_names_the_file_and_line(tmp_path, line, why):
    path = tmp_path / "labels.csv"
    path.write_text("clip,style\nuav_b,follow\n\n# a comment\n" + line + "\n")
    with pytest.raises(EvalError) as e:
        R.read_labels(path)
    assert f"{path}:5:" in str(e.value) and why in str(e.value)


def test_labels_csv_format_of_the_dev_set():
    dev = Path(__file__).resolve().parents[3] / "shared" / "data" / "real" / "styles.csv"
    if not dev.is_file():
        pytest.skip(f"{dev} not here")
    labels = R.read_labels(dev)
    assert labels["uav123_bike1"]["kind"] == "mixed" and labels["uav123_bike1"]["styles"] == ["fly-by", "follow"]
    assert labels["uav123_person9"]["kind"] == "other"
    assert sum(v["kind"] == "single" for v in labels.values()) == 7


def test_all_skips_real_without_labels_and_runs_it_with_them(setup, tmp_path, capsys):
    others = [f"~tasks.{t}" for t in ("style", "motion", "heldout", "viewpoint", "planner", "flight")]
    base = ["task=all", f"dataset.root={setup['real']}", f"dataset.repo_id={REPO_ID}", f"ckpt={setup['ckpt']}"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="eval", overrides=base + others)
        with_labels = compose(config_name="eval", overrides=base + others + [f"labels={setup['labels']}"])
    out = run_eval(cfg, tmp_path / "a")
    assert "real" not in out and "real skipped" in capsys.readouterr().out
    out = run_eval(with_labels, tmp_path / "b")
    assert out["real"]["single"]["n"] == len(SINGLE)


def test_no_extractor_lists_the_command_that_trains_one(setup, tmp_path):
    with pytest.raises(EvalError) as e:
        _eval(setup, tmp_path, f"ckpt={tmp_path / 'empty'}")
    cmd = next(line for line in str(e.value).splitlines() if line.startswith("mimicam-train"))
    assert "model=style_fg_bg_att" in shlex.split(cmd) and f"dataset.root={setup['real']}" not in cmd


def test_the_extractor_against_the_constant_guess_has_an_interval_and_a_verdict():
    """Known answers: 6 of 6 right where the guess gets 2 is beyond noise; one clip of difference is not."""
    from mimicam.eval.real import score

    def labels_of(styles):
        return {f"c{i}": {"label": st, "styles": [st], "kind": "single", "line": i + 2} for i, st in enumerate(styles)}

    styles = ["follow", "follow", "fly-by", "orbiting", "super-dolly", "fly-through"]
    right = [{"clip": f"c{i}", "call": st, "top": st, "confidence": 0.9} for i, st in enumerate(styles)]
    c = score(right, labels_of(styles))["against_guess"]
    assert c["diff"] == pytest.approx(1 - 2 / 6) and c["verdict"] == "higher"
    styles = ["follow"] * 5 + ["fly-by"]
    calls = [{"clip": f"c{i}", "call": "follow", "top": "follow", "confidence": 0.9} for i in range(5)]
    calls.append({"clip": "c5", "call": "follow", "top": "follow", "confidence": 0.9})
    calls[0] = {"clip": "c0", "call": "fly-by", "top": "fly-by", "confidence": 0.9}
    c = score(calls, labels_of(styles))["against_guess"]
    assert c["diff"] == pytest.approx(-1 / 6) and c["verdict"] == "not separable"
