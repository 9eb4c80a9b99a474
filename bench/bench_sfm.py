"""Benchmark of stage 4 (pycolmap SfM camera labels) on clips of the synthetic renderer.

Renders `--per-style` clips of every style (`mimicam.datasets.synthetic`), builds them through the
real stages (ingest → perception gt → motion → camera SfM), and prints SfM seconds per clip (and
per 60 frames), registration, and the label-accuracy report (SfM labels vs GT labels).

    .venv/bin/python bench/bench_sfm.py --per-style 1 --seconds 15     # 60-frame clips at 4 fps
    .venv/bin/python bench/bench_sfm.py --variant first_octave=-1 --variant "max_num_features=2048"

Each `--variant` (CameraStage keyword overrides) runs on the same rendered clips after the default
settings, and a last table puts time and label accuracy of every variant side by side.

`--lens K1` compares instead four builds of the same scenes (issue #14): rendered with a pinhole,
rendered through a lens with radial distortion K1 and ingested as they are, the same with the ingest
lens option (`lens.model: simple_radial`, k1 estimated per clip), and the pinhole clips with the
option; `--camera` sets CameraStage overrides for all of them.

    .venv/bin/python bench/bench_sfm.py --lens -0.2 --per-style 2 --width 320 --height 240 \
        --seconds 12 --camera first_octave=-1
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-style", type=int, default=1, help="clips per style")
    ap.add_argument("--seconds", type=float, default=15.0, help="clip length (15 s = 60 frames at 4 fps)")
    ap.add_argument("--styles", nargs="*", default=None)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2, help="SfM threads per clip")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--min-detect", type=float, default=0.0,
                    help="perception min_detect_ratio (0: keep clips where the subject leaves the frame)")
    ap.add_argument("--out", type=str, default=None, help="work folder (default: a temp dir)")
    ap.add_argument("--variant", action="append", default=[],
                    help="CameraStage overrides 'key=value key=value' compared with the defaults")
    ap.add_argument("--lens", type=float, default=None, metavar="K1",
                    help="compare pinhole clips with clips distorted by K1, without and with the ingest lens option")
    ap.add_argument("--camera", type=str, default="", help="CameraStage overrides of the --lens builds")
    args = ap.parse_args()
    if args.lens is not None:
        _lens_bench(args)
        return

    from mimicam.datasets.build import build
    from mimicam.datasets.geometry import STYLE_NAMES
    from mimicam.datasets.labels import report_markdown
    from mimicam.datasets.maps import MapsStage
    from mimicam.datasets.perception import PerceptionStage
    from mimicam.datasets.sfm import CameraStage
    from mimicam.datasets.sources import IngestStage, discover_clips
    from mimicam.datasets.synthetic.generate import SyntheticDataset

    styles = args.styles or list(STYLE_NAMES)
    work = Path(args.out or tempfile.mkdtemp(prefix="bench_sfm_"))
    t0 = time.perf_counter()
    spec = SyntheticDataset(n_clips=args.per_style * len(styles), clip_seconds=args.seconds, fps=12.0,
                            width=args.width, height=args.height, styles=styles, mixed_fraction=0.0,
                            workers=args.workers)
    spec.generate(work / "synthetic", seed=args.seed, progress=True)
    t_render = time.perf_counter() - t0
    clips = discover_clips(work / "synthetic")
    variants = [("default", {})] + [(v, _parse_variant(v)) for v in args.variant]
    compared = []
    for name, over in variants:
        print(f"\n== camera stage: {name}")
        stages = [IngestStage(fps=4.0, width=args.width, height=args.height),
                  PerceptionStage(backend="gt", min_detect_ratio=args.min_detect), MapsStage(),
                  CameraStage(**{"num_threads": args.threads, "seed": args.seed, **over})]
        built = work / ("built" if not over else "built_" + "_".join(f"{k}{v}" for k, v in over.items()))
        compared.append((name, _report(clips, build(clips, stages, None, built, {}, workers=args.workers,
                                                    progress=True), built, args, t_render, report_markdown)))
    if len(compared) > 1:
        print("\n| camera settings | SfM s per 60 frames (median) | ratio to default | worst style median ω err "
              "(rad/s) | worst style median dir err (°) | clips built |")
        print("| --- | --- | --- | --- | --- | --- |")
        base = compared[0][1]["per60"]
        for name, r in compared:
            print(f"| {name} | {r['per60']:.1f} | {r['per60'] / base:.2f} | {r['omega']:.4f} | {r['dir']:.2f} | "
                  f"{r['built']}/{len(clips)} |")


def _parse_variant(text: str) -> dict:
    """'key=value ...' → CameraStage keyword arguments, each value cast to the type of its default."""
    import inspect

    from mimicam.datasets.sfm import CameraStage

    defaults = {k: p.default for k, p in inspect.signature(CameraStage).parameters.items()}
    out = {}
    for item in text.split():
        k, _, v = item.partition("=")
        if k not in defaults:
            raise SystemExit(f"--variant: CameraStage has no option {k!r}")
        out[k] = (v.lower() in ("1", "true")) if isinstance(defaults[k], bool) else type(defaults[k])(v)
    return out




def _lens_bench(args) -> None:
    """Label accuracy of pinhole clips vs the same scenes through the lens k1 = `args.lens`, ingested
    without and with the lens option (and pinhole clips with the option); ratios to the pinhole errors."""
    from mimicam.datasets.build import build
    from mimicam.datasets.geometry import STYLE_NAMES
    from mimicam.datasets.labels import report_markdown
    from mimicam.datasets.maps import MapsStage
    from mimicam.datasets.perception import PerceptionStage
    from mimicam.datasets.sfm import CameraStage
    from mimicam.datasets.sources import IngestStage, discover_clips
    from mimicam.datasets.synthetic.generate import SyntheticDataset

    styles = args.styles or list(STYLE_NAMES)
    work = Path(args.out or tempfile.mkdtemp(prefix="bench_lens_"))
    camera = {"num_threads": args.threads, "seed": args.seed, **_parse_variant(args.camera)}
    runs = [("pinhole", 0.0, "pinhole"), (f"k1 {args.lens:g}, no option", args.lens, "pinhole"),
            (f"k1 {args.lens:g}, simple_radial", args.lens, "simple_radial"),
            ("pinhole, simple_radial", 0.0, "simple_radial")]
    reports, k1_est = {}, {}
    for name, k1, model in runs:
        src = work / f"synthetic_k1_{k1:g}"
        spec = SyntheticDataset(n_clips=args.per_style * len(styles), clip_seconds=args.seconds, fps=12.0,
                                width=args.width, height=args.height, styles=styles, mixed_fraction=0.0,
                                workers=args.workers, lens={"k1": k1})
        spec.generate(src, seed=args.seed, progress=False)  # same seed: the same scenes for every k1
        clips = discover_clips(src)
        stages = [IngestStage(fps=4.0, width=args.width, height=args.height, lens={"model": model}),
                  PerceptionStage(backend="gt", min_detect_ratio=args.min_detect), MapsStage(), CameraStage(**camera)]
        built = work / f"built_{k1:g}_{model}"
        summary = build(clips, stages, None, built, {}, workers=args.workers, progress=False)
        print(f"\n== {name} ({built})")
        rep = summary.get("label_accuracy") or {"styles": {}, "clips": []}
        print(report_markdown(rep) if rep["clips"] else "no clip built")
        reports[name] = rep
        for r in summary["clips"]:
            if "lens_k1" in r:
                k1_est[(name, r["clip_id"])] = r["lens_k1"]
    names = [r[0] for r in runs]
    est = [n for n, _, m in runs if m != "pinhole"]
    print("\n| clip | style | " + " | ".join(f"ω err {n} (rad/s, rel)" for n in names)
          + " | " + " | ".join(f"k1 est. {n}" for n in est) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in names + est) + " |")
    rows = {n: {r["clip_id"]: r for r in reports[n]["clips"]} for n in names}
    for cid, r0 in sorted(rows[names[0]].items()):
        cells = [f"{rows[n][cid]['omega_err']:.4f} ({_pct(rows[n][cid]['omega_err_rel'])})" if cid in rows[n] else "-"
                 for n in names]
        cells += [f"{k1_est.get((n, cid), float('nan')):.4f}" for n in est]
        print(f"| {cid} | {r0['style']} | " + " | ".join(cells) + " |")
    print("\n| style | " + " | ".join(f"median ω err {n}" for n in names) + " | "
          + " | ".join(f"ratio {n} / pinhole" for n in names[1:]) + " |")
    print("| --- | " + " | ".join("---" for _ in names + names[1:]) + " |")
    for style in sorted(reports[names[0]]["styles"]):
        v = [reports[n]["styles"].get(style, {}).get("omega_err", float("nan")) for n in names]
        rel = [reports[n]["styles"].get(style, {}).get("omega_err_rel", float("nan")) for n in names]
        print(f"| {style} | " + " | ".join(f"{a:.4f} ({_pct(b)})" for a, b in zip(v, rel)) + " | "
              + " | ".join(f"{x / v[0]:.2f}" for x in v[1:]) + " |")
    med = [float(np.median([r["omega_err"] for r in reports[n]["clips"]])) if reports[n]["clips"] else float("nan")
           for n in names]
    print("| all clips (median of clip medians) | " + " | ".join(f"{m:.4f}" for m in med) + " | "
          + " | ".join(f"{x / med[0]:.2f}" for x in med[1:]) + " |")
    for n in est:
        e = np.array([v for (m, _), v in k1_est.items() if m == n])
        if len(e):
            print(f"estimated k1, {n}: median {np.median(e):.4f}, range {e.min():.4f} .. {e.max():.4f}")


def _pct(x: float) -> str:
    """A relative error as a percentage; – where |ω_gt| is ~0 (NaN)."""
    return "–" if not np.isfinite(x) else f"{x:.1%}"


def _report(clips, summary, built: Path, args, t_render: float, report_markdown) -> dict:
    print(f"\nrendered {len(clips)} clips in {t_render:.1f} s; build folder {built}")
    print("| clip | style | frames | registered | SfM s | SfM s per 60 frames | reproj px | status |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    per60 = []
    for c, r in zip(clips, summary["clips"]):
        p = built / "stages" / "camera" / f"{c.clip_id}.npz"
        style = "+".join(c.meta.get("styles") or [])
        if not p.is_file():
            print(f"| {c.clip_id} | {style} | - | - | - | - | - | {r['status']} at {r['stage']}: {r['reason']} |")
            continue
        with np.load(p) as z:
            T = len(z["registered"])
            secs = float(z["sfm_seconds"])
            per60.append(secs * 60.0 / T)
            print(f"| {c.clip_id} | {style} | {T} | {int(z['registered'].sum())}/{T} | {secs:.1f} | "
                  f"{secs * 60.0 / T:.1f} | {float(z['sfm_reproj_error']):.2f} | {r['status']} |")
    if per60:
        print(f"\nSfM seconds per 60 frames at {args.width}x{args.height}: median {np.median(per60):.1f} "
              f"(min {min(per60):.1f}, max {max(per60):.1f}); target <= 20 s")
    st = summary["stage_seconds"]
    print("stage seconds per clip: " + ", ".join(f"{k} {v['per_clip']:.1f}" for k, v in st.items()))
    acc = summary.get("label_accuracy") or {}
    if acc:
        print()
        print(report_markdown(acc))
        (built / "label_accuracy_bench.json").write_text(json.dumps(acc, indent=1))
    styles = list((acc.get("styles") or {}).values())
    return {"per60": float(np.median(per60)) if per60 else float("nan"),
            "omega": max((s["omega_err"] for s in styles), default=float("nan")),
            "dir": max((s["dir_err_deg"] for s in styles), default=float("nan")),
            "built": sum(r["status"] == "built" for r in summary["clips"])}


if __name__ == "__main__":
    main()
