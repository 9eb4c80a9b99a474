"""Real-clip evaluation (issue #16): does the style extractor trained on rendered clips name the filming
style a person gives real aerial clips?

`mimicam-eval task=real dataset.root=<built real dataset> labels=<csv of clip,style>` classifies every
clip of the dataset (the whole clip, snippets of 8 frames, stride 4, as `task=style` does) with the
style extractor: `tasks.real.style_ckpt` (or top-level `style_ckpt`: a checkpoint folder or training
root, its `last` checkpoint), else the run found under `ckpt` by identity (variant fg_bg_att, no held-out
styles, lowest seed). Nothing is trained.

Labels (`/work/shared/data/real/styles.csv` is one): a csv with the header `clip,style`, one clip a line;
the style is one of the five names, `other` (none of the five) or `a+b` (a mixed clip). Blank lines and
lines starting with `#` are skipped; a bad line is an error naming the file and the line. A clip id is
matched as written, else as the builder spells folder names (`safe_clip_id`).

Honesty rules: a clip whose largest class probability is below `min_confidence` is reported
`uncertain`, not forced to its arg-max. Accuracy over the single-style clips is given twice: over the
confident clips (with their count) and over all of them (uncertain = wrong), next to the best constant
guess (always the most frequent human label). `other` clips are right when uncertain or, by an extractor
trained with the class of no style (`recipe.data.other_roots`), called `other`, and are reported apart;
mixed clips are reported apart (whole-clip call, and the styles a sliding-window segmentation finds,
eval/style.py `segment_clip`). Clips without a label, labels without a clip and the clips the builder
rejected (its `build_summary.json` next to the dataset) are listed, never fatal.

Writes `<run>/real/metrics.json`, `<run>/real/predictions.csv` (every clip: label, call, confidence,
the class probabilities) and `<run>/real/confusion.png` (counts: rows = human label, columns = call).
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mimicam.datasets.geometry import OTHER, STYLE_CLASSES, STYLE_NAMES
from mimicam.eval.metrics import bootstrap_compare

UNCERTAIN = "uncertain"
ROWS = list(STYLE_NAMES) + [OTHER]            # confusion rows: the human label
COLUMNS = list(STYLE_CLASSES) + [UNCERTAIN]   # confusion columns: the extractor's call (`other`: a 6-way extractor's)
STYLE_VARIANT = "fg_bg_att"
KEYS = ["observation.fg", "observation.bg_motion"]


def _error(msg: str):
    from mimicam.eval.runs import EvalError

    return EvalError(msg)


# -- labels ----------------------------------------------------------------------------------------
def read_labels(path: str | Path) -> dict[str, dict[str, Any]]:
    """{clip: {"label", "styles" (names; [] for other), "kind": single | other | mixed, "line"}} of a
    `clip,style` csv; a bad line raises EvalError naming the file and the line."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise _error(f"labels file {path} not found (expected a csv with the header `clip,style`)")
    out: dict[str, dict[str, Any]] = {}
    header_seen = False
    with path.open(newline="") as f:
        for lineno, row in enumerate(csv.reader(f), start=1):
            cells = [c.strip() for c in row]
            if not any(cells) or cells[0].startswith("#"):
                continue
            where = f"{path}:{lineno}"
            if not header_seen:
                header_seen = True
                if [c.lower() for c in cells] == ["clip", "style"]:
                    continue
            if len(cells) != 2:
                raise _error(f"{where}: expected 2 columns `clip,style`, got {len(cells)}: {','.join(row)!r}")
            clip, label = cells[0], cells[1].lower()
            if not clip or not label:
                raise _error(f"{where}: empty {'clip' if not clip else 'style'} in {','.join(row)!r}")
            if clip in out:
                raise _error(f"{where}: clip {clip!r} is labelled twice (first on line {out[clip]['line']})")
            if label == OTHER:
                styles, kind = [], "other"
            else:
                styles = [s.strip() for s in label.split("+")]
                bad = [s for s in styles if s not in STYLE_NAMES]
                if bad:
                    raise _error(f"{where}: unknown style {bad[0]!r} for clip {clip!r}; known: "
                                 f"{', '.join(STYLE_NAMES)}, {OTHER} (none of the five) or a+b (mixed)")
                if len(set(styles)) != len(styles):
                    raise _error(f"{where}: style {label!r} of clip {clip!r} repeats a style")
                kind = "single" if len(styles) == 1 else "mixed"
            out[clip] = {"label": "+".join(styles) if styles else OTHER, "styles": styles, "kind": kind,
                         "line": lineno}
    if not out:
        raise _error(f"labels file {path} holds no labels (expected lines `clip,style` after the header)")
    return out


