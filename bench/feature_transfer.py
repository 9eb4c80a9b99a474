"""Which style-extractor inputs move between rendered and real clips (issue #16), before and after
normalising what should not matter (frame size, focal length, distance).

    OMP_NUM_THREADS=1 .venv/bin/python bench/feature_transfer.py [--clips 10] [--out data/feature_transfer.png]

Inputs, as the maps stage makes them at the dataset rate (4 fps, frames fitted to 640x480): the
foreground feature's box (cx, cy, w, h as fractions of W, H; the orientation needs a pose model, so it
is left out here) and the KLT grid motion field (`maps.klt_tracks` + `maps.grid_motion_field`, fractions
of (W, H) per interval). Rendered: the first `--clips` clips of each preset (GT silhouette boxes, frames
through the mp4v file); real: the dev clips of ../shared/data/real (annotated boxes; the first 105 frames
of person12). Per frame it derives summaries (box height, box motion, the field's mean pan, its zoom
(divergence) and its spread around the mean) and, normalised: box height and motion in the frame's
angular units (pixels / f: independent of frame size and focal length), box motion and scale change
relative to the box (independent of distance), the field in radians per interval (/ f) and its zoom
and spread over its own RMS (independent of camera speed and distance to the ground), and box height and
pan relative to the clip's median (what a per-clip normalisation would give). Prints per
feature the Wasserstein-1 distance to the real distribution over the real spread (0: same) per preset,
and draws the histograms.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from scipy.stats import wasserstein_distance

from mimicam.datasets.geometry import intrinsics
from mimicam.datasets.maps import grid_motion_field, klt_tracks
from mimicam.datasets.sources import fit_frame, pixel_affine
from mimicam.datasets.synthetic.generate import read_video, render_clip, write_video

REPO = Path(__file__).resolve().parents[1]
REAL = REPO / ".." / "shared" / "data" / "real"
W, H, FPS = 640, 480, 4.0
REAL_HFOV = 70.0     # the ingest stage's assumption for real clips (datasets/sources.py)


def clip_features(frames_bgr, boxes, hfov: float) -> dict[str, np.ndarray]:
    """Per-interval summaries of fitted frames (T, H, W, 3) BGR and boxes (T, 4) xywh (NaN or 0: none)."""
    f = float(intrinsics(W, H, hfov)[0, 0])
    gray = [cv2.cvtColor(x, cv2.COLOR_BGR2GRAY) for x in frames_bgr]
    b = np.asarray(boxes, float)
    ok = np.isfinite(b).all(1) & (b[:, 3] > 0)
    out: dict[str, list] = {k: [] for k in FEATURES if not k.endswith("_clip")}
    for t in range(1, len(gray)):
        p0, p1 = klt_tracks(gray[t - 1], gray[t], 400, min_distance=8, fb_max_px=1.0)
        field = grid_motion_field(p0, p1, W, H)                        # (2, 8, 8) fractions of (W, H)
        u, v = field[0], field[1]
        g = (np.arange(8) + 0.5) / 8 - 0.5
        gx, gy = np.meshgrid(g, g)
        out["bg_pan"].append(float(np.hypot(u.mean(), v.mean())))
        out["bg_zoom"].append(float((u * gx + v * gy).mean() / (gx ** 2 + gy ** 2).mean()))
        out["bg_spread"].append(float(np.hypot(u - u.mean(), v - v.mean()).mean()))
        out["bg_tracks"].append(float(len(p0)))
        out["bg_pan_rad"].append(float(np.hypot(u.mean() * W, v.mean() * H) / f))
        rms = max(float(np.sqrt((u ** 2 + v ** 2).mean())), 1e-9)
        out["bg_zoom_rel"].append(out["bg_zoom"][-1] / rms)
        out["bg_spread_rel"].append(out["bg_spread"][-1] / rms)
        if ok[t] and ok[t - 1]:
            c0 = b[t - 1, :2] + b[t - 1, 2:] / 2
            c1 = b[t, :2] + b[t, 2:] / 2
            out["box_h"].append(b[t, 3] / H)
            out["box_aspect"].append(b[t, 2] / b[t, 3])
            out["box_cy"].append(c1[1] / H)
            out["box_speed"].append(float(np.hypot(*((c1 - c0) / (W, H)))))
            out["box_h_rad"].append(b[t, 3] / f)
            out["box_speed_rel"].append(float(np.linalg.norm(c1 - c0) / b[t, 3]))
            out["box_scale_rate"].append(float(np.log(b[t, 3] / b[t - 1, 3])))
    out = {k: np.asarray(v, float) for k, v in out.items()}
    # relative to the clip itself: what distance, focal length and camera speed scale away
    out["box_h_clip"] = np.log(out["box_h"] / np.median(out["box_h"])) if len(out["box_h"]) else out["box_h"]
    rms = np.hypot(out["bg_pan"], out["bg_spread"])
    out["bg_pan_clip"] = out["bg_pan"] / max(float(np.median(rms)), 1e-9)
    return out


#: name: (label, normalised?, log x axis)
FEATURES = {
    "box_h": ("box height / H", False, True), "box_aspect": ("box w / h", False, False),
    "box_cy": ("box centre y / H", False, False), "box_speed": ("box motion / (W, H) per interval", False, True),
    "bg_pan": ("KLT field mean |u, v| / (W, H)", False, True), "bg_zoom": ("KLT field divergence", False, False),
    "bg_spread": ("KLT field spread around its mean", False, True), "bg_tracks": ("KLT tracks kept", False, False),
    "box_h_rad": ("box height / f (rad)", True, True), "box_speed_rel": ("box motion / box height", True, True),
    "box_scale_rate": ("d log box height per interval", True, False), "bg_pan_rad": ("KLT mean pan / f (rad)", True, True),
    "bg_zoom_rel": ("KLT divergence / field RMS", True, False), "bg_spread_rel": ("KLT spread / field RMS", True, False),
    "box_h_clip": ("log(box height / clip median)", True, False),
    "bg_pan_clip": ("KLT mean pan / clip median |field|", True, True),
}


def real_clips() -> list[tuple[str, dict]]:
    out = []
    for d in sorted(p for p in REAL.iterdir() if (p / "frames").is_dir()):
        files = sorted((d / "frames").glob("*.jpg"))[:105]
        src_fps = float((d / "fps.txt").read_text()) if (d / "fps.txt").is_file() else 10.0
        boxes = np.loadtxt(d / "person_boxes_xywh.txt", delimiter=",")[: len(files)]
        idx = sorted({int(np.floor(k * src_fps / FPS + 1e-9)) for k in range(int(len(files) / src_fps * FPS))})
        idx = [i for i in idx if i < len(files)]
        imgs = [cv2.imread(str(files[i])) for i in idx]
        h, w = imgs[0].shape[:2]
        A = pixel_affine(w, h, W, H)
        fitted = np.stack([fit_frame(x, W, H) for x in imgs])
        bx = boxes[idx].copy()
        bx[:, :2] = bx[:, :2] * A[0, 0] + A[:, 2]
        bx[:, 2:] *= A[0, 0]
        out.append((d.name, clip_features(fitted, bx, REAL_HFOV)))
    return out


def rendered_clips(preset: str, n: int, seconds: float) -> list[tuple[str, dict]]:
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose("synth", overrides=[f"dataset={preset}", f"size.n_clips={n}", f"size.clip_seconds={seconds}",
                                          f"size.width={W}", f"size.height={H}"])
    spec = instantiate(cfg.dataset, _convert_="all")
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in spec.plan(0):
            r = render_clip(spec, clip)
            write_video(Path(tmp) / "v.mp4", r["frames"], spec.fps)
            frames = read_video(Path(tmp) / "v.mp4")
            step = int(round(spec.fps / FPS))
            hfov = float(r["meta"].get("variation", {}).get("hfov_deg", spec.hfov_deg))
            out.append((clip["clip_id"], clip_features(frames[::step], r["gt"]["bbox_xywh"][::step], hfov)))
            print(f"  {preset} {clip['clip_id']} {'+'.join(clip['styles'])} rendered", flush=True)
    return out


def pooled(clips, key):
    return np.concatenate([c[key] for _, c in clips]) if clips else np.zeros(0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--presets", nargs="+", default=["synthetic", "synthetic_real"])
    ap.add_argument("--out", default="data/feature_transfer.png")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    sets = {"real dev clips": real_clips()}
    for p in args.presets:
        sets[p] = rendered_clips(p, args.clips, args.seconds)
    real = sets["real dev clips"]
    print(f"\nW1 distance to the real distribution / real std (0: same; {len(real)} real clips, "
          f"{args.clips} rendered clips of {args.seconds:g} s per preset)")
    print(f"{'feature':40s} {'normalised':10s} " + " ".join(f"{p:>16s}" for p in args.presets)
          + "   real median   " + "  ".join(f"{p} median" for p in args.presets))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(4, 4, figsize=(18, 14))
    for ax, (key, (label, norm, logx)) in zip(axes.ravel(), FEATURES.items()):
        r = pooled(real, key)
        dists, meds = [], []
        for p in args.presets:
            x = pooled(sets[p], key)
            sd = max(float(np.std(np.log(r[r > 0]) if logx else r)), 1e-12)
            tr = (lambda a: np.log(a[a > 0])) if logx else (lambda a: a)
            dists.append(wasserstein_distance(tr(x), tr(r)) / sd if len(x) and len(r) else np.nan)
            meds.append(float(np.median(x)) if len(x) else np.nan)
        print(f"{label:40s} {'yes' if norm else 'no':10s} " + " ".join(f"{d:16.2f}" for d in dists)
              + f"   {np.median(r):.4g}   " + "  ".join(f"{m:.4g}" for m in meds))
        allv = np.concatenate([pooled(s, key) for s in sets.values()])
        allv = allv[allv > 0] if logx else allv
        lo, hi = np.quantile(allv, [0.01, 0.99]) if len(allv) else (0, 1)
        bins = np.geomspace(max(lo, 1e-6), hi, 40) if logx else np.linspace(lo, hi, 40)
        for (name, clips), col in zip(sets.items(), ("k", "tab:orange", "tab:blue", "tab:green")):
            x = pooled(clips, key)
            ax.hist(x, bins=bins, density=True, histtype="step", lw=2 if name.startswith("real") else 1.5,
                    color=col, label=name)
        if logx:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(f"{label}{' (normalised)' if norm else ''}\nW1/σ: "
                     + ", ".join(f"{p} {d:.2f}" for p, d in zip(args.presets, dists)), fontsize=9)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Style-extractor inputs at 4 fps, 640x480: real dev clips vs rendered presets", fontsize=12)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"plot: {args.out}")


if __name__ == "__main__":
    main()
