"""`report.md` of an evaluation run folder: every task's `<task>/metrics.json` as tables, its plots
embedded with relative links, and next to each table the thesis' figure or table and the honest gap.

The thesis' numbers quoted here are copied from its text (Table 4.2, Table 4.8, §4.4.4 / Fig. 4.16);
every other number comes from the JSON files of the run folder.

Every comparison (model vs baseline, model vs model) carries a 95 % interval of the difference of means,
bootstrapped over clips from the per-clip values the tasks record (`per_clip`; seeds pooled, a clip's
values resampled together; paired when both sides are scored on the same samples), and its verdict is
the one `metrics.bootstrap_compare` computes from that interval: "lower", "higher" or "not separable".
Each compared run's training budget (steps trained, configured epochs) is stated, and differing budgets
are flagged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.eval.metrics import bootstrap_compare, budgets_differ, fmt_mean_std

TASK_ORDER = ("style", "motion", "heldout", "viewpoint", "planner", "flight", "real", "curves")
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


# -- intervals, verdicts and budgets --------------------------------------------------------------
#: the bootstrap of every comparison: resamples, generator seed, interval level
BOOT = {"n_boot": 1000, "seed": 0, "level": 0.95}
INTERVALS = ("Comparisons: difference of means with its 95 % interval (bootstrap over clips, "
             f"{BOOT['n_boot']} resamples, seed {BOOT['seed']}; seeds pooled; paired when both sides are "
             "scored on the same clips) and the verdict of that interval: **lower** / **higher** (the whole "
             "interval below / above 0) or **not separable** (it contains 0).")
NO_CLIPS = "n/a (no per-clip values)"


def _pool(records: list | None, metric: str, keep=None) -> tuple[list, list, list] | None:
    """(values, clip ids, weights) of per-clip records (one per seed) pooled over seeds; a clip's value
    over horizon steps is the mean of its steps; `keep(rec, i)` selects clips. None if a record lacks."""
    if not records or any(not isinstance(r, dict) or metric not in r for r in records):
        return None
    vals, clips, weights = [], [], []
    for rec in records:
        n_all = rec.get(f"n_{metric}", rec.get("n", [1] * len(rec["clip_ids"])))
        for i, c in enumerate(rec["clip_ids"]):
            if keep is not None and not keep(rec, i):
                continue
            v, n = rec[metric][i], n_all[i]
            if isinstance(v, list):  # per horizon step: the clip's mean over steps with values
                ok = [(x, m) for x, m in zip(v, n if isinstance(n, list) else [n] * len(v)) if x is not None]
                v = sum(x for x, _ in ok) / len(ok) if ok else None
                n = sum(m for _, m in ok) / len(ok) if ok else 0
            vals.append(v)
            clips.append(c)
            weights.append(n)
    return vals, clips, weights


def _same_samples(ra: list, rb: list) -> bool:
    """Both sides scored on the same samples: the same clips, counts and pair sets, seed by seed."""
    key = lambda r: (r.get("clip_ids"), r.get("n"), r.get("pairs"))
    return len(ra) == len(rb) and all(key(a) == key(b) for a, b in zip(ra, rb))


def compare(ra: list | None, rb: list | None, metric: str, keep=None, keep_b=None) -> dict[str, Any] | None:
    """`bootstrap_compare` of side a against side b from their per-clip records (lists over seeds), over
    the clips `keep` selects (`keep_b`: other clips for side b, then unpaired)."""
    pa, pb = _pool(ra, metric, keep), _pool(rb, metric, keep if keep_b is None else keep_b)
    if pa is None or pb is None or not pa[0] or not pb[0]:
        return None
    if keep_b is None and _same_samples(ra, rb):
        return bootstrap_compare(pa[0], pb[0], pa[1], weights=pa[2], **BOOT)
    return bootstrap_compare(pa[0], pb[0], pa[1], weights=pa[2], b_clips=pb[1], b_weights=pb[2], **BOOT)


def fmt_compare(c: dict[str, Any] | None, digits: int = 3, relative: bool = True) -> str:
    """'-9 % [-15 %, -3 %] **lower**' (relative to side b's mean) or '+0.100 [-0.100, +0.300] **not
    separable**' (absolute)."""
    if not c or c.get("diff") is None or c["diff"] != c["diff"]:
        return NO_CLIPS
    b = abs(c["b"])
    scale, unit = (100 / b, " %") if relative and b > 0 else (1.0, "")
    x = [scale * c["diff"], scale * c["ci"][0], scale * c["ci"][1]]
    d = 0 if unit else digits
    while d < 6 and ((c["verdict"] != "not separable" and any(v != 0 and round(abs(v), d) == 0 for v in x[1:]))
                     or (abs(x[2] - x[1]) > 1e-9 * max(1.0, abs(x[1])) and round(x[1], d) == round(x[2], d))):
        d += 1  # enough digits that an interval beside 0 does not read as touching it, nor as a point
    f = lambda v: f"{v:+.{d}f}{unit}"
    return f"{f(x[0])} [{f(x[1])}, {f(x[2])}] **{c['verdict']}**"


def _budget(b: dict | None) -> str:
    if not b:
        return "?"
    return f"{b.get('steps', '?')} steps" + (f", {b['epochs']} ep" if b.get("epochs") is not None else "")


def fmt_budgets(budgets: list) -> str:
    """Training budgets of one compared model over its seeds ('621 steps, 3 ep'; seeds joined by ' / ')."""
    return " / ".join(dict.fromkeys(_budget(b) for b in budgets)) if budgets else "?"


def budget_flag(named: dict[str, list]) -> str | None:
    """'budgets differ: 76 vs 621 steps (random vs professional)' when compared runs' budgets differ."""
    joined = {name: {k: "/".join(dict.fromkeys(str((b or {}).get(k)) for b in bs)) for k in ("steps", "epochs")}
              for name, bs in named.items() if bs}
    return budgets_differ(joined) if len(joined) > 1 else None


def _flag_line(named: dict[str, list]) -> str:
    flag = budget_flag(named)
    return f"**{flag[0].upper() + flag[1:]}:** the comparison is of budgets as much as of methods." if flag else \
        ("Equal training budgets." if len([b for b in named.values() if b]) > 1 else "")


# -- sections ------------------------------------------------------------------------------------
def _style_verdict(r: dict[str, Any]) -> str:
    """The thesis' ordering (FG+BG+Att best), judged by the intervals of FG+BG+Att against each ablation."""
    v = r["variants"]
    att = next((k for k, x in v.items() if x["label"] == "FG+BG+Att"), None)
    if att is None or len(v) < 2:
        return "no FG+BG+Att run and another ablation to compare: the thesis' ordering is not judged."
    verdicts = {}
    for k, x in v.items():
        if k != att:
            c = compare(_style_clips(v[att]), _style_clips(x), "correct")
            verdicts[x["label"]] = c["verdict"] if c else None
    if any(c is None for c in verdicts.values()):
        return "no per-clip values in metrics.json: no interval, so the thesis' ordering is not judged."
    above = [k for k, c in verdicts.items() if c == "lower"]
    tied = [k for k, c in verdicts.items() if c == "not separable"]
    if not above and not tied:
        return "FG+BG+Att is best beyond the interval of every other ablation, as in the thesis."
    if above:
        return f"not the thesis' ordering: {', '.join(above)} beat(s) FG+BG+Att beyond the interval."
    return (f"FG+BG+Att is not separable from {', '.join(tied)} on these clips (the thesis has it best); more "
            "clips are needed to decide.")


def _style_clips(x: dict[str, Any]) -> list | None:
    recs = [s.get("per_clip") for s in x.get("per_seed", [])]
    return recs if recs and all(recs) else None


def section_style(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## Style classification (thesis Fig. 4.16)",
           f"Held-out `{r['split']}` clips: {r['n_clips']} single-style clips, seeds {r['seeds']} "
           "(mean ± std over seeds; a single number where there is one seed)."]
    rows, mixed_rows = [], []
    maj = r.get("majority")
    for x in r["variants"].values():
        ms = x["mean_std"]
        rows.append([x["label"], _ms(ms["accuracy"]), _ms(ms["macro_f1"])]
                    + [_ms(ms["per_class"][n]["f1"], 2) for n in STYLE_NAMES]
                    + [fmt_budgets([s.get("budget") for s in x.get("per_seed", []) if s.get("budget")])])
        mx = x["mixed"]
        if mx.get("n_clips"):
            m = mx["mean_std"]
            mixed_rows.append([x["label"], mx["n_clips"], _ms(m.get("frame_accuracy")),
                               _ms(m.get("boundary_error"), 1), _ms(m.get("segment_accuracy"))])
    if maj:
        rows.append([f"{maj['label']} baseline", f"{maj['accuracy']:.3f}", ""] + [""] * len(STYLE_NAMES)
                    + ["(no training)"])
    out.append(_table(["ablation", "accuracy", "macro F1"] + [f"F1 {n}" for n in STYLE_NAMES] + ["budget"], rows))
    if maj:
        out.append(f"Majority-class baseline: every clip called {maj['style']}, the most frequent style of the "
                   f"{maj['source']}.")
    crow = []
    for x in r["variants"].values():
        if maj:
            crow.append([f"{x['label']} vs majority class", fmt_compare(compare(
                _style_clips(x), [maj["per_clip"]] * len(_style_clips(x) or [None]), "correct"), relative=False)])
    labels = {x["label"]: k for k, x in r["variants"].items()}
    if "FG+BG+Att" in labels:
        att = r["variants"][labels["FG+BG+Att"]]
        for k, x in r["variants"].items():
            if x is not att:
                crow.append([f"FG+BG+Att vs {x['label']}",
                             fmt_compare(compare(_style_clips(att), _style_clips(x), "correct"), relative=False)])
    if crow:
        out.append(_table(["accuracy comparison", "difference [95 % CI] and verdict"], crow))
    flag = _flag_line({x["label"]: [s.get("budget") for s in x.get("per_seed", []) if s.get("budget")]
                       for x in r["variants"].values()})
    if flag:
        out.append(flag)
    accs = {x["label"]: x["mean_std"]["accuracy"]["mean"] for x in r["variants"].values()}
    top = max(accs.values()) if accs else float("nan")
    best = [k for k, a in accs.items() if a == top]
    out.append("**Thesis:** Fig. 4.16 shows the confusion matrices of the four ablations (no numbers in the "
               "text); FG+BG beats the single-branch variants and FG+BG+Att is best; orbiting relies more on the "
               f"background, follow on the foreground. **Here:** highest mean accuracy {top:.3f} "
               f"({', '.join(best)}); by the intervals, {_style_verdict(r)} **Gap:** synthetic clips and short "
               "trainings sized by `size.*`, not the thesis' 49 real test videos; the thesis does not state its "
               "accuracies, so only the ordering can be compared.")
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
    meth = r["methods"]
    budgets = {m: [u.get("budget") for u in r.get("checkpoints", {}).get(m, []) if u.get("budget")] for m in meth
               if m != "constant"}
    keep_style = lambda sid: (lambda rec, i: rec["style_id"][i] == sid)
    if "proposed" in meth and "duan" in meth:
        per = {s: compare(meth["proposed"].get("per_clip"), meth["duan"].get("per_clip"), "omega",
                          None if s == "all" else keep_style(STYLE_NAMES.index(s))) for s in styles}
        crow = [[s] + [fmt_compare(compare(meth["proposed"].get("per_clip"), meth["duan"].get("per_clip"), k,
                                           None if s == "all" else keep_style(STYLE_NAMES.index(s))))
                       for k in ("omega", "direction", "scale")] for s in styles]
        out.append("Proposed (Eq. 4.15) against Duan et al. (difference relative to Duan's error, negative = "
                   "proposed lower):\n\n" + _table(["style", "ω", "v", "s"], crow))
        per_style = [per[s] for s in styles if s != "all"]
        if all(per_style):
            n = {v: sum(c["verdict"] == v for c in per_style) for v in ("lower", "higher", "not separable")}
            out.append(f"**Here:** by the intervals, the proposed loss has the lower ω error than Duan et al.'s in "
                       f"{n['lower']} of {len(per_style)} styles, the higher in {n['higher']}, not separable in "
                       f"{n['not separable']} (thesis: consistently lower).")
        else:
            out.append("**Here:** no per-clip values in metrics.json: proposed vs Duan et al. is not judged "
                       "(thesis: the proposed ω error consistently lower).")
    if "constant" in meth:
        const = meth["constant"]["mean_std"]["all"]
        verdicts, crow = [], []
        for m in methods:
            if m == "constant":
                continue
            mine = meth[m]["mean_std"]["all"]
            keys = [k for _, k in MOTION_COLUMNS if k in mine and k in const]
            rel = {k: mine[k]["mean"] / max(const[k]["mean"], 1e-12) - 1 for k in keys}
            verdicts.append(f"{meth[m]['label']}: " + ", ".join(
                f"{q} {100 * rel[k]:+.0f} %" for q, k in MOTION_COLUMNS if k in rel))
            crow.append([meth[m]["label"]] + [fmt_compare(compare(meth[m].get("per_clip"), meth["constant"].get("per_clip"), k))
                                              if k in rel else "n/a" for _, k in MOTION_COLUMNS] + [fmt_budgets(budgets.get(m))])
        out.append("Against the constant-motion baseline (all styles, relative to its error, negative = lower "
                   "error; 7-dim: the error in the thesis loss' units, the first learned run's training std and "
                   "direction weight for every row): " + "; ".join(verdicts) + ".")
        if crow:
            out.append(_table(["method vs constant motion"] + [q for q, _ in MOTION_COLUMNS] + ["budget"], crow))
        out.append("**Gap:** synthetic clips with motion labels from the builder, short trainings; the thesis "
                   "reports no constant-motion baseline, so its numbers cannot be judged against one.")
    flag = _flag_line(budgets)
    if flag:
        out.append(flag)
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
    crow, srow, budgets = [], [], {}
    for name, x in r["held_out"].items():
        if name not in STYLE_NAMES:
            continue
        sid = STYLE_NAMES.index(name)
        unseen, seen = (lambda rec, i: rec["style_id"][i] == sid), (lambda rec, i: rec["style_id"][i] != sid)
        for m, y in x.items():
            srow.append([name, m] + [fmt_compare(compare(y.get("per_clip"), y.get("per_clip"), k, unseen, seen))
                                     for k in ("omega", "direction", "scale")])
            if m == "constant" or "constant" not in x:
                continue
            b = [u.get("budget") for u in r.get("checkpoints", {}).get(name, {}).get(m, []) if u.get("budget")]
            budgets.setdefault(name, {})[m] = b
            crow.append([name, m] + [fmt_compare(compare(y.get("per_clip"), x["constant"].get("per_clip"), k, unseen))
                                     for k in ("omega", "direction", "scale")] + [fmt_budgets(b)])
    if crow:
        out.append("On the unseen style's pairs, against constant motion (relative to its error):\n\n"
                   + _table(["held-out style", "method", "ω", "v", "s", "budget"], crow))
    if srow:
        out.append("Unseen against seen styles, same method (relative to the seen error; unpaired, different "
                   "clips):\n\n" + _table(["held-out style", "method", "ω", "v", "s"], srow))
    for name, named in budgets.items():  # methods compared on the same held-out style
        flag = budget_flag(named)
        if flag:
            out.append(f"**Held out {name}, {flag}.**")
    out.append("**Thesis:** no held-out-style experiment (all five styles are trained). **Gap:** no thesis "
               "number; the constant-motion rows say how much of the error any learned model removes.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


#: the motion errors against constant motion: (column, metrics key); "7-dim" is issue 15's error in the loss' units
MOTION_COLUMNS = (("ω", "omega"), ("v", "direction"), ("s", "scale"), ("7-dim", "loss_units"))


def section_viewpoint(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## Viewpoint prediction (thesis Table 4.2)",
           f"Next-shot error on {r.get('n_tuples', '?')} `{r.get('split')}` tuples of the professional data "
           f"(K = {r['k']}, windows ≥ {r['min_window']} frames), screen error in pixels of a "
           f"{r['width']}x{r['height']} frame; mean ± std over seeds."]
    rows = []
    src_clips = {src: [p.get("per_clip") for p in x.get("per_seed", [])] for src, x in r["sources"].items()}
    src_clips = {k: (v if v and all(v) else None) for k, v in src_clips.items()}
    budgets = {src: [p.get("budget") for p in x.get("per_seed", []) if p.get("budget")] for src, x in r["sources"].items()}
    for src, x in r["sources"].items():
        t = THESIS_TABLE_4_2.get(src, ("", ""))
        rows.append([f"{src} ({x['label']})", _ms(x["mean_std"]["screen_px"], 1), _ms(x["mean_std"]["position_m"]),
                     t[0], t[1], fmt_budgets(budgets[src])])
    kc = r.get("keep_current")
    if kc:
        rows.append([f"{kc['label']} (baseline)", f"{kc['screen_px']:.1f}", f"{kc['position_m']:.3f}", "", "",
                     "(no training)"])
    out.append(_table(["training data", "screen position (px)", "relative camera position (m)",
                       "thesis px", "thesis m", "budget"], rows))
    if r.get("missing"):
        out.append(f"*{r['missing']}*")
    crow = []
    if kc:
        for src, x in r["sources"].items():
            same = all(p.get("k") == kc["k"] and p.get("min_window") == kc["min_window"] for p in x.get("per_seed", []))
            base = [kc.get("per_clip")] * len(src_clips[src] or [None]) if same and kc.get("per_clip") else None
            crow.append([f"{src} vs keep the current shot"]
                        + [fmt_compare(compare(src_clips[src], base, k)) for k in ("screen_px", "position_m")])
    s = r["sources"]
    cmp_pr = None
    if "professional" in s and "random" in s:
        cmp_pr = compare(src_clips["professional"], src_clips["random"], "screen_px")
        crow.append(["professional vs random"] + [fmt_compare(compare(src_clips["professional"], src_clips["random"], k))
                                                  for k in ("screen_px", "position_m")])
    if crow:
        out.append(_table(["comparison (relative to the second)", "screen position", "camera position"], crow))
    if "professional" in s and "random" in s:
        word = cmp_pr["verdict"] if cmp_pr else "not judged (no per-clip values)"
        prep = "than" if word in ("lower", "higher") else "from" if word == "not separable" else "against"
        out.append(f"**Here:** by the interval, professional-trained screen error is **{word}** {prep} "
                   "random-trained (thesis: lower, 11 vs 16 px; 0.33 vs 0.59 m).")
    flag = _flag_line(budgets)
    if flag:
        out.append(flag)
    out.append("**Gap:** synthetic professional / random clips instead of 200 gettyimages / YouTube videos; the "
               "thesis does not say at which resolution its pixels are counted.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


def section_planner(r: dict[str, Any], run_dir: Path) -> str:
    out = ["## ConvLSTM planner: M observed → N predicted frames (thesis §4.3)",
           f"Per-horizon-step errors on `{r['split']}` windows; flow EPE in cells per frame interval, keypoint "
           "errors as map MSE and peak distance (cells); copy-last-frame baseline on the same windows."]
    rows, crow, budgets = [], [], {}
    for name, c in r["choices"].items():
        if "skipped" in c:
            rows.append([f"M={c['m']}, N={c['n']}", "skipped: " + c["skipped"], "", "", "", "", ""])
            continue
        mo, cl = c["mean_over_steps"], c["copy_last_mean_over_steps"]
        per_step = ", ".join(f"{s['mean']:.3f}" for s in c["mean_std"]["flow_epe"])
        b = [u.get("budget") for u in c.get("checkpoints", []) if u.get("budget")]
        budgets[f"M={c['m']}, N={c['n']}"] = b
        rows.append([f"M={c['m']}, N={c['n']}", c["n_windows"], f"{mo['flow_epe']:.4f}", f"{cl['flow_epe']:.4f}",
                     f"{mo['keypoint_peak_cells']:.2f} / {cl['keypoint_peak_cells']:.2f}", per_step, fmt_budgets(b)])
        model, base = c.get("per_clip"), c.get("copy_last_per_clip")
        base = [base] * len(model) if model and base else None
        steps = []
        for i in range(int(c["n"])):
            def one_step(rec, k=i):  # the step's values only, as a per-clip record
                n = rec.get("n_flow_epe")
                return {"clip_ids": rec["clip_ids"], "n": [x[k] for x in n] if n else rec["n"],
                        "flow_epe": [v[k] for v in rec["flow_epe"]]}
            cs = compare([one_step(m) for m in model], [one_step(x) for x in base], "flow_epe") if base else None
            steps.append(cs["verdict"] if cs else "n/a")
        crow.append([f"M={c['m']}, N={c['n']}", fmt_compare(compare(model, base, "flow_epe")),
                     fmt_compare(compare(model, base, "keypoint_peak_cells")),
                     ", ".join(steps) if base else NO_CLIPS])
    out.append(_table(["choice", "windows", "flow EPE (model)", "flow EPE (copy-last)",
                       "kp peak error model / copy-last", "flow EPE per step", "budget"], rows))
    if crow:
        out.append("Model against copy-last (relative to copy-last's error):\n\n" + _table(
            ["choice", "flow EPE, mean over steps", "kp peak error, mean over steps", "flow EPE verdict per step"], crow))
    flag = _flag_line(budgets)
    if flag:
        out.append(flag)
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


def section_real(r: dict[str, Any], run_dir: Path) -> str:
    """Real clips named by the extractor trained on rendered clips (eval/real.py, issue #16)."""
    from mimicam.eval.real import against_guess_text

    f = lambda x: "n/a" if x is None else f"{x:.3f}"
    s, g, cm = r["single"], r["constant_guess"], r["confusion"]
    out = ["## Real clips: styles named by the extractor trained on rendered clips",
           f"{r['n_clips']} clips of `{r['dataset']}` against the human labels `{r['labels']}`; extractor "
           f"`{r['checkpoint']}`. A clip whose largest class probability is below {r['min_confidence']} is "
           "*uncertain* (not forced to its arg-max).",
           _table(["single-style clips", "accuracy", "right / clips"],
                  [["extractor, all clips (uncertain = wrong)", f(s["accuracy_all"]), f"{s['n_correct']} / {s['n']}"],
                   [f"extractor, confident clips only ({s['n_confident']}, {s['n_uncertain']} uncertain)",
                    f(s["accuracy_confident"]), f"{s['n_correct_confident']} / {s['n_confident']}"],
                   [f"best constant guess ({g['style']})", f(g["accuracy"]), f"{g['n_correct']} / {s['n']}"]]),
           *([f"Extractor − constant guess, accuracy: {against_guess_text(r['against_guess'])}."]
             if r.get("against_guess") else []),
           "Confusion (counts; rows = human label, columns = the extractor's call):\n\n"
           + _table(["human \\ call"] + cm["columns"], [[row] + c for row, c in zip(cm["rows"], cm["counts"])])]
    if r["other"]["n"]:
        o = r["other"]
        out.append(f"`other` clips (none of the five; right when uncertain or called other): {o.get('n_right', o['n_uncertain'])} "
                   f"of {o['n']} ({o['n_uncertain']} uncertain, {o.get('n_other', 0)} called other).")
    mixed = r.get("mixed", {}).get("clips", [])
    if mixed:
        out.append("Mixed clips (not in the accuracy): " + "; ".join(
            f"`{m['clip']}` ({m['label']}): whole clip {m['call']}, segmentation finds "
            f"{'+'.join(m['segment_styles']) or 'nothing'} ({m['n_found']} of {m['n_styles']} styles)" for m in mixed))
    rows = [[c["clip"], c["label"] or "—", c["call"], f"{c['top'] or '—'} {f(c['confidence'])}",
             "" if c.get("correct") is None else "yes" if c["correct"] else "no", c.get("note", "")]
            for c in r["per_clip"]]
    out.append("<details><summary>per-clip calls</summary>\n\n"
               + _table(["clip", "human label", "call", "arg-max (p)", "right", "note"], rows) + "\n\n</details>")
    if r.get("unlabelled_clips"):
        out.append("Clips without a label (classified, not scored): "
                   + ", ".join(f"`{c}`" for c in r["unlabelled_clips"]) + ".")
    if r.get("labels_without_clip"):
        why = r.get("labels_without_clip_why", {})
        out.append("Labels without a clip in the dataset: " + "; ".join(
            f"`{c}` ({why.get(c, 'not in the dataset')})" for c in r["labels_without_clip"]) + ".")
    b = r.get("build") or {}
    if b.get("error"):
        out.append(f"Build summary `{b.get('path')}`: {b['error']}.")
    elif b:
        out.append(f"The builder kept {b.get('n_built')} of {b.get('n_clips')} clips ({b.get('n_rejected')} rejected, "
                   f"{b.get('n_errors')} errors; `{b.get('path')}`)" + "".join(
                       f"; `{k}` {v['status']} at {v['stage']}: {v['reason']}" for k, v in b.get("clips", {}).items())
                   + ".")
    out.append("**Gap:** the thesis reports no real-clip accuracy of this kind; the constant guess is the yardstick.")
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


def section_curves(r: dict[str, Any], run_dir: Path) -> str:
    """Learning curves vs training step (eval/curves.py): where each run's best validation value fell."""
    out = ["## Learning curves (validation metric and training loss vs step)",
           "From the history in each run's training state. A best value at the last step: more steps may still "
           "help (the budget limits it); a best long before it: more steps will not."]
    rows = []
    for recipe, curves in r.get("recipes", {}).items():
        for label, c in curves.items():
            if "steps" not in c:
                rows.append([recipe, label, "—", "—", "—", "—", c.get("note", "")])
                continue
            rows.append([recipe, label, c["monitor"], f"{c['first']:.4g}", f"{c['best']:.4g} at step {c['best_step']}",
                         f"{c['last']:.4g} at step {c['last_step']}", ""])
    out.append(_table(["recipe", "run", "validation metric", "first", "best", "last", "note"], rows))
    data_rows = [[recipe, name, d["monitor"], ", ".join(f"{n}: {b:.4g}" for n, b in zip(d["clips"], d["best"])),
                  ", ".join(str(s) for s in d["steps"])]
                 for recipe, lines in r.get("data", {}).items() for name, d in lines.items()]
    if data_rows:
        out.append("Against the number of training clips (`recipe.data.max_train_clips`; each run's best "
                   "validation value; the steps say each run's budget):")
        out.append(_table(["recipe", "variant", "validation metric", "clips: best", "steps"], data_rows))
    out.append(_images(run_dir, r.get("plots", {})))
    return "\n\n".join(out)


SECTIONS = {"style": section_style, "motion": section_motion, "heldout": section_heldout,
            "viewpoint": section_viewpoint, "planner": section_planner, "flight": section_flight,
            "real": section_real, "curves": section_curves}


def write_report(run_dir: str | Path, title: str = "Mimicam evaluation") -> Path:
    """Build `<run_dir>/report.md` from every `<run_dir>/<task>/metrics.json` (and the list of runs the
    evaluation did not find, `missing_runs.md`); returns its path."""
    run_dir = Path(run_dir)
    parts = [f"# {title}", f"Run folder: `{run_dir}`. Recording(s): "
             + (", ".join(f"`{p.name}`" for p in sorted(run_dir.glob("*.rrd"))) or "none"), INTERVALS]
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
