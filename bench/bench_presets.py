"""Render time per clip of two synthetic presets at the demo's clip size (640x480, 12 s at 12 fps).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_presets.py [--clips 5] [--presets synthetic synthetic_real]

Renders the first `--clips` planned clips of each preset (seed 0) in this process, one core, and prints
the CPU and wall seconds per clip (world + trajectory + frames + mp4 + gt; the first clip of a process
also builds its ground textures) and what each clip drew (ground, people, codec).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from mimicam.datasets.synthetic.generate import generate_clip

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=5)
    ap.add_argument("--presets", nargs="+", default=["synthetic", "synthetic_real"])
    ap.add_argument("--seconds", type=float, default=12.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    for preset in args.presets:
        with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
            cfg = compose("synth", overrides=[f"dataset={preset}", f"size.clip_seconds={args.seconds}",
                                              "size.width=640", "size.height=480"])
        spec = instantiate(cfg.dataset, _convert_="all")
        cpu, wall = [], []
        with tempfile.TemporaryDirectory() as tmp:
            for clip in spec.plan(0)[: args.clips]:
                s, c = time.perf_counter(), time.process_time()
                d = generate_clip(spec, clip, tmp)
                wall.append(time.perf_counter() - s)
                cpu.append(time.process_time() - c)
                meta = json.loads((d / "meta.json").read_text())
                v = meta.get("variation", {})
                print(f"  {preset:16s} {clip['clip_id']} {'+'.join(meta['styles']):28s} {meta['motion']:28s} "
                      f"{meta['ground']:8s} people {v.get('n_people', 0)} codec {v.get('compression', {}).get('codec', '-'):5s}"
                      f" {cpu[-1]:5.1f} s CPU {wall[-1]:5.1f} s wall")
        print(f"{preset}: {np.mean(cpu):.1f} s CPU / clip (median {np.median(cpu):.1f}, max {np.max(cpu):.1f}), "
              f"{np.mean(wall):.1f} s wall, {args.clips} clips of {args.seconds:g} s at 640x480; "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