def match_labels(clip_ids: Sequence[str], labels: dict[str, dict[str, Any]]) -> tuple[dict[str, str], list[str]]:
    """({dataset clip id: labels key}, [labels keys without a clip]); a key matches as written, else
    as the builder spells a folder name (`safe_clip_id`)."""
    from mimicam.datasets.sources import safe_clip_id

    ids = set(clip_ids)
    matched, unmatched = {}, []
    for key in labels:
        cid = key if key in ids else safe_clip_id(key) if safe_clip_id(key) in ids else None
        if cid is None or cid in matched:
            unmatched.append(key)
        else:
            matched[cid] = key
    return matched, unmatched


def build_rejections(dataset_root: str | Path) -> dict[str, Any] | None:
    """The clips the builder did not keep, from `build_summary.json` beside (or in) the dataset:
    {"n_clips", "n_built", "n_rejected", "n_errors", "clips": {clip: {status, stage, reason}}}; None
    when there is no summary."""
    root = Path(dataset_root)
    for p in (root.parent / "build_summary.json", root / "build_summary.json"):
        if p.is_file():
            try:
                s = json.loads(p.read_text())
            except (OSError, json.JSONDecodeError) as e:
                return {"path": str(p), "error": f"unreadable: {e}", "clips": {}}
            bad = {r["clip_id"]: {"status": r.get("status"), "stage": r.get("stage"), "reason": r.get("reason", "")}
                   for r in s.get("clips", []) if r.get("status") != "built"}
            return {"path": str(p), "n_clips": s.get("n_clips"), "n_built": s.get("n_built"),
                    "n_rejected": s.get("n_rejected"), "n_errors": s.get("n_errors"), "clips": bad}
    return None


# -- classification --------------------------------------------------------------------------------
def call_of(probabilities: Sequence[float] | None, min_confidence: float) -> tuple[str, str | None, float | None]:
    """(call, arg-max style, its probability): the call is `uncertain` when the largest probability is
    below `min_confidence` (or there are none / they are not finite)."""
    if probabilities is None:
        return UNCERTAIN, None, None
    p = np.asarray(probabilities, np.float64)
    if not np.isfinite(p).all():
        return UNCERTAIN, None, None
    k = int(p.argmax())
    conf = float(p[k])
    return (STYLE_CLASSES[k] if conf >= min_confidence else UNCERTAIN), STYLE_CLASSES[k], conf


def classify(model, episodes, min_confidence: float) -> list[dict[str, Any]]:
    """Per clip: {"clip", "frames", "snippets", "probabilities" {style: p} | None, "top", "confidence",
    "call", "note"}; a clip shorter than one snippet is `uncertain` with a note."""
    from mimicam.datasets import windows as W
    from mimicam.eval.style import predict_snippet_sets
    from mimicam.models.style_extractor import SNIPPET_LENGTH

    ok = [e for e in episodes if e.length >= SNIPPET_LENGTH]
    items = [W.fg_bg_snippets(e) for e in ok]
    probs = predict_snippet_sets(model, items)["probabilities"] if items else np.zeros((0, len(STYLE_CLASSES)))
    by_id = {e.clip_id: (p, len(it[0])) for e, p, it in zip(ok, probs, items)}
    out = []
    for e in episodes:
        p, n_snip = by_id.get(e.clip_id, (None, 0))
        call, top, conf = call_of(p, min_confidence)
        note = "" if p is not None else f"shorter than one snippet ({e.length} < {SNIPPET_LENGTH} frames)"
        if p is not None and top is None:
            note = "non-finite probabilities (features with NaN?)"
        out.append({"clip": e.clip_id, "frames": int(e.length), "snippets": int(n_snip),
                    "probabilities": None if p is None else {n: float(v) for n, v in zip(STYLE_CLASSES, p)},
                    "top": top, "confidence": conf, "call": call, "note": note})
    return out


