"""report.md from a hand-made results folder: tables present, numbers from the JSON, links resolve."""

import json
import re
from pathlib import Path

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval.report import write_report

PNG = bytes.fromhex("89504e470d0a1a0a0000000d4948445200000001000000010806000000"
                    "1f15c4890000000d49444154789c6360000002000001e221bc330000000049454e44ae426082")


def ms(m, s=0.0, n=1):
    return {"mean": m, "std": s, "n": n}


def _fake_run(root: Path) -> Path:
    (root / "plots").mkdir(parents=True)
    for name in ("style_confusion", "motion_omega", "viewpoint_errors", "planner_flow_epe"):
        (root / "plots" / f"{name}.png").write_bytes(PNG)
    per_class = {n: {"precision": ms(1.0), "recall": ms(1.0), "f1": ms(0.5), "support": ms(2)} for n in STYLE_NAMES}
    variant = lambda label, acc: {"label": label, "mean_std": {"accuracy": ms(acc, 0.01, 3), "macro_f1": ms(acc),
                                                              "per_class": per_class},
                                  "mixed": {"n_clips": 2, "mean_std": {"frame_accuracy": ms(0.8), "boundary_error": ms(3.0),
                                                                       "segment_accuracy": ms(0.75)}}}
    style = {"split": "test", "n_clips": 10, "seeds": [0, 1, 2],
             "variants": {"fg_only": variant("FG-only", 0.4), "fg_bg_att": variant("FG+BG+Att", 0.9123)},
             "plots": {"confusion": "plots/style_confusion.png"}}
    errs = lambda w: {s: {"omega": ms(w), "direction": ms(0.2), "scale": ms(0.01)} for s in list(STYLE_NAMES) + ["all"]}
    motion = {"split": "test", "seeds": [0], "plots": {"omega": "plots/motion_omega.png"},
              "methods": {"proposed": {"label": "proposed", "mean_std": errs(0.0111)},
                          "duan": {"label": "Duan", "mean_std": errs(0.0222)},
                          "constant": {"label": "constant", "mean_std": errs(0.0333)}}}
    viewpoint = {"width": 640, "height": 480, "k": 5, "min_window": 20, "n_tuples": 100, "split": "test",
                 "plots": {"errors": "plots/viewpoint_errors.png", "gone": "plots/not_there.png"},
                 "sources": {"professional": {"label": "pro", "mean_std": {"screen_px": ms(12.5), "position_m": ms(0.4)}},
                             "random": {"label": "rnd", "mean_std": {"screen_px": ms(20.25), "position_m": ms(0.7)}}}}
    step = [ms(0.1), ms(0.2)]
    planner = {"split": "test", "plots": {"flow_epe": "plots/planner_flow_epe.png"},
               "choices": {"M3_N2": {"m": 3, "n": 2, "n_windows": 7,
                                     "mean_std": {"flow_epe": step, "keypoint_mse": step, "keypoint_peak_cells": step},
                                     "mean_over_steps": {"flow_epe": 0.15, "keypoint_mse": 0.1, "keypoint_peak_cells": 1.5},
                                     "copy_last_mean_over_steps": {"flow_epe": 0.3, "keypoint_mse": 0.2,
                                                                   "keypoint_peak_cells": 2.5}}}}
    flight = {"summary": {"proposed": {"position_error_px": 42.0, "lost": ms(0.25, 0.05, 2)},
                          "expert": {"position_error_px": 18.5}}, "plots": {}}
    for task, r in (("style", style), ("motion", motion), ("viewpoint", viewpoint), ("planner", planner),
                    ("flight", flight)):
        (root / task).mkdir()
        (root / task / "metrics.json").write_text(json.dumps(r))
    (root / "flight" / "path.png").write_bytes(PNG)
    (root / "heldout").mkdir()
    (root / "heldout" / "error.json").write_text(json.dumps({"error": "DatasetError: no test clips"}))
    return root


def test_report_tables_and_links(tmp_path):
    run = _fake_run(tmp_path / "run")
    text = write_report(run).read_text()
    for heading in ("Fig. 4.16", "Table 4.8", "Table 4.2", "§4.3", "Closed-loop flight"):
        assert heading in text, heading
    assert "0.912 ± 0.010" in text                    # style accuracy from the JSON
    assert "best mean accuracy 0.912 by FG+BG+Att — FG+BG+Att is best, as in the thesis." in text
    assert "| 0.011 |" in text and "0.043±0.012" in text   # ours and the thesis' Table 4.8 fly-by ω
    assert "lower ω error than Duan et al.'s in 5 of 5 styles" in text
    assert "proposed: ω -67 %, v +0 %, s +0 %; Duan: ω -33 %" in text   # relative to constant motion
    assert "| 12.5 |" in text and "| 11 | 0.33 |" in text
    assert "0.1500" in text and "0.3000" in text      # planner model vs copy-last
    assert "| policy | position_error_px | lost |" in text
    assert "| proposed | 42 | 0.250 ± 0.050 |" in text and "| expert | 18.5 |  |" in text
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == 5 and all((run / link).exists() for link in links), links
    assert "plots/not_there.png is missing" in text
    assert "**Did not run:** DatasetError: no test clips" in text   # a missing plot is said, not linked
    assert not any(l.startswith("/") for l in links)  # relative links only


def test_report_of_empty_folder(tmp_path):
    text = write_report(tmp_path).read_text()
    assert "No results" in text and "|" not in text


def test_report_lists_the_missing_runs(tmp_path):
    from mimicam.eval.runs import RunSpec, missing_markdown

    run = _fake_run(tmp_path / "run")
    spec = RunSpec("style", "bg_only", 1)
    command = "mimicam-train " + " ".join(spec.overrides("ck", "/data", "mimicam/x"))
    (run / "missing_runs.md").write_text(missing_markdown(
        [{"run": spec.label, "ckpt_dir": spec.ckpt_dir, "command": command}], "ck"))
    text = write_report(run).read_text()
    head, rest = text.split("## Style classification", 1)
    assert "## Missing runs" in head and "1 run(s) the evaluation needs are not under `ck`" in head
    assert f"# style bg_only, seed 1 -> style/bg_only/seed_1\n{command}\n" in head
    assert command == ("mimicam-train recipe=style model=style_bg_only seed=1 dataset.root=/data "
                       "dataset.repo_id=mimicam/x ckpt_dir=ck/style/bg_only/seed_1")
