"""Closed-loop simulated field test (issue #7; thesis §4.4.3, Figs. 4.18-4.21): `mimicam-eval task=flight`.

For every demo (one synthetic clip per style, plus mixed-style clips) a NEW scene is made (another
seed: other world, subject, clothes and motion; eval/flight/scene.py). Each policy flies it
(eval/flight/fly.py: the learned `proposed` / `duan` from exported models, eval/flight/models.py; the
`follow` and `best-view` baselines; the scripted `expert`) and is scored against the demo
(eval/flight/score.py).

Outputs under `<run>/flight/`: metrics.json, table.md, `<demo>.mp4` (demo | each policy), plots.
The 3D paths of subject, demo camera (aligned to the new subject's start) and flown cameras go to the
run's rerun recording.

The imitation score (issue #17; eval/flight/score.py `imitation`): each flight's style success (the
geometric test of the demo's style, datasets/synthetic/style_tests.py), subject-frame path error and
lost fraction relative to the demo's, plus the learned judge when a style extractor is at hand (the
learned policies' exported extractor, else `style_ckpt`). A mixed demo is judged per segment: a policy
on the demo's labelled segments at the same relative progress (what it was told to imitate), the
expert on its own scene's labelled segments (the scripted camera switches there). `calibrate` flies the
baselines over several seeds and reports their pass rates.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from mimicam.core.jsonio import json_default
from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.datasets.synthetic.style_tests import thresholds_dict
from mimicam.datasets.synthetic.styles import subject_ref
from mimicam.eval.flight.fly import ALL_POLICIES, CHAIN, LEARNED, decision_stride, fly, make_policy
from mimicam.eval.flight.models import resolve_models
from mimicam.eval.flight.parallel import map_jobs
from mimicam.eval.flight.scene import aligned_demo_path, demo_and_flight, demo_segments_gt, scene_spec
from mimicam.eval.flight.score import (
    compare_policies,
    imitation,
    judge_clip,
    judge_scores,
    judged_segments,
    load_judge,
    open_loop_errors,
    score,
    style_success_by_style,
    subject_path,
    summarise,
)
from mimicam.eval.flight.sim import FlightError, FlightRecord
from mimicam.eval.flight.video import write_side_by_side


def segment_demo(style_ckpt: str, demo_rec: FlightRecord, styles: Sequence[str]) -> dict[str, Any]:
    """Segments of a mixed demo from the style extractor checkpoint (eval/style.py `segment_clip`):
    {"segments": [(start, end)] in sampled frames, "labels": [style names]}."""
    from mimicam.core import checkpoint as ck
    from mimicam.datasets.windows import Episode
    from mimicam.eval.style import segment_clip

    model = ck.load_model(style_ckpt)
    fg = np.asarray(demo_rec.fg, np.float32)
    data = {"observation.fg": fg, "observation.bg_motion": np.asarray(demo_rec.bg_motion, np.float32),
            "style": np.full(len(fg), -1, np.int64)}
    seg = segment_clip(model, Episode(0, "demo", "test", list(styles), data))
    return {"segments": [(int(a), int(b)) for a, b, _ in seg["segments"]],
            "labels": [STYLE_NAMES[int(c)] for _, _, c in seg["segments"]]}


def run(*, run_dir: str | Path, log=None, dataset: dict | None = None, size=None, ckpt_root: str | None = None,
        styles: Sequence[str] = STYLE_NAMES, mixed: Sequence[Sequence[str]] = (("follow", "orbiting"),),
        policies: Sequence[str] = ALL_POLICIES, style_ckpt: str | None = None, motion_ckpt: str | None = None,
        duan_ckpt: str | None = None, dagger_ckpt: str | None = None, literal_ckpt: str | None = None,
        seconds: float = 12.0, mixed_seconds: float = 4.0,
        width: int = 640, height: int = 480, fps: float = 12.0, dataset_fps: float = 4.0, seed: int = 0,
        perception: dict | None = None, follow: dict | None = None, best_view: dict | None = None,
        subject_speed_max: float | None = 1.4, onboard: dict | None = None, repeats: int = 1, video: bool = True,
        progress: bool = True, workers: int = 1, demo_segments: str = "found",
        scene: dict | None = None) -> dict[str, Any]:
    """Task `flight`: fly every demo with every policy; writes `<run>/flight/` and returns the metrics.
    `dataset` / `size` (passed to every eval task) are not used: the scenes are made from
    configs/dataset/synthetic.yaml, the models come from the given paths or `ckpt_root`. `onboard` None:
    the thesis' size-only camera-motion estimation (the config's `onboard` is what the task flies).
    `workers` > 1: demos flown in that many processes (one torch thread each), the same numbers.
    `demo_segments`: where a mixed demo's style changes for the learned policies: "found" by the style
    extractor's segmentation of the demo (what a user's clip gets), "gt" the demo scene's labelled
    segments (a yardstick: the policy with a perfect segmentation). `scene`: overrides of
    configs/dataset/synthetic.yaml for the demo and flight scenes (e.g. {motions: {bvh_fraction: 0}})."""
    if demo_segments not in DEMO_SEGMENTS:
        raise FlightError(f"demo_segments must be one of {DEMO_SEGMENTS}, got {demo_segments!r}")
    run_dir = Path(run_dir)
    out_dir = run_dir / "flight"
    out_dir.mkdir(parents=True, exist_ok=True)
    stride = decision_stride(fps, dataset_fps)
    dt = stride / fps
    unknown = [p for p in policies if p not in ALL_POLICIES]
    if unknown:
        raise FlightError(f"unknown policies {unknown}; known: {', '.join(ALL_POLICIES)}")
    spec = scene_spec(scene)
    radius = spec.limits.safety_distance
    models = {}
    if any(p in CHAIN for p in policies):
        models = resolve_models(style_ckpt, motion_ckpt, duan_ckpt, ckpt_root=ckpt_root,
                                export_dir=out_dir / "export", dataset=dataset, dagger_ckpt=dagger_ckpt,
                                literal_ckpt=literal_ckpt,
                                policies=tuple(p for p in policies if p in CHAIN))
        for p in policies:
            if p in CHAIN and isinstance(models.get(p), str):
                print(f"[flight] {p} skipped: {models[p]}", file=sys.stderr)
    judge, judge_info = _judge(models, style_ckpt)
    if judge is not None:  # this process flies with the one already loaded
        _JUDGES[str(judge_info["extractor"])] = judge
    if int(repeats) < 1:
        raise FlightError(f"repeats must be >= 1 (demos per style and per mixed combination), got {repeats}")
    # repetition r > 0 of a demo: new demo and flight scenes (seeds after the first round's, which stay)
    kinds = [[s] for s in styles] + [list(m) for m in mixed]
    demos = [(k, r) for r in range(int(repeats)) for k in kinds]
    ctx = {"seconds": seconds, "mixed_seconds": mixed_seconds, "width": width, "height": height, "fps": fps,
           "seed": seed, "spec": spec, "subject_speed_max": subject_speed_max, "stride": stride, "dt": dt,
           "perception": perception, "models": models, "policies": list(policies), "follow": follow or {},
           "best_view": best_view or {}, "onboard": onboard, "judge_path": judge_info.get("extractor") and str(judge_info["extractor"]),
           "video": video, "out_dir": str(out_dir), "radius": radius, "demo_segments": demo_segments}
    results: dict[str, dict[str, Any]] = {}
    topview: dict[str, dict[str, Any]] = {}
    jobs = [(i, k, r) for i, (k, r) in enumerate(demos)]
    done = map_jobs(partial(_fly_demo, ctx=ctx), jobs, workers, "flight demos", progress)
    for name, base, per, paths, tracks in done:
        results[name] = per
        if base not in topview and paths is not None:
            topview[base] = paths
        if log is not None:
            log.log_trajectory(f"flight/{name}/subject", tracks["subject"], color=(255, 200, 0))
            log.log_trajectory(f"flight/{name}/demo_camera", tracks["demo_camera"], color=(0, 120, 255))
            for pol_name, pos in tracks["flown"].items():
                log.log_trajectory(f"flight/{name}/{pol_name}_camera", pos,
                                   color=(0, 200, 0) if pol_name in LEARNED else (200, 0, 200))
    scored = {d: {p: r for p, r in per.items() if not p.startswith("_")} for d, per in results.items()}
    summary = summarise(scored, policies)
    by_style = style_success_by_style(scored, policies)
    comparisons = compare_policies(scored)
    plots = _plots(out_dir, scored, policies, log)
    if topview:
        plots["subject_frame_paths"] = _topview_plot(out_dir, topview, policies, log)
    table = table_markdown(scored, policies, summary, radius, by_style, judge_info, comparisons)
    (out_dir / "table.md").write_text(table + "\n")
    metrics = {"summary": summary, "demos": results, "plots": plots, "style_success_by_style": by_style,
               "comparisons": comparisons,
               "judge": judge_info, "style_thresholds": thresholds_dict(),
               "config": {"seconds": seconds, "size": [width, height], "fps": fps, "dataset_fps": dataset_fps,
                          "repeats": int(repeats), "n_demos": len(demos),
                          "subject_motions": scene_motions(results, spec),
                          "policies": list(policies),
                          "models": {k: v if isinstance(v, str) else list(v) for k, v in models.items()}},
               "table_md": table}  # eval/report.py puts this markdown in the report (also flight/table.md)
    tmp = out_dir / "metrics.json.tmp"
    tmp.write_text(json.dumps(metrics, indent=1, default=json_default))
    tmp.replace(out_dir / "metrics.json")
    return metrics


def scene_motions(results: dict[str, dict[str, Any]], spec) -> dict[str, Any]:
    """Where the demo and flight scenes' subjects came from (as a synthetic manifest's `subject_motions`):
    the BVH files the scenes could draw, their share, and how many scenes drew one."""
    kinds = [str(per["_scene"][k]) for per in results.values() if "_scene" in per for k in ("demo_motion", "flight_motion")]
    n_bvh = sum(k.startswith("bvh:") for k in kinds)
    return {"bvh_files": [Path(f).name for f in spec.motions.get("bvh_files") or []],
            "bvh_fraction": float(spec.motions.get("bvh_fraction", 0.0)), "bvh_scenes": n_bvh,
            "procedural_scenes": len(kinds) - n_bvh}


_JUDGES: dict[str, Any] = {}
#: `run(demo_segments=...)`: the style extractor's segmentation of a mixed demo, or its labelled segments
DEMO_SEGMENTS = ("found", "gt")


def _fly_demo(job: tuple[int, list[str], int], ctx: dict[str, Any]):
    """One demo of `run`: its demo and flight scenes, every policy flown and scored. Returns (name, base,
    per-policy results, top-view paths or None, 3D tracks for the recording); the side-by-side video of a
    first repetition is written here. The learned judge is ctx["judge_path"], loaded once per process."""
    i, demo_styles, rep = job
    judge = None
    if ctx["judge_path"]:
        if ctx["judge_path"] not in _JUDGES:
            _JUDGES[ctx["judge_path"]] = load_judge(str(ctx["judge_path"]))
        judge = _JUDGES[ctx["judge_path"]]
    seed, spec, stride, dt = ctx["seed"], ctx["spec"], ctx["stride"], ctx["dt"]
    width, height, fps, perception = ctx["width"], ctx["height"], ctx["fps"], ctx["perception"]
    models, policies, onboard, video = ctx["models"], ctx["policies"], ctx["onboard"], ctx["video"]
    follow, best_view, radius = ctx["follow"], ctx["best_view"], ctx["radius"]
    out_dir = Path(ctx["out_dir"])
    base = "+".join(demo_styles)
    name = base if rep == 0 else f"{base} #{rep}"
    demo_scene, scene = demo_and_flight(demo_styles, seed * 1000 + 2 * i, ctx["seconds"], ctx["mixed_seconds"], width,
                                        height, fps, spec, ctx["subject_speed_max"], name, f"demo {name}")
    demo_rec = fly(demo_scene, None, stride, perception, keep_frames=video and rep == 0)
    segs, seg_source = demo_segments_gt(demo_scene, stride), "single style"
    if len(demo_styles) > 1:
        seg_source = "gt"
        if ctx["demo_segments"] == "found":
            eager = models.get("_style_ckpt")
            if eager and Path(eager).suffix != ".pt":  # the eval's segmentation needs the eager extractor
                found = segment_demo(eager, demo_rec, demo_styles)
                segs, seg_source = found["segments"], f"eval.style.segment_clip: {'+'.join(found['labels'])}"
    per: dict[str, Any] = {"_scene": {"demo_motion": demo_scene.motion.kind, "flight_motion": scene.motion.kind,
                                      "demo_seed": demo_scene.seed, "flight_seed": scene.seed,
                                      "segments": seg_source,
                                      "n_frames": scene.n_frames,
                                      "flight_subject_speed": float(subject_ref(scene.motion).speed.mean())}}
    flights = {}
    for pol_name in policies:
        if pol_name in CHAIN and not isinstance(models.get(pol_name), tuple):
            per[pol_name] = {"skipped": str(models.get(pol_name, "not requested"))}
            continue
        expert_rec = None
        if pol_name == "expert-labels":
            expert_rec = flights.get("expert") or fly(scene, None, stride, perception, keep_frames=False,
                                                      features=False)
        pol = make_policy(pol_name, scene, demo_rec, models, dt, segs, follow, best_view, onboard,
                          expert_rec)
        rec = fly(scene, pol, stride, perception, keep_frames=video and rep == 0, desc=f"{name} {pol_name}")
        flights[pol_name] = rec
        per[pol_name] = score(rec, demo_rec, scene.size, fps, radius)
        # what the flight is judged on: the expert its own scene's segments, a policy the demo's
        labelled = scene if pol_name in ("expert", "expert-labels") else demo_scene
        judged = judged_segments(labelled.expert.segments, labelled.n_frames, len(rec.positions))
        per[pol_name] |= imitation(rec, demo_rec, scene, demo_scene, judged, scene.size)
        if judge is not None:
            per[pol_name] |= judge_scores(judge_clip(judge, rec, judged), per[pol_name]["style_segments"])
    if "expert" in flights:  # the learned predictors without feedback, on the expert's flight
        for pol_name in (p for p in CHAIN if p in flights):
            pol = make_policy(pol_name, scene, demo_rec, models, dt, segs, {}, {}, onboard)
            per[pol_name] |= open_loop_errors(pol, flights["expert"], fps, height, stride)
    if judge is not None:
        per["_scene"]["demo_judged"] = judge_clip(judge, demo_rec, judged_segments(
            demo_scene.expert.segments, demo_scene.n_frames, demo_scene.n_frames))
    paths = None
    if flights and rep == 0:
        paths = {"demo": subject_path(demo_rec, demo_scene).travel_positions(),
                 "flown": {p: subject_path(r, scene).travel_positions() for p, r in flights.items()},
                 "passed": {p: per[p]["style_success"] for p in flights}}
    if video and flights and rep == 0:
        write_side_by_side(out_dir / f"{name}.mp4", demo_rec, flights, fps)
    tracks = {"subject": np.asarray(scene.motion.centre()), "demo_camera": aligned_demo_path(demo_scene, scene),
              "flown": {p: np.asarray(r.positions) for p, r in flights.items()}}
    return name, base, per, paths, tracks


def _judge(models: dict, style_ckpt: str | None) -> tuple[Any, dict[str, Any]]:
    """The learned judge: the style extractor the learned policies fly with (exported), else the one
    found or given (`style_ckpt`); (None, why) when there is none or it does not load."""
    path = next((v[0] for k, v in models.items() if k in CHAIN and isinstance(v, tuple)), None)
    path = path or models.get("_style_ckpt") or style_ckpt
    if path is None:
        return None, {"extractor": None, "note": "no style extractor given or found: no learned judge"}
    try:
        return load_judge(str(path)), {"extractor": str(path)}
    except Exception as e:  # a judge that does not load must not stop the flights
        print(f"[flight] learned judge off: {path} does not load ({e})", file=sys.stderr)
        return None, {"extractor": None, "note": f"{path} does not load: {e}"}


# ----------------------------------------------------------------------------------------- outputs
def table_markdown(results: dict[str, dict[str, dict[str, Any]]], policies: Sequence[str],
                   summary: dict[str, dict[str, float]] | None = None, radius: float | None = None,
                   by_style: dict[str, dict[str, Any]] | None = None, judge: dict[str, Any] | None = None,
                   comparisons: list[dict[str, Any]] | None = None) -> str:
    """Markdown: the mean over demos per policy (when `summary` is given), the style success per demo
    style (`by_style`, score.style_success_by_style), then one row per (demo, policy); `radius`: the safety
    sphere the violations were counted in (m; default: the synthetic dataset's); `judge`: the learned
    judge's source (task `_judge`), named under the style-success table."""
    inside = f"in {scene_spec().limits.safety_distance if radius is None else radius:g} m"
    cols = [("pos px", "position_error_px", 1), ("size", "size_error", 3), ("orient °", "orientation_error_deg", 1),
            ("flow EPE", "flow_epe", 3), ("bg EPE px", "bg_epe_px", 2), ("lost", "lost_fraction", 2), ("centre px", "centre_offset_px", 1),
            ("min dist m", "min_distance_m", 2), (inside, "safety_violations", 0), ("jerk rms", "jerk_rms", 1),
            ("hover", "hover_fraction", 2), ("ms/step", "step_ms", 2)]
    # the imitation score (issue #17), where the rows have it
    rows_all = [r for per in results.values() for r in per.values() if isinstance(r, dict) and "skipped" not in r]
    extra = [c for c in (("style ok", "style_success", 2), ("path err", "path_error", 3), ("lost − demo", "lost_vs_demo", 2),
                         ("judge ok", "judge_success", 2), ("judge agrees", "judge_agreement", 2))
             if rows_all and all(c[1] in r for r in rows_all)]
    lines = []
    if summary:
        head = cols[:-1] + extra
        lines += [f"Mean over the {len(results)} demos (min distance: the worst demo; {inside}: frames, all demos):", "",
                  "| policy | " + " | ".join(c[0] for c in head) + " |",
                  "| --- | " + " | ".join("---" for _ in head) + " |"]
        lines += [f"| {p} | " + " | ".join(f"{summary[p][k]:.{d}f}" for _, k, d in head) + " |"
                  for p in policies if p in summary]
        ol = [p for p in policies if p in summary and "open_loop_omega" in summary[p]]
        if ol:
            lines += ["", "Learned predictors without feedback, one step along the expert's flight of the same "
                      "scenes (mean over demos): " + "; ".join(
                          f"{p}: ω {summary[p]['open_loop_omega']:.3f} rad/s, direction "
                          f"{summary[p]['open_loop_direction']:.3f} rad, scale {summary[p]['open_loop_scale']:.3f}"
                          for p in ol)]
        if by_style:
            keys = [k for k in list(STYLE_NAMES) + ["mixed", "all"] if any(k in v for v in by_style.values())]
            lines += ["", "Style success (geometric test of the demo's style, datasets/synthetic/style_tests.py; "
                      "mixed: share of the segments; n: demos or segments):", "",
                      "| policy | " + " | ".join(keys) + " |", "| --- | " + " | ".join("---" for _ in keys) + " |"]
            lines += [f"| {p} | " + " | ".join(f"{v[k]:.2f} (n {v['n'][k]})" if k in v else "—" for k in keys) + " |"
                      for p, v in by_style.items()]
        if comparisons:
            lines += ["", "Paired comparisons over the demos (95 % bootstrap interval of the difference; the verdict "
                      "is read from the interval):", "", "| a − b | metric | a | b | a − b [95 %] | verdict |",
                      "| --- | --- | --- | --- | --- | --- |"]
            lines += [f"| {c['policy_a']} − {c['policy_b']} | {c['key']} | {c['a']:.3f} | {c['b']:.3f} | "
                      f"{c['diff']:+.3f} [{c['ci'][0]:+.3f}, {c['ci'][1]:+.3f}] | {c['verdict']} |" for c in comparisons]
        if judge is not None:
            lines += ["", f"Learned judge (the style extractor's class of the flown clip): {judge['extractor']}"
                      if judge.get("extractor") else f"Learned judge: off ({judge.get('note', 'no style extractor')})"]
        lines += ["", "Per demo (each flown in a new scene):", ""]
    body = cols + extra
    lines += ["| demo | policy | " + " | ".join(c[0] for c in body) + " |",
              "| --- | --- | " + " | ".join("---" for _ in body) + " |"]
    for demo, per in results.items():
        for pol in policies:
            r = per.get(pol)
            if r is None:
                continue
            if "skipped" in r:
                lines.append(f"| {demo} | {pol} | " + " | ".join("—" for _ in body) + " |")
                continue
            lines.append(f"| {demo} | {pol} | " + " | ".join(f"{r[k]:.{d}f}" for _, k, d in body) + " |")
    return "\n".join(lines)


def _topview_plot(out_dir: Path, paths: dict[str, dict[str, Any]], policies: Sequence[str], log=None) -> str:
    """Top view of the demo and flown camera paths relative to the subject (x: its direction of travel,
    y: its left, metres; the subject at the origin), one panel per demo."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(paths)
    fig, axes = plt.subplots(1, len(names), figsize=(3.3 * len(names), 3.4), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, name in zip(axes[0], names):
        d = paths[name]["demo"]
        ax.plot(d[:, 0], d[:, 1], "k--", lw=1.4, label="demo")
        ax.plot(d[:1, 0], d[:1, 1], "ko", ms=3)
        for i, p in enumerate(q for q in policies if q in paths[name]["flown"]):
            f = paths[name]["flown"][p]
            ok = paths[name]["passed"][p]
            ax.plot(f[:, 0], f[:, 1], color=colours[i % len(colours)], lw=1, label=f"{p} ({ok:.0%} pass)")
            ax.plot(f[:1, 0], f[:1, 1], "o", color=colours[i % len(colours)], ms=3)
        ax.plot([0], [0], marker=(3, 0, -90), color="orange", ms=9)  # the subject, facing +x
        ax.set_aspect("equal", "datalim")
        ax.set_title(name, fontsize=8)
        ax.set_xlabel("along travel (m)", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.legend(fontsize=5, loc="best")
    axes[0][0].set_ylabel("left (m)", fontsize=7)
    fig.suptitle("camera paths relative to the subject (top view; dots: start)", fontsize=8)
    fig.tight_layout()
    path = out_dir / "subject_frame_paths.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    if log is not None:
        log.log_plot("flight/subject_frame_paths", fig, save_png=False)
    plt.close(fig)
    return str(path.relative_to(out_dir.parent))


def _plots(out_dir: Path, results: dict, policies: Sequence[str], log=None) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mimicam.eval.plots import grouped_bars

    plots = {}
    for key, ylabel in (("position_error_px", "on-screen position error (px)"), ("flow_epe", "flow EPE (cells)")):
        vals = {p: {d: (per[p][key], 0.0) for d, per in results.items() if p in per and "skipped" not in per[p]}
                for p in policies}
        vals = {p: v for p, v in vals.items() if v}
        if not vals:
            continue
        fig = grouped_bars(vals, ylabel, f"closed-loop flight vs demo: {key}")
        path = out_dir / f"{key}_bars.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        if log is not None:
            log.log_plot(f"flight/{key}_bars", fig, save_png=False)
        plt.close(fig)
        plots[f"{key}_bars"] = str(path.relative_to(out_dir.parent))
    # position error over progress (thesis Fig. 4.21 top), one panel per demo
    demos = list(results)
    cols = min(len(demos), 6)
    rows = -(-len(demos) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.8 * rows), squeeze=False)
    for ax in axes.flat[len(demos):]:
        ax.axis("off")
    for ax, d in zip(axes.flat, demos):
        for p in policies:
            r = results[d].get(p)
            if r is None or "skipped" in r:
                continue
            ys = np.asarray(r["series"]["position_error_px"])
            ax.plot(np.linspace(0, 1, len(ys)), ys, label=p, lw=1)
        ax.set_title(d, fontsize=8)
        ax.set_xlabel("progress", fontsize=7)
    for row in axes:
        row[0].set_ylabel("position error (px)", fontsize=7)
    axes.flat[0].legend(fontsize=6)
    fig.tight_layout()
    path = out_dir / "position_error_over_time.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    plots["position_error_over_time"] = str(path.relative_to(out_dir.parent))
    return plots


# ----------------------------------------------------------------------------------------- calibration
FLIGHT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "eval" / "flight.yaml"


def configured_onboard() -> dict[str, Any]:
    """`onboard` of configs/eval/flight.yaml (what `mimicam-eval task=flight` flies with)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(FLIGHT_CONFIG).onboard)


