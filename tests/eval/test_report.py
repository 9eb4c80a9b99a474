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
    clips = [f"c{i}" for i in range(10)]
    seeds = lambda correct, steps: [{"budget": {"steps": steps, "epochs": 3},
                                     "per_clip": {"clip_ids": clips, "correct": correct}} for _ in range(3)]
    style["variants"]["fg_only"]["per_seed"] = seeds([1] * 4 + [0] * 6, 76)
    style["variants"]["fg_bg_att"]["per_seed"] = seeds([1] * 10, 621)
    style["majority"] = {"label": "majority class (fly-by)", "style": "fly-by", "source": "training split of /d",
                         "accuracy": 0.2, "per_clip": {"clip_ids": clips, "correct": [1, 1] + [0] * 8}}
    errs = lambda w: {s: {"omega": ms(w), "direction": ms(0.2), "scale": ms(0.01), "loss_units": ms(100 * w)}
                      for s in list(STYLE_NAMES) + ["all"]}
    motion = {"split": "test", "seeds": [0], "plots": {"omega": "plots/motion_omega.png"},
              "methods": {"proposed": {"label": "proposed", "mean_std": errs(0.0111)},
                          "duan": {"label": "Duan", "mean_std": errs(0.0222)},
                          "constant": {"label": "constant", "mean_std": errs(0.0333)}},
              "checkpoints": {"proposed": [{"budget": {"steps": 50, "epochs": 2}}],
                              "duan": [{"budget": {"steps": 50, "epochs": 2}}]}}
    wobble = [0.001 * (-1) ** i for i in range(10)]
    for m, w, k in (("proposed", 0.0111, 1.0), ("duan", 0.0333, 1.0), ("constant", 0.0333, 0.0)):
        motion["methods"][m]["per_clip"] = [{"clip_ids": clips, "n": [9] * 10, "style_id": [i // 2 for i in range(10)],
                                             "pairs": "extractor_0", "omega": [w + k * x for x in wobble],
                                             "direction": [0.2] * 10, "scale": [0.01] * 10,
                                             "loss_units": [100 * (w + k * x) for x in wobble]}]
    viewpoint = {"width": 640, "height": 480, "k": 5, "min_window": 20, "n_tuples": 100, "split": "test",
                 "plots": {"errors": "plots/viewpoint_errors.png", "gone": "plots/not_there.png"},
                 "sources": {"professional": {"label": "pro", "mean_std": {"screen_px": ms(12.5), "position_m": ms(0.4)}},
                             "random": {"label": "rnd", "mean_std": {"screen_px": ms(20.25), "position_m": ms(0.7)}}}}
    for src, px, steps in (("professional", 12.5, 621), ("random", 20.25, 76)):
        viewpoint["sources"][src]["per_seed"] = [{"k": 5, "min_window": 20, "budget": {"steps": steps, "epochs": 3},
                                                  "per_clip": {"clip_ids": clips, "n": [10] * 10,
                                                               "screen_px": [px + x for x in wobble],
                                                               "position_m": [0.5] * 10}}]
    viewpoint["keep_current"] = {"label": "keep the current shot", "k": 5, "min_window": 20, "n_tuples": 100,
                                 "screen_px": 16.0, "position_m": 0.5,
                                 "per_clip": {"clip_ids": clips, "n": [10] * 10, "screen_px": [16.0] * 10,
                                              "position_m": [0.5] * 10}}
    step = [ms(0.1), ms(0.2)]
    planner = {"split": "test", "plots": {"flow_epe": "plots/planner_flow_epe.png"},
               "choices": {"M3_N2": {"m": 3, "n": 2, "n_windows": 7,
                                     "mean_std": {"flow_epe": step, "keypoint_mse": step, "keypoint_peak_cells": step},
                                     "mean_over_steps": {"flow_epe": 0.15, "keypoint_mse": 0.1, "keypoint_peak_cells": 1.5},
                                     "copy_last_mean_over_steps": {"flow_epe": 0.3, "keypoint_mse": 0.2,
                                                                   "keypoint_peak_cells": 2.5}}}}
    per_step = lambda a, b: {"clip_ids": clips, "n": [4] * 10, "flow_epe": [[a + x, b + x] for x in wobble],
                             "keypoint_peak_cells": [[1.5, None]] * 10, "n_keypoint_peak_cells": [[4, 0]] * 10}
    planner["choices"]["M3_N2"] |= {"n_windows": 40, "per_clip": [per_step(0.1, 0.2)],
                                    "copy_last_per_clip": per_step(0.3, 0.3),
                                    "checkpoints": [{"budget": {"steps": 40, "epochs": 1}}]}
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
    assert "highest mean accuracy 0.912 (FG+BG+Att); by the intervals, FG+BG+Att is best beyond the interval of " \
        "every other ablation, as in the thesis." in text
    assert re.search(r"\| FG\+BG\+Att vs FG-only \| \+0\.600 \[\+0\.\d+, \+0\.\d+\] \*\*higher\*\* \|", text)
    assert re.search(r"\| FG-only vs majority class \| \+0\.200 \[\+0\.000, \+0\.\d+\] \*\*not separable\*\* \|", text)
    assert "| majority class (fly-by) baseline | 0.200 |" in text and "the training split of /d" in text
    assert "**Budgets differ: 76 vs 621 steps (FG-only vs FG+BG+Att):**" in text
    assert "| FG+BG+Att | 0.912 ± 0.010 | 0.912 | 0.50 | 0.50 | 0.50 | 0.50 | 0.50 | 621 steps, 3 ep |" in text
    assert "| 0.011 |" in text and "0.043±0.012" in text   # ours and the thesis' Table 4.8 fly-by ω
    assert "lower ω error than Duan et al.'s in 5 of 5 styles, the higher in 0, not separable in 0" in text
    assert "proposed: ω -67 %, v +0 %, s +0 %, 7-dim -67 %; Duan: ω -33 %" in text   # relative to constant motion
    # against constant: proposed's ω beyond the interval; Duan's ω and the identical v, s not separable
    assert re.search(r"\| proposed \| -67 % \[-\d+ %, -\d+ %\] \*\*lower\*\* \| \+0 % \[\+0 %, \+0 %\] "
                     r"\*\*not separable\*\* \| .* \| 50 steps, 2 ep \|", text)
    # the 7-dim error in the loss' units (issue 15), its own column: beyond the interval like ω
    assert re.search(r"\| v \| s \| 7-dim \| budget \|", text)
    assert re.search(r"\*\*not separable\*\* \| -67 % \[-\d+ %, -\d+ %\] \*\*lower\*\* \| 50 steps, 2 ep \|", text)
    assert re.search(r"\| Duan \| \+0 % \[-\d+ %, \+\d+ %\] \*\*not separable\*\*", text)
    assert "Equal training budgets." in text
    assert "| 12.5 |" in text and "| 11 | 0.33 |" in text
    assert "| keep the current shot (baseline) | 16.0 | 0.500 |" in text
    assert re.search(r"\| professional vs keep the current shot \| -21\.88 % \[.*\] \*\*lower\*\* \| \+0 % "
                     r"\[\+0 %, \+0 %\] \*\*not separable\*\* \|", text)
    assert re.search(r"\| random vs keep the current shot \| \+26\.56 % \[.*\] \*\*higher\*\*", text)
    assert "professional-trained screen error is **lower** than random-trained" in text
    assert "**Budgets differ: 621 vs 76 steps (professional vs random):**" in text
    assert "0.1500" in text and "0.3000" in text      # planner model vs copy-last
    assert re.search(r"\| M=3, N=2 \| -50 % \[.*\] \*\*lower\*\* \| \+0 % \[\+0 %, \+0 %\] \*\*not separable\*\* "
                     r"\| lower, lower \|", text)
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


def test_report_heldout_intervals_and_records_without_clips(tmp_path):
    """Unseen-style verdicts against constant motion and against the seen styles; a metrics.json from before
    the per-clip records renders its numbers with 'n/a' where the interval would be."""
    clips = [f"c{i}" for i in range(10)]
    rec = lambda omega: [{"clip_ids": clips, "n": [5] * 10, "style_id": [i // 2 for i in range(10)], "pairs": "x",
                          "omega": omega, "direction": [0.1] * 10, "scale": [0.01] * 10}]
    errs = {g: {"omega": ms(0.02), "direction": ms(0.1), "scale": ms(0.01)} for g in ("unseen", "seen")}
    held = {"seeds": [0], "plots": {},
            "held_out": {"orbiting": {"proposed": {"mean_std": errs, "per_clip": rec([0.01] * 6 + [0.05, 0.051] + [0.01] * 2)},
                                      "constant": {"mean_std": errs, "per_clip": rec([0.02] * 10)}},
                         "follow": {"proposed": {"mean_std": errs}, "constant": {"mean_std": errs}}},
            "checkpoints": {"orbiting": {"proposed": [{"budget": {"steps": 9, "epochs": 1}}]}}}
    (tmp_path / "heldout").mkdir()
    (tmp_path / "heldout" / "metrics.json").write_text(json.dumps(held))
    text = write_report(tmp_path).read_text()
    # orbiting = style 3 = clips c6, c7: proposed 0.0505 vs constant 0.02 on them, paired
    assert re.search(r"\| orbiting \| proposed \| \+152 % \[\+150 %, \+155 %\] \*\*higher\*\* \| \+0 % \[\+0 %, \+0 %\] "
                     r"\*\*not separable\*\* \| .* \| 9 steps, 1 ep \|", text)
    assert re.search(r"\| orbiting \| proposed \| \+405 % \[\+\d+ %, \+\d+ %\] \*\*higher\*\* \|", text)  # vs seen
    assert "| follow | proposed | n/a (no per-clip values) | n/a (no per-clip values) |" in text
