"""Per-stage time per frame of the dataset builder stages 1-3 at 640x480.

    .venv/bin/python bench/bench_stages.py [--frames 32] [--real-frames 80]

Ingest, perception (gt), maps run on a follow clip of the synthetic renderer (configs/dataset/
synthetic.yaml's world and effects) at 640x480, 12 fps (sampled to 4 fps); perception (mediapipe) and
maps also run on the first source frames of the real clip `../shared/data/real/uav123_person12`
(640x360 → 640x480). Prints ms per sampled frame, and the maps stage's parts (DIS flow, KLT field,
keypoint maps) separately.
"""

from __future__ import annotations

import argparse
import itertools
import os
import tempfile
import time
from pathlib import Path

import cv2
from omegaconf import OmegaConf

from mimicam.datasets.maps import (
    MapsStage,
    dense_flow,
    draw_mask,
    flow_cells,
    grid_motion_field,
    keypoint_maps,
    klt_tracks,
    make_dis,
)
from mimicam.datasets.perception import PerceptionStage
from mimicam.datasets.pipeline import ClipRejected, load_npz
from mimicam.datasets.sources import IngestStage, discover_clips, read_ingest_frame
from mimicam.datasets.synthetic.generate import SyntheticDataset

REPO = Path(__file__).resolve().parents[1]
REAL = REPO / ".." / "shared" / "data" / "real" / "uav123_person12"


def timed(fn, *a):
    """(result, wall seconds, process CPU seconds of all threads)."""
    t, c = time.perf_counter(), time.process_time()
    out = fn(*a)
    return out, time.perf_counter() - t, time.process_time() - c


def render_follow_clip(out: Path, frames: int) -> Path:
    """A synthetic dataset of one follow clip, `frames` frames at 4 fps (rendered at 12 fps, 640x480)."""
    cfg = OmegaConf.to_container(OmegaConf.load(REPO / "configs" / "dataset" / "synthetic.yaml"))
    spec = SyntheticDataset(n_clips=1, clip_seconds=frames / 4, fps=12.0, width=640, height=480,
                            hfov_deg=cfg["hfov_deg"], styles=["follow"], mixed_fraction=0.0,
                            subject_height=cfg["subject_height"], motions=cfg["motions"], limits=cfg["limits"],
                            world=cfg["world"], effects=cfg["effects"])
    return spec.generate(out, seed=0, progress=False)


def maps_parts(build: Path, clip_id: str, preset: str) -> dict[str, float]:
    """ms per frame of the maps stage's parts on an ingested + perceived clip."""
    ing = load_npz(build / "stages/ingest" / f"{clip_id}.npz")
    per = load_npz(build / "stages/perception" / f"{clip_id}.npz")
    W, H = (int(v) for v in ing["image_size"])
    T = len(ing["timestamps"])
    grays = [cv2.cvtColor(read_ingest_frame(build / f"stages/ingest/{clip_id}/{k:06d}.jpg"), cv2.COLOR_RGB2GRAY)
             for k in range(T)]
    dis = make_dis(preset)
    t0 = time.perf_counter()
    for a, b in itertools.pairwise(grays):
        flow_cells(dense_flow(dis, a, b))
    t1 = time.perf_counter()
    for a, b in itertools.pairwise(grays):
        grid_motion_field(*klt_tracks(a, b, 400), W, H)
    t2 = time.perf_counter()
    keypoint_maps(per["keypoints2d"], draw_mask(per["confidence"]), W, H)
    t3 = time.perf_counter()
    n = max(T - 1, 1)
    return {f"DIS {preset}": 1e3 * (t1 - t0) / n, "KLT grid": 1e3 * (t2 - t1) / n, "keypoint maps": 1e3 * (t3 - t2) / T}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=32, help="sampled frames of the synthetic clip (4 fps)")
    ap.add_argument("--real-frames", type=int, default=80, help="source frames of the real clip (10 fps)")
    args = ap.parse_args()
    print(f"cv2 threads: {cv2.getNumThreads()}, cpus: {cv2.getNumberOfCPUs()}, "
          f"load average at start: {os.getloadavg()[0]:.1f} (timings are only comparable at low load)")
    rows: list[tuple[str, str, float]] = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        t0 = time.perf_counter()
        clip = discover_clips(render_follow_clip(d / "syn", args.frames))[0]
        print(f"rendered a {args.frames / 4:g} s follow clip in {time.perf_counter() - t0:.1f} s")
        b = d / "b"
        out, dt, ct = timed(IngestStage(fps=4, width=640, height=480).run, clip, b)
        T = out["frames"]
        rows.append(("ingest (640x480 mp4v 12 fps → 4 fps)", "synth", 1e3 * dt / T, 1e3 * ct / T))
        _, dt, ct = timed(PerceptionStage(backend="gt").run, clip, b)
        rows.append(("perception gt", "synth", 1e3 * dt / T, 1e3 * ct / T))
        _, dt, ct = timed(MapsStage().run, clip, b)
        rows.append(("maps (all outputs, DIS fast)", "synth", 1e3 * dt / T, 1e3 * ct / T))
        for preset in ("fast", "medium"):
            for k, v in maps_parts(b, clip.clip_id, preset).items():
                if preset == "medium" and k != "DIS medium":
                    continue
                rows.append((f"  maps part: {k}", "synth", v, float("nan")))

        if REAL.is_dir():
            rclip = discover_clips(REAL)[0]
            rb = d / "rb"
            out, dt, ct = timed(IngestStage(fps=4, width=640, height=480, max_source_frames=args.real_frames).run,
                                rclip, rb)
            RT = out["frames"]
            rows.append(("ingest (640x360 jpg 10 fps → 4 fps)", "uav123", 1e3 * dt / RT, 1e3 * ct / RT))
            try:
                out, dt, ct = timed(PerceptionStage(backend="mediapipe").run, rclip, rb)
                rows.append((f"perception mediapipe (detect ratio {out['detect_ratio']:.2f})", "uav123",
                             1e3 * dt / RT, 1e3 * ct / RT))
                _, dt, ct = timed(MapsStage().run, rclip, rb)
                rows.append(("maps (all outputs, DIS fast)", "uav123", 1e3 * dt / RT, 1e3 * ct / RT))
            except ClipRejected as e:
                print("real clip rejected:", e)
        else:
            print(f"real clip not found at {REAL}: mediapipe row skipped")

    print(f"\n{'stage':52s} {'clip':8s} {'wall ms/frame':>14s} {'CPU ms/frame':>13s}")
    for name, src, ms, cpu in rows:
        print(f"{name:52s} {src:8s} {ms:14.1f} {cpu:13.1f}")
    by = {(n.split(' (')[0], s): ms for n, s, ms, _ in rows}
    for src, per_name in (("synth", "perception gt"), ("uav123", "perception mediapipe")):
        m, p = by.get(("maps", src)), by.get((per_name, src))
        if m is not None and p is not None:
            print(f"perception + maps, {src}: {p + m:.1f} ms/frame wall (target ≤ 100)")
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
