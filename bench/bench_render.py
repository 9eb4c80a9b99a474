"""Rendering speed of the synthetic renderer at 640x480 on one core, and the cost of a whole clip.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_render.py [--frames 120]

Prints frames per second of `render_frame` alone (per style, camera following the style's real
trajectory), the share of the ground / objects / subject passes, and the seconds per 12 s clip
(world + trajectory + frames + video) — measured, nothing assumed.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

from mimicam.datasets.geometry import (
    STYLE_NAMES,
    intrinsics,
)
from mimicam.datasets.synthetic import render
from mimicam.datasets.synthetic.generate import SyntheticDataset, generate_clip
from mimicam.datasets.synthetic.motion import procedural_motion
from mimicam.datasets.synthetic.render import random_look, render_frame
from mimicam.datasets.synthetic.styles import Limits, TrajectoryError, make_trajectory, subject_ref
from mimicam.datasets.synthetic.world import make_world


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--clips", type=int, default=2, help="whole 12 s clips to time")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    W, H = args.width, args.height
    K = intrinsics(W, H, 70.0)
    t = np.arange(args.frames) / 12.0
    print(f"render_frame at {W}x{H}, one core (cv2 threads = {cv2.getNumThreads()}), {args.frames} frames per style")
    all_fps = []
    for i, style in enumerate(STYLE_NAMES):
        rng = np.random.default_rng(i)
        for _ in range(10):  # redraw the walk when no trajectory fits the limits (as the generator does)
            m = procedural_motion(rng, t, 1.75, "walk")
            try:
                traj = make_trajectory(rng, subject_ref(m), [style], Limits())
                break
            except TrajectoryError:
                continue
        world = make_world(rng, keep_out=[(m.root[:, :2], 1.0), (traj.positions[:, :2], 1.8)],
                           centre=m.root[:, :2].mean(0))
        look = random_look(rng, 1.75)
        render_frame(world, m.body[0], K, traj.R_c2w[0], traj.positions[0], look, (W, H))   # warm-up
        parts = {"background": 0.0}
        orig_bg = render._background

        def timed_bg(*a, _orig=orig_bg, _parts=parts, **k):
            s = time.perf_counter()
            out = _orig(*a, **k)
            _parts["background"] += time.perf_counter() - s
            return out
        render._background = timed_bg
        s, c = time.perf_counter(), time.process_time()
        for j in range(args.frames):
            render_frame(world, m.body[j], K, traj.R_c2w[j], traj.positions[j], look, (W, H))
        dt, dc = time.perf_counter() - s, time.process_time() - c
        render._background = orig_bg
        fps, fps_cpu = args.frames / dt, args.frames / dc
        all_fps.append((fps, fps_cpu))
        print(f"  {style:12s} {fps:6.1f} fps wall, {fps_cpu:6.1f} fps CPU time  ({1000 * dt / args.frames:5.1f} ms/frame: "
              f"ground+sky {1000 * parts['background'] / args.frames:4.1f} ms, objects+subject+GT "
              f"{1000 * (dt - parts['background']) / args.frames:4.1f} ms)")
    f = np.array(all_fps)
    print(f"  mean {f[:, 0].mean():.1f} fps wall (min {f[:, 0].min():.1f}), {f[:, 1].mean():.1f} fps CPU time "
          f"(min {f[:, 1].min():.1f}); target >= 30. Load average now: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          "(wall-clock fps drop when the machine is shared; CPU-time fps is the one-core speed)")
    spec = SyntheticDataset(n_clips=args.clips, clip_seconds=12.0, fps=12, width=W, height=H, mixed_fraction=0.0)
    with tempfile.TemporaryDirectory() as tmp:
        times = []
        for clip in spec.plan(0):
            s, c = time.perf_counter(), time.process_time()
            generate_clip(spec, clip, tmp)
            times.append((time.perf_counter() - s, time.process_time() - c))
        print(f"whole 12 s clip ({12 * 12} frames, {W}x{H}, world + frames + mp4 + gt), wall / CPU: "
              + ", ".join(f"{a:.1f} s / {b:.1f} s" for a, b in times)
              + " (a new process first builds its ground textures, ~0.5 s each)")

if __name__ == "__main__":
    main()