def calibrate(run_dir: str | Path, seeds: Sequence[int] = (0, 1, 2, 3),
              policies: Sequence[str] = ("follow", "best-view", "expert", "expert-labels"),
              styles: Sequence[str] = STYLE_NAMES, mixed: Sequence[Sequence[str]] = (("follow", "orbiting"),),
              seconds: float = 6.0, width: int = 160, height: int = 120, progress: bool = False, **kw) -> dict[str, Any]:
    """The style success of policies that need no model over len(seeds) demos per style (one `run` per
    seed, each with new demo and flight scenes): {"pass_rate": {policy: {style | "mixed" | "all": share}},
    "n": {style: demos}, "table_md"}; written to `<run_dir>/calibration.json` and `.md`."""
    run_dir = Path(run_dir)
    kw.setdefault("onboard", configured_onboard())
    per_seed = [run(run_dir=run_dir / f"seed_{s}", styles=styles, mixed=mixed, policies=policies, seconds=seconds,
                    width=width, height=height, seed=int(s), video=False, progress=progress, **kw) for s in seeds]
    merged = {f"{d} #{s}": per for s, m in zip(seeds, per_seed) for d, per in m["demos"].items()}
    scored = {d: {p: r for p, r in per.items() if not p.startswith("_")} for d, per in merged.items()}
    by_style = style_success_by_style(scored, policies)
    keys = [k for k in list(styles) + ["mixed", "all"] if any(k in v for v in by_style.values())]
    lines = [f"Style success over {len(seeds)} demos per style ({seconds:g} s, {width}x{height}; mixed: share of "
             "segments; n: demos or segments)", "", "| policy | " + " | ".join(keys) + " |",
             "| --- | " + " | ".join("---" for _ in keys) + " |"]
    lines += [f"| {p} | " + " | ".join(f"{v[k]:.2f} (n {v['n'][k]})" if k in v else "—" for k in keys) + " |"
              for p, v in by_style.items()]
    out = {"pass_rate": {p: {k: v[k] for k in keys if k in v} for p, v in by_style.items()},
           "n": next(iter(by_style.values()))["n"] if by_style else {}, "seeds": list(seeds),
           "config": {"seconds": seconds, "size": [width, height], "policies": list(policies),
                      "onboard": kw["onboard"]},
           "thresholds": thresholds_dict(), "table_md": "\n".join(lines)}
    (run_dir / "calibration.json").write_text(json.dumps(out, indent=1, default=json_default))
    (run_dir / "calibration.md").write_text(out["table_md"] + "\n")
    return out


def _main(argv: Sequence[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="style success of the model-free policies (issue #17 calibration)")
    ap.add_argument("out", help="folder for the runs, calibration.json and calibration.md")
    ap.add_argument("--seeds", type=int, default=4, help="demos per style")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--size", type=int, nargs=2, default=(160, 120))
    ap.add_argument("--policies", nargs="+", default=["follow", "best-view", "expert", "expert-labels"])
    a = ap.parse_args(argv)
    res = calibrate(a.out, range(a.seeds), a.policies, seconds=a.seconds, width=a.size[0], height=a.size[1],
                    progress=True)
    print(res["table_md"])


if __name__ == "__main__":
    _main()
