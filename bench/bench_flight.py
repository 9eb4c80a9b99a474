"""Closed-loop flight cost per rendered frame on 1 CPU thread: render, GT perception, motion features
(DIS flow + KLT bg_motion), the decision step of each policy (at 4 Hz, i.e. every 3rd frame) and the
drone physics, against the 12 Hz real-time budget (83.3 ms per frame).

    .venv/bin/python bench/bench_flight.py [--width 320 --height 240 --seconds 4 --style follow]

The learned policy uses the real StyleExtractor / MotionPredictor classes with random weights,
exported with the project's exporter (latency does not depend on the weights).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mimicam.eval.flight.baselines import BestViewBaseline, FollowBaseline
from mimicam.eval.flight.fly import LearnedPolicy, fly
from mimicam.eval.flight.scene import make_scene
from mimicam.eval.flight.sim import FeatureTracker, GtPerception
from mimicam.export.runtime.policy import OneShotPolicy
from mimicam.export.torchscript import export_model


def export_random_models(out: Path) -> tuple[Path, Path]:
    from mimicam.models.motion_predictor import MotionPredictor
    from mimicam.models.style_extractor import StyleExtractor

    ex = export_model(StyleExtractor().eval(), (torch.randn(1, 5, 8, 6), torch.randn(1, 5, 8, 128),
                                                torch.ones(1, 5, dtype=torch.bool)), out / "style.pt", {})
    mp = export_model(MotionPredictor().eval(), (torch.randn(2, 160), torch.randn(2, 64), torch.randn(2, 128),
                                                 torch.randn(2, 7), torch.randn(2, 7)), out / "motion.pt", {})
    return ex, mp


def timed_flight(scene, policy) -> dict[str, float]:
    """Wall time of a whole flight split into render+features+physics (total) and the decisions."""
    t0 = time.perf_counter()
    rec = fly(scene, policy, keep_frames=False)
    total = (time.perf_counter() - t0) * 1e3
    return {"frames": len(rec.positions), "total_ms_per_frame": total / len(rec.positions),
            "decision_ms": float(np.median(rec.step_ms)) if rec.step_ms else 0.0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--style", default="follow")
    args = ap.parse_args()
    torch.set_num_threads(1)
    import cv2

    cv2.setNumThreads(1)
    W, H = args.width, args.height
    scene = make_scene([args.style], 3, args.seconds, W, H)
    print(f"scene {args.style}, {W}x{H}, {scene.n_frames} frames at {scene.fps:g} Hz; 1 thread")

    # the parts, on the scripted camera path
    from mimicam.datasets.synthetic.render import render_frame

    per, feats = GtPerception(W, H, seed=0), FeatureTracker(W, H)
    t_r, t_p, t_f = [], [], []
    for k in range(scene.n_frames):
        R, p = scene.expert.R_c2w[k], scene.expert.positions[k]
        a = time.perf_counter()
        img, gt = render_frame(scene.world, scene.motion.body[k], scene.K, R, p, scene.look, (W, H))
        b = time.perf_counter()
        o = per(gt.keypoints2d, gt.visible, gt.bbox_xywh, scene.motion.keypoints3d[k], R)
        c = time.perf_counter()
        if k % 3 == 0:
            feats(img, o["bbox_xywh"], float(o["orientation"]))
            t_f.append((time.perf_counter() - c) * 1e3)
        t_r.append((b - a) * 1e3)
        t_p.append((c - b) * 1e3)
    print(f"render            median {np.median(t_r[1:]):7.2f} ms / frame (first frame {t_r[0]:.1f} ms)")
    print(f"GT perception     median {np.median(t_p):7.3f} ms / sampled frame")
    print(f"motion features   median {np.median(t_f[1:]):7.2f} ms / sampled frame (DIS flow + KLT grid + fg)")

    with tempfile.TemporaryDirectory() as d:
        ex, mp = export_random_models(Path(d))
        rng = np.random.default_rng(0)
        demo_fg = rng.normal(size=(16, 6)).astype(np.float32)
        demo_bg = rng.normal(scale=0.01, size=(16, 128)).astype(np.float32)
        policies = {
            "proposed (exported, random weights)": LearnedPolicy(
                OneShotPolicy(ex, mp, scene.K, scene.size, subject_height=scene.motion.height), demo_fg, demo_bg),
            "follow": FollowBaseline(scene.K, scene.size, 0.25, scene.motion.height),
            "best-view": BestViewBaseline(scene.K, scene.size, 0.25, scene.motion.height),
        }
        print(f"{'policy':<38}{'decision ms':>12}{'loop ms/frame':>15}{'x real time':>13}")
        for name, pol in policies.items():
            r = timed_flight(scene, pol)
            print(f"{name:<38}{r['decision_ms']:>12.2f}{r['total_ms_per_frame']:>15.1f}"
                  f"{r['total_ms_per_frame'] / (1e3 / scene.fps):>13.2f}")
        r = timed_flight(scene, None)
        print(f"{'expert replay (no decisions)':<38}{'-':>12}{r['total_ms_per_frame']:>15.1f}"
              f"{r['total_ms_per_frame'] / (1e3 / scene.fps):>13.2f}")


if __name__ == "__main__":
    main()
