"""`report.md` of an evaluation run folder: every task's `<task>/metrics.json` as tables, its plots
embedded with relative links, and next to each table the thesis' figure or table and the honest gap.

The thesis' numbers quoted here are copied from its text (Table 4.2, Table 4.8, §4.4.4 / Fig. 4.16);
every other number comes from the JSON files of the run folder.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval.metrics import fmt_mean_std

TASK_ORDER = ("style", "motion", "heldout", "viewpoint", "planner", "flight")
MISSING_RUNS = "missing_runs.md"

# thesis Table 4.8 (§4.4.3): style -> method -> (ω, v, s) as (mean, std)
THESIS_TABLE_4_8 = {
    "fly-by": {"proposed": ((0.043, 0.012), (0.435, 0.097), (0.046, 0.010)),
               "duan": ((0.079, 0.013), (0.863, 0.118), (0.048, 0.014))},
    "fly-through": {"proposed": ((0.012, 0.002), (0.010, 0.001), (0.028, 0.004)),
                    "duan": ((0.013, 0.002), (0.009, 0.003), (0.030, 0.005))},
    "orbiting": {"proposed": ((0.049, 0.005), (0.031, 0.002), (0.028, 0.003)),
                 "duan": ((0.062, 0.007), (0.044, 0.002), (0.026, 0.008))},
    "follow": {"proposed": ((0.011, 0.001), (0.003, 0.000), (0.025, 0.003)),
               "duan": ((0.011, 0.001), (0.010, 0.001), (0.024, 0.006))},
    "super-dolly": {"proposed": ((0.019, 0.003), (0.027, 0.002), (0.023, 0.003)),
                    "duan": ((0.020, 0.005), (0.029, 0.004), (0.034, 0.002))},
}
# thesis Table 4.2 (§4.2.7): training data -> (screen px, relative camera position m)
THESIS_TABLE_4_2 = {"professional": (11, 0.33), "random": (16, 0.59)}


def _table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _img(run_dir: Path, rel: str | None, title: str) -> str:
    if not rel:
        return ""
    if not (run_dir / rel).exists():
        return f"*(plot {rel} is missing)*"
    return f"![{title}]({rel})"


def _images(run_dir: Path, plots: dict[str, str]) -> str:
    return "\n\n".join(_img(run_dir, rel, name) for name, rel in plots.items())


def _ms(d: dict | None, digits: int = 3) -> str:
    return fmt_mean_std(d, digits)


# -- sections ------------------------------------------------------------------------------------
def section_style(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## Style classification (thesis Fig. 4.16)",
           f"Held-out `{r['split']}` clips: {r['n_clips']} single-style clips, seeds {r['seeds']} "
           "(mean ± std over seeds; a single number where there is one seed)."]
    rows, mixed_rows = [], []
    for x in r["variants"].values():
        ms = x["mean_std"]
        rows.append([x["label"], _ms(ms["accuracy"]), _ms(ms["macro_f1"])]
                    + [_ms(ms["per_class"][n]["f1"], 2) for n in STYLE_NAMES])
        mx = x["mixed"]
        if mx.get("n_clips"):
            m = mx["mean_std"]
            mixed_rows.append([x["label"], mx["n_clips"], _ms(m.get("frame_accuracy")),
                               _ms(m.get("boundary_error"), 1), _ms(m.get("segment_accuracy"))])
    out.append(_table(["ablation", "accuracy", "macro F1"] + [f"F1 {n}" for n in STYLE_NAMES], rows))
    accs = {x["label"]: x["mean_std"]["accuracy"]["mean"] for x in r["variants"].values()}
    top = max(accs.values()) if accs else float("nan")
    best = [k for k, a in accs.items() if a == top]
    if best == ["FG+BG+Att"]:
        verdict = " — FG+BG+Att is best, as in the thesis."
    elif "FG+BG+Att" in best:
        verdict = " — FG+BG+Att ties for best (the thesis has it strictly best)."
    else:
        verdict = " — not the thesis' ordering (FG+BG+Att best)."
    out.append("**Thesis:** Fig. 4.16 shows the confusion matrices of the four ablations (no numbers in the "
               "text); FG+BG beats the single-branch variants and FG+BG+Att is best; orbiting relies more on the "
               f"background, follow on the foreground. **Here:** best mean accuracy {top:.3f} by "
               f"{', '.join(best)}{verdict} **Gap:** synthetic clips and short trainings sized by `size.*`, not the "
               "thesis' 49 real test videos; the thesis does not state its accuracies, so only the ordering can be "
               "compared.")
    if mixed_rows:
        out.append("### Mixed-style clips: segmentation, then per-segment classification")
        out.append(_table(["ablation", "clips", "frame accuracy", "boundary error (frames)", "segment accuracy"],
                          mixed_rows))
        out.append("Sliding-window classifier + smoothing + merging of short runs, each segment classified whole "
                   "(eval/style.py). **Thesis:** decomposes mixed demos by motion coherency, gives no "
                   "segmentation numbers. **Gap:** no thesis number to compare.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


def section_motion(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## Camera-motion prediction (thesis Table 4.8)",
           f"Errors of the next camera motion on `{r['split']}` pairs (content clip + DTW-matched demo clip of "
           "the same style): ω = ‖ω̂ - ω‖ (rad/s), v = angle between directions (rad), s = |ŝ - s| "
           f"(of the image height); mean ± std over seeds {r['seeds']}."]
    methods = list(r["methods"])
    styles = [s for s in list(STYLE_NAMES) + ["all"] if s in r["methods"][methods[0]]["mean_std"]]
    header = ["style"] + [f"{r['methods'][m]['label']} {q}" for m in methods for q in ("ω", "v", "s")]
    rows = [[s] + [_ms(r["methods"][m]["mean_std"][s][k]) for m in methods for k in ("omega", "direction", "scale")]
            for s in styles]
    out.append(_table(header, rows))
    trows = [[s] + [f"{a:.3f}±{b:.3f}" for m in ("proposed", "duan") for a, b in THESIS_TABLE_4_8[s][m]]
             for s in STYLE_NAMES]
    out.append("**Thesis Table 4.8** (real clips, proposed vs Duan et al.):\n\n"
               + _table(["style", "proposed ω", "proposed v", "proposed s", "Duan ω", "Duan v", "Duan s"], trows))
    if "proposed" in r["methods"] and "duan" in r["methods"]:
        wins = sum(r["methods"]["proposed"]["mean_std"][s]["omega"]["mean"]
                   <= r["methods"]["duan"]["mean_std"][s]["omega"]["mean"] for s in styles if s != "all")
        out.append(f"**Here:** the proposed loss has the lower ω error than Duan et al.'s in {wins} of "
                   f"{len(styles) - 1} styles (thesis: consistently lower).")
    if "constant" in r["methods"]:
        const = r["methods"]["constant"]["mean_std"]["all"]
        verdicts = []
        for m in methods:
            if m == "constant":
                continue
            mine = r["methods"][m]["mean_std"]["all"]
            rel = {k: mine[k]["mean"] / max(const[k]["mean"], 1e-12) - 1 for k in ("omega", "direction", "scale")}
            verdicts.append(f"{r['methods'][m]['label']}: " + ", ".join(
                f"{q} {100 * rel[k]:+.0f} %" for q, k in (("ω", "omega"), ("v", "direction"), ("s", "scale"))))
        out.append("Against the constant-motion baseline (all styles, negative = lower error): "
                   + "; ".join(verdicts) + ". **Gap:** synthetic clips with motion labels from the builder, short "
                   "trainings; the thesis reports no constant-motion baseline, so its numbers cannot be judged "
                   "against one.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


def section_heldout(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## Held-out styles (one-shot imitation of an unseen style)",
           "Extractor and predictor trained on four styles; errors on the held-out style's test pairs "
           "(unseen) next to the pair-weighted mean over the four seen styles; mean ± std over seeds "
           f"{r['seeds']}."]
    rows = []
    for name, x in r["held_out"].items():
        for m, y in x.items():
            ms = y["mean_std"]
            rows.append([name, m] + [_ms(ms["unseen"][k]) for k in ("omega", "direction", "scale")]
                        + [_ms(ms["seen"][k]) for k in ("omega", "direction", "scale")])
    out.append(_table(["held-out style", "method", "unseen ω", "unseen v", "unseen s", "seen ω", "seen v", "seen s"],
                      rows))
    out.append("**Thesis:** no held-out-style experiment (all five styles are trained). **Gap:** no thesis "
               "number; the constant-motion rows say how much of the error any learned model removes.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


def section_viewpoint(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## Viewpoint prediction (thesis Table 4.2)",
           f"Next-shot error on {r.get('n_tuples', '?')} `{r.get('split')}` tuples of the professional data "
           f"(K = {r['k']}, windows ≥ {r['min_window']} frames), screen error in pixels of a "
           f"{r['width']}x{r['height']} frame; mean ± std over seeds."]
    rows = []
    for src, x in r["sources"].items():
        t = THESIS_TABLE_4_2.get(src, ("", ""))
        rows.append([f"{src} ({x['label']})", _ms(x["mean_std"]["screen_px"], 1), _ms(x["mean_std"]["position_m"]),
                     t[0], t[1]])
    out.append(_table(["training data", "screen position (px)", "relative camera position (m)",
                       "thesis px", "thesis m"], rows))
    if r.get("missing"):
        out.append(f"*{r['missing']}*")
    s = r["sources"]
    if "professional" in s and "random" in s:
        better = s["professional"]["mean_std"]["screen_px"]["mean"] < s["random"]["mean_std"]["screen_px"]["mean"]
        out.append(f"**Here:** professional-trained screen error is {'lower' if better else 'not lower'} than "
                   "random-trained (thesis: lower, 11 vs 16 px; 0.33 vs 0.59 m).")
    out.append("**Gap:** synthetic professional / random clips instead of 200 gettyimages / YouTube videos; the "
               "thesis does not say at which resolution its pixels are counted.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


def section_planner(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## ConvLSTM planner: M observed → N predicted frames (thesis §4.3)",
           f"Per-horizon-step errors on `{r['split']}` windows; flow EPE in cells per frame interval, keypoint "
           "errors as map MSE and peak distance (cells); copy-last-frame baseline on the same windows."]
    rows = []
    for c in r["choices"].values():
        if "skipped" in c:
            rows.append([f"M={c['m']}, N={c['n']}", "skipped: " + c["skipped"], "", "", "", ""])
            continue
        mo, cl = c["mean_over_steps"], c["copy_last_mean_over_steps"]
        per_step = ", ".join(f"{s['mean']:.3f}" for s in c["mean_std"]["flow_epe"])
        rows.append([f"M={c['m']}, N={c['n']}", c["n_windows"], f"{mo['flow_epe']:.4f}", f"{cl['flow_epe']:.4f}",
                     f"{mo['keypoint_peak_cells']:.2f} / {cl['keypoint_peak_cells']:.2f}", per_step])
    out.append(_table(["choice", "windows", "flow EPE (model)", "flow EPE (copy-last)",
                       "kp peak error model / copy-last", "flow EPE per step"], rows))
    out.append("**Thesis:** states that M and N are chosen experimentally; the text we have gives no numbers "
               "for that study. **Gap:** no thesis number to compare; the copy-last baseline is the yardstick.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


def section_flight(r: dict[str, Any], run_dir: Path) -> str:
    """Closed-loop flight results (eval/flight/task.py writes them): its own `table_md` if given, else the
    `summary` as a policy x metric table; every number in a folded list; its plots and any flight/*.png."""
    out = ["## Closed-loop flight (thesis Fig. 4.18-4.21)"]
    summary = r.get("summary")
    if isinstance(r.get("table_md"), str) and r["table_md"].strip():
        out.append(r["table_md"].strip())
    elif isinstance(summary, dict) and summary and all(isinstance(v, dict) for v in summary.values()):
        cols = list(dict.fromkeys(k for v in summary.values() for k in v))
        cell = lambda x: _ms(x) if isinstance(x, dict) else (f"{x:.4g}" if isinstance(x, (int, float)) else str(x))
        out.append(_table(["policy"] + cols, [[p] + [cell(v.get(c, "")) for c in cols] for p, v in summary.items()]))
    flat = []

    def walk(prefix: str, d: Any) -> None:
        if isinstance(d, dict):
            if set(d) >= {"mean", "std"}:
                flat.append([prefix, _ms(d)])
                return
            for k, v in d.items():
                if k not in ("plots", "config"):
                    walk(f"{prefix}.{k}" if prefix else k, v)
        elif isinstance(d, (int, float)) and not isinstance(d, bool):
            flat.append([prefix, f"{d:.4g}"])

    walk("", r)
    if flat:
        out.append("<details><summary>every number of flight/metrics.json</summary>\n\n"
                   + _table(["metric", "value"], flat) + "\n\n</details>")
    plots = {k: v for k, v in dict(r.get("plots", {})).items() if isinstance(v, str)}
    listed = {str(Path(v)) for v in plots.values()}
    for png in sorted((run_dir / "flight").glob("*.png")):
        rel = str(png.relative_to(run_dir))
        if rel not in listed:
            plots[png.stem] = rel
    out.append(_images(run_dir, plots))
    return "\n\n".join(out)


SECTIONS = {"style": section_style, "motion": section_motion, "heldout": section_heldout,
            "viewpoint": section_viewpoint, "planner": section_planner, "flight": section_flight}


def write_report(run_dir: str | Path, title: str = "Mimicam evaluation") -> Path:
    """Build `<run_dir>/report.md` from every `<run_dir>/<task>/metrics.json` (and the list of runs the
    evaluation did not find, `missing_runs.md`); returns its path."""
    run_dir = Path(run_dir)
    parts = [f"# {title}", f"Run folder: `{run_dir}`. Recording(s): "
             + (", ".join(f"`{p.name}`" for p in sorted(run_dir.glob("*.rrd"))) or "none")]
    missing = run_dir / MISSING_RUNS
    if missing.exists():  # written by mimicam-eval: runs it needed and did not find, with their commands
        parts.append(missing.read_text().strip())
    found = []
    for task in TASK_ORDER:
        path = run_dir / task / "metrics.json"
        err = run_dir / task / "error.json"
        if not path.exists():
            if err.exists():
                parts.append(f"## {task}\n\n**Did not run:** {json.loads(err.read_text()).get('error')}")
            continue
        try:
            r = json.loads(path.read_text())
            parts.append(SECTIONS[task](r, run_dir))
            found.append(task)
        except (KeyError, TypeError, ValueError) as e:
            parts.append(f"## {task}\n\n*could not render {path}: {type(e).__name__}: {e}*")
    if not found:
        parts.append("*No results in this folder (expected `<task>/metrics.json`).*")
    out = run_dir / "report.md"
    out.write_text("\n\n".join(parts) + "\n")
    return out


def run(*, run_dir: str | Path, log=None, dataset: dict | None = None, size=None, ckpt_root: str | None = None,
        source: str | None = None) -> dict[str, Any]:
    """Task `report`: (re)write report.md of `source` (default: this run folder); dataset, size and
    ckpt_root are the common task arguments, unused here."""
    path = write_report(source or run_dir)
    if log is not None:
        log.log_text("report", path.read_text())
    return {"report": str(path)}
