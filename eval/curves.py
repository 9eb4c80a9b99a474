"""Learning curves (issue #15): every run under the checkpoint root, its validation metric and training
loss against the training step, read from the history its training state keeps (train/loop.py); nothing
is trained. One panel per recipe, a line per run; the table says where each run's best validation value
fell (a best at the last step: the budget, not the method, may be what limits it).

Against the number of training clips: runs of one recipe and variant (same held-out styles) trained on
different numbers of clips (`recipe.data.max_train_clips`, recorded as `train_clips` in the run block)
give one line of best validation value vs clips, a point per run (seeds side by side). A line still
falling at the most clips: more data would help; flat: the method or the budget limits it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from mimicam.core import checkpoint as ck
from mimicam.core.jsonio import json_default
from mimicam.eval import runs


def run_label(r: dict[str, Any], root: str | Path) -> str:
    """A found run (eval.runs.find_runs) by its checkpoint root relative to `root`: unique, where the
    identity is not (the viewpoint's professional and random runs, the planner's M / N)."""
    p = Path(r["path"])
    try:
        return str(p.resolve().relative_to(Path(root).resolve()))
    except ValueError:
        return str(p)


def run_curve(r: dict[str, Any]) -> dict[str, Any]:
    """{"monitor", "mode", "steps", "values" (the monitored validation metric), "train_loss", "best_step",
    "last_step"} of one found run; {"note": why} when its checkpoint keeps no history (trained before it)."""
    try:
        history = ck.load_training_state(r["ckpt"]).get("history") or []
    except ck.CheckpointError as e:
        return {"note": str(e)}
    if not history:
        return {"note": "no history in its training state (trained before learning curves were kept)"}
    train_cfg = (r.get("config") or {}).get("train") or {}
    monitor, mode = str(train_cfg.get("monitor", "val/loss")), str(train_cfg.get("monitor_mode", "min"))
    key = monitor if monitor in history[-1] else "val/loss"
    steps = [int(h["step"]) for h in history]
    values = [float(h.get(key, np.nan)) for h in history]
    pick = np.nanargmin if mode == "min" else np.nanargmax
    best = int(pick(values)) if np.isfinite(values).any() else len(values) - 1
    return {"monitor": key, "mode": mode, "steps": steps, "values": values,
            "train_loss": [float(h.get("train_loss", np.nan)) for h in history],
            "best_step": steps[best], "best": values[best], "first": values[0], "last": values[-1],
            "last_step": steps[-1]}


def _plot(recipe: str, curves: dict[str, dict[str, Any]]):
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 3.8))
    for label, c in curves.items():
        line, = ax.plot(c["steps"], c["values"], marker=".", label=label)
        bx.plot(c["steps"], c["train_loss"], color=line.get_color(), label=label)
    monitor = next(iter(curves.values()))["monitor"]
    v = np.array([x for c in curves.values() for x in c["values"]], float)
    v = v[np.isfinite(v)]
    wide = len(v) and v.min() > 0 and v.max() > 5 * v.min()  # one run far above the others (the literal network)
    ax.set(xlabel="training step", ylabel=monitor, title=f"{recipe}: validation", yscale="log" if wide else "linear")
    bx.set(xlabel="training step", ylabel="training loss (mean since the last validation)", title=f"{recipe}: training",
           yscale="log")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def data_curves(found: list[dict[str, Any]], curves: dict[str, dict[str, dict[str, Any]]], root) -> dict[str, Any]:
    """{recipe: {variant (+ held-out styles): {"clips", "best", "steps", "runs", "monitor"}}} over the runs
    that record `train_clips`, where one recipe and variant has at least two clip counts; `curves`: recipe ->
    run label -> `run_curve`."""
    groups: dict[tuple, list[tuple[int, dict[str, Any], str]]] = {}
    for r in found:
        n = r["run"].get("train_clips")
        c = curves.get(r["recipe"], {}).get(run_label(r, root), {})
        if n is None or "steps" not in c:
            continue
        held = r["run"].get("heldout_styles") or []
        name = str(r["run"].get("variant")) + (f" (held out {held})" if held else "")
        groups.setdefault((r["recipe"], name, c["monitor"]), []).append((int(n), c, run_label(r, root)))
    out: dict[str, Any] = {}
    for (recipe, name, monitor), pts in sorted(groups.items()):
        if len({n for n, _, _ in pts}) < 2:
            continue
        pts.sort(key=lambda x: (x[0], x[2]))
        out.setdefault(recipe, {})[name] = {"monitor": monitor, "clips": [n for n, _, _ in pts],
                                            "best": [c["best"] for _, c, _ in pts],
                                            "steps": [c["last_step"] for _, c, _ in pts],
                                            "runs": [lab for _, _, lab in pts]}
    return out


def _plot_data(recipe: str, lines: dict[str, dict[str, Any]]):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for name, d in lines.items():
        x, y = np.array(d["clips"], float), np.array(d["best"], float)
        xs = np.unique(x)
        line, = ax.plot(xs, [np.mean(y[x == v]) for v in xs], marker="o", label=name)
        ax.scatter(x, y, color=line.get_color(), s=12, alpha=0.6)
    monitor = next(iter(lines.values()))["monitor"]
    ax.set(xscale="log", xlabel="training clips", ylabel=f"best {monitor}",
           title=f"{recipe}: best validation vs training clips (dots: runs, line: their mean)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def run(*, run_dir: str | Path, log, dataset: dict | None = None, size=None, ckpt_root: str | None = None
        ) -> dict[str, Any]:
    """Task `curves`: `<run>/curves/metrics.json` ({"recipes": {recipe: {run label: curve}}, "plots"}) and
    one plot per recipe (`log.log_plot`); dataset and size are the common task arguments, unused."""
    from mimicam.eval import plots as P

    out_dir = Path(run_dir) / "curves"
    out_dir.mkdir(parents=True, exist_ok=True)
    found = runs.find_runs(ckpt_root)
    if not found:
        raise runs.EvalError(f"no training runs under ckpt={ckpt_root}: nothing to draw learning curves of")
    result: dict[str, Any] = {"recipes": {}, "plots": {}}
    for r in found:
        result["recipes"].setdefault(r["recipe"], {})[run_label(r, ckpt_root)] = run_curve(r) | {"path": r["path"]}
    for recipe, curves in result["recipes"].items():
        drawn = {k: c for k, c in curves.items() if "steps" in c}
        if drawn:
            fig = _plot(recipe, drawn)
            path = log.log_plot(f"curves/{recipe}", fig)
            P.close(fig)
            result["plots"][recipe] = str(Path(path).relative_to(log.run_dir))
    result["data"] = data_curves(found, result["recipes"], ckpt_root)
    for recipe, lines in result["data"].items():
        fig = _plot_data(recipe, lines)
        path = log.log_plot(f"curves/{recipe}_clips", fig)
        P.close(fig)
        result["plots"][f"{recipe} vs clips"] = str(Path(path).relative_to(log.run_dir))
    (out_dir / "metrics.json").write_text(json.dumps(result, indent=1, default=json_default))
    return result