# -- scoring (pure: per-clip calls + labels in, numbers out) -----------------------------------------
def confusion(pairs: Sequence[tuple[str, str]]) -> list[list[int]]:
    """Counts (len(ROWS), len(COLUMNS)) of (human label, call) pairs: rows = ROWS, columns = COLUMNS."""
    cm = np.zeros((len(ROWS), len(COLUMNS)), np.int64)
    for label, call in pairs:
        cm[ROWS.index(label), COLUMNS.index(call)] += 1
    return cm.tolist()


def score(per_clip: Sequence[dict[str, Any]], labels: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Scores of the per-clip calls (`classify`) against the labels (`read_labels`): single-style
    accuracy over all clips and over the confident ones, the best constant guess, the confusion matrix
    (single-style and `other` clips), the `other` and mixed clips apart, and the unmatched lists."""
    matched, unmatched = match_labels([c["clip"] for c in per_clip], labels)
    for c in per_clip:
        lab = labels[matched[c["clip"]]] if c["clip"] in matched else None
        c["label"] = lab["label"] if lab else ""
        c["kind"] = lab["kind"] if lab else "unlabelled"
        c["correct"] = (None if lab is None or lab["kind"] == "mixed"
                        else c["call"] in (UNCERTAIN, OTHER) if lab["kind"] == "other" else c["call"] == lab["label"])
    single = [c for c in per_clip if c["kind"] == "single"]
    confident = [c for c in single if c["call"] != UNCERTAIN]
    n_right = sum(c["correct"] for c in single)
    counts = Counter(c["label"] for c in single)
    guess = max(STYLE_NAMES, key=lambda s: (counts[s], -STYLE_NAMES.index(s))) if single else None
    other = [c for c in per_clip if c["kind"] == "other"]
    return {
        "n_clips": len(per_clip),
        "single": {"n": len(single), "n_correct": int(n_right), "n_confident": len(confident),
                   "n_uncertain": len(single) - len(confident),
                   "accuracy_all": n_right / len(single) if single else None,
                   "accuracy_confident": (sum(c["correct"] for c in confident) / len(confident)
                                          if confident else None),
                   "n_correct_confident": int(sum(c["correct"] for c in confident))},
        "constant_guess": {"style": guess, "n_correct": counts[guess] if guess else 0,
                           "accuracy": counts[guess] / len(single) if single else None},
        # paired over the single-style clips: is the extractor's accuracy beyond the guess's, or noise?
        "against_guess": bootstrap_compare([float(c["correct"]) for c in single],
                                           [float(c["label"] == guess) for c in single],
                                           [c["clip"] for c in single]) if single else None,
        "label_counts": dict(counts),
        "confusion": {"rows": ROWS, "columns": COLUMNS,
                      "counts": confusion([(c["label"], c["call"]) for c in single + other])},
        "other": {"n": len(other), "n_uncertain": sum(c["call"] == UNCERTAIN for c in other),
                  "n_other": sum(c["call"] == OTHER for c in other),
                  "n_right": sum(c["correct"] for c in other),
                  "clips": [{"clip": c["clip"], "call": c["call"], "top": c["top"], "confidence": c["confidence"]}
                            for c in other]},
        "unlabelled_clips": sorted(c["clip"] for c in per_clip if c["kind"] == "unlabelled"),
        "labels_without_clip": unmatched,
    }


# -- the task ------------------------------------------------------------------------------------
def find_style(ckpt_root: str | None) -> str | None:
    """The checkpoint root of the style extractor to use: fg_bg_att, no held-out style, lowest seed."""
    from mimicam.eval.runs import plain_runs

    found = plain_runs(ckpt_root, "style", STYLE_VARIANT)
    return str(found[0]["path"]) if found else None


def _missing_style(ckpt_root: str | None, train_dataset: dict) -> Exception:
    from mimicam.eval.runs import RunIndex, RunSpec

    index = RunIndex(ckpt_root, train_dataset)
    index.record_missing(RunSpec("style", STYLE_VARIANT, 0))
    return index.error("real")


def confusion_plot(counts: Sequence[Sequence[int]], title: str = ""):
    """The count matrix (rows = human label, columns = call) with the counts written in."""
    from mimicam.eval.plots import plt  # the Agg backend

    cm = np.asarray(counts, np.float64)
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    ax.imshow(cm, cmap="Blues", vmin=0, vmax=max(cm.max(), 1))
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            ax.text(j, i, f"{int(cm[i, j])}", ha="center", va="center", fontsize=8,
                    color="white" if cm[i, j] > cm.max() / 2 and cm[i, j] > 0 else "black")
    ax.set_xticks(range(len(COLUMNS)), COLUMNS, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(ROWS)), ROWS, fontsize=8)
    ax.set_xlabel("extractor's call", fontsize=9)
    ax.set_ylabel("human label", fontsize=9)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def against_guess_text(c: dict[str, Any]) -> str:
    """The paired comparison with the constant guess in words (95 % bootstrap over the clips)."""
    return (f"{c['diff']:+.3f} [{c['ci'][0]:+.3f}, {c['ci'][1]:+.3f}] (95 % bootstrap over the {c['n_clips']} "
            f"single-style clips), {c['verdict']}")


def summary_text(r: dict[str, Any]) -> str:
    """The printed summary: the confusion matrix and the accuracies."""
    s, g, cm = r["single"], r["constant_guess"], r["confusion"]
    w = max(len(x) for x in ROWS + COLUMNS)
    lines = [f"[eval] real: {r['n_clips']} clips, {s['n']} single-style labelled, {r['other']['n']} other, "
             f"{len(r['mixed']['clips'])} mixed, {len(r['unlabelled_clips'])} unlabelled "
             f"(min_confidence {r['min_confidence']})",
             "human \\ call".ljust(w) + " " + " ".join(c[:11].rjust(11) for c in COLUMNS)]
    lines += [row.ljust(w) + " " + " ".join(str(v).rjust(11) for v in counts)
              for row, counts in zip(cm["rows"], cm["counts"])]
    lines.append(f"accuracy over all {s['n']} single-style clips (uncertain = wrong): {_fmt(s['accuracy_all'])} "
                 f"({s['n_correct']}/{s['n']}); over the {s['n_confident']} confident ones: "
                 f"{_fmt(s['accuracy_confident'])}; best constant guess {g['style']!r}: {_fmt(g['accuracy'])} "
                 f"({g['n_correct']}/{s['n']})")
    if r.get("against_guess"):
        lines.append(f"extractor - constant guess: {against_guess_text(r['against_guess'])}")
    if r["other"]["n"]:
        o = r["other"]
        lines.append(f"other clips called uncertain or other (right): {o['n_right']}/{o['n']} "
                     f"({o['n_uncertain']} uncertain, {o['n_other']} other)")
    for m in r["mixed"]["clips"]:
        lines.append(f"mixed {m['clip']} ({m['label']}): whole clip {m['call']}, segments "
                     f"{'+'.join(m['segment_styles']) or '-'}, both found: {m['found_all']}")
    if r["unlabelled_clips"]:
        lines.append(f"clips without a label (not scored): {', '.join(r['unlabelled_clips'])}")
    if r["labels_without_clip"]:
        lines.append("labels without a clip: " + "; ".join(
            f"{k} ({r['labels_without_clip_why'].get(k, 'not in the dataset')})" for k in r["labels_without_clip"]))
    b = r.get("build")
    if b and not b.get("error"):
        lines.append(f"builder kept {b.get('n_built')} of {b.get('n_clips')} clips ({b.get('n_rejected')} rejected, "
                     f"{b.get('n_errors')} errors; {b['path']})" + "".join(
                         f"\n  {k}: {v['status']} at {v['stage']}: {v['reason']}" for k, v in b["clips"].items()))
    return "\n".join(lines)


def run(*, run_dir: str | Path, log, dataset: dict, size=None, ckpt_root: str | None = None,
        labels: str | None = None, style_ckpt: str | None = None, min_confidence: float = 0.6,
        root: str | None = None, repo_id: str | None = None, segmentation: dict | None = None,
        train_dataset: dict | None = None) -> dict[str, Any]:
    """Task `real` (module docstring): classify every clip of the real dataset (`root`, default
    `dataset.root`) and score the calls against the `labels` csv; returns what metrics.json holds."""
    from mimicam.core import checkpoint as ck
    from mimicam.core.jsonio import json_default
    from mimicam.core.runs import read_run
    from mimicam.datasets import windows as W
    from mimicam.datasets.sources import safe_clip_id
    from mimicam.eval import plots as P
    from mimicam.eval.style import segment_clip

    if not labels:
        raise _error("task real needs a labels csv: labels=<csv of clip,style> (e.g. "
                     "/work/shared/data/real/styles.csv for the dev clips)")
    min_confidence = float(min_confidence)
    if not min_confidence >= 0.0:  # above 1: every clip is uncertain
        raise _error(f"tasks.real.min_confidence={min_confidence}: expected a probability (0..1)")
    label_map = read_labels(labels)
    root = str(root or dataset["root"])
    repo_id = str(repo_id or dataset.get("repo_id") or "mimicam/real")
    if style_ckpt is None:
        style_ckpt = find_style(ckpt_root)
        if style_ckpt is None:
            raise _missing_style(ckpt_root, dict(train_dataset or dataset))
    elif Path(style_ckpt).suffix == ".pt":
        raise _error(f"tasks.real.style_ckpt={style_ckpt}: give the checkpoint (folder or training root), "
                     "not an exported .pt")
    model = ck.load_model(style_ckpt)
    episodes = W.load_episodes(Path(root), repo_id, keys=KEYS)
    per_clip = classify(model, episodes, min_confidence)
    result = score(per_clip, label_map)
    by_clip = {e.clip_id: e for e in episodes}
    mixed = []
    for c in per_clip:
        if c["kind"] != "mixed":
            continue
        want = c["label"].split("+")
        seg_styles: list[str] = []
        if c["probabilities"] is not None:
            seg = segment_clip(model, by_clip[c["clip"]], **dict(segmentation or {}))
            seg_styles = list(dict.fromkeys(STYLE_CLASSES[s] for _, _, s in seg["segments"]))
        mixed.append({"clip": c["clip"], "label": c["label"], "call": c["call"], "top": c["top"],
                      "confidence": c["confidence"], "segment_styles": seg_styles,
                      "found_all": set(want) <= set(seg_styles),
                      "n_found": len(set(want) & set(seg_styles)), "n_styles": len(want)})
    result["mixed"] = {"clips": mixed, "n": len(mixed), "n_found_all": sum(m["found_all"] for m in mixed)}
    build = build_rejections(root)
    why = {}
    for k in result["labels_without_clip"]:
        b = (build or {}).get("clips", {}).get(k) or (build or {}).get("clips", {}).get(safe_clip_id(k))
        why[k] = (f"{b['status']} by the builder at {b['stage']}: {b['reason']}" if b
                  else "not in the dataset")
    result.update({"dataset": root, "labels": str(Path(labels).expanduser()), "min_confidence": min_confidence,
                   "checkpoint": str(ck.resolve_checkpoint(style_ckpt)), "style_run": read_run(style_ckpt),
                   "build": build, "labels_without_clip_why": why, "per_clip": per_clip, "plots": {}})
    out_dir = Path(run_dir) / "real"
    out_dir.mkdir(parents=True, exist_ok=True)
    s = result["single"]
    fig = confusion_plot(result["confusion"]["counts"],
                         title=f"real clips: acc {_fmt(s['accuracy_all'])} all, {_fmt(s['accuracy_confident'])} over "
                               f"{s['n_confident']} confident (p ≥ {min_confidence:g})")
    fig.savefig(out_dir / "confusion.png", dpi=110, bbox_inches="tight")
    if log is not None:
        log.log_plot("real/confusion", fig, save_png=False)
        if s["accuracy_all"] is not None:
            log.log_scalar("eval/real/accuracy_all", s["accuracy_all"])
    P.close(fig)
    result["plots"]["confusion"] = "real/confusion.png"
    _write_predictions(out_dir / "predictions.csv", per_clip)
    result["predictions"] = "real/predictions.csv"
    (out_dir / "metrics.json").write_text(json.dumps(result, indent=2, default=json_default))
    print(summary_text(result))
    return result


def _write_predictions(path: Path, per_clip: Sequence[dict[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["clip", "label", "call", "top", "confidence"] + [f"p_{n}" for n in STYLE_CLASSES] + ["note"])
        for c in per_clip:
            p = c["probabilities"] or {}
            w.writerow([c["clip"], c["label"], c["call"], c["top"] or "",
                        "" if c["confidence"] is None else f"{c['confidence']:.4f}"]
                       + [f"{p[n]:.4f}" if n in p else "" for n in STYLE_CLASSES] + [c["note"]])
