"""Perception backends side by side on the real dev clips: ms per frame and detection accuracy.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_perception.py [--size 1280x720] [--frames 105]
        [--backends yolo mediapipe] [--clips uav123_person12 ...]

Each clip of `../shared/data/real` (frames + person_boxes_xywh.txt) is copied with its frames resized
to `--size` (cubic, JPEG 95; the annotation scaled alike; default: the stored files, 960x540 /
640x360), ingested at the
build_folder defaults (4 fps, 640x480), then perceived by each backend with its config
(configs/dataset/stages/perception_<backend>.yaml) on one thread. Prints, per clip and backend: wall
and CPU ms per sampled frame (source decoding included; the yolo model loads once, on the first
clip), CPU ms per source frame (the clip's frames, of which the 4 fps ingest keeps about 4 in 10 at
10 fps), found & correct, IoU median, id switches, then the yolo / mediapipe time ratio.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from omegaconf import OmegaConf

from mimicam.datasets.perception import PerceptionStage, detection_rows
from mimicam.datasets.pipeline import ClipRejected
from mimicam.datasets.sources import IngestStage, discover_clips

REPO = Path(__file__).resolve().parents[1]
REAL = REPO / ".." / "shared" / "data" / "real"


def stage(backend: str) -> PerceptionStage:
    """The perception stage of `configs/dataset/stages/perception_<backend>.yaml`, progress off."""
    cfg = OmegaConf.load(REPO / "configs" / "dataset" / "stages" / f"perception_{backend}.yaml")
    cfg.seed, cfg.progress = 0, False
    kw = OmegaConf.to_container(cfg, resolve=True)
    kw.pop("_target_")
    return PerceptionStage(**kw)


def resized_copy(clip_dir: Path, out: Path, size: tuple[int, int] | None, frames: int) -> Path:
    """The clip's first `frames` frames (resized to `size`) and its scaled annotation, under `out`."""
    dst = out / clip_dir.name
    (dst / "frames").mkdir(parents=True)
    files = sorted((clip_dir / "frames").glob("*.jpg"))[:frames]
    sx = sy = 1.0
    for f in files:
        if size is None:  # the stored bytes (a JPEG re-encode alone moves HOG's results a lot)
            shutil.copyfile(f, dst / "frames" / f.name)
            continue
        img = cv2.imread(str(f))
        sx, sy = size[0] / img.shape[1], size[1] / img.shape[0]
        cv2.imwrite(str(dst / "frames" / f.name), cv2.resize(img, size, interpolation=cv2.INTER_CUBIC),
                    [cv2.IMWRITE_JPEG_QUALITY, 95])
    ann = np.loadtxt(clip_dir / "person_boxes_xywh.txt", delimiter=",").reshape(-1, 4) * [sx, sy, sx, sy]
    np.savetxt(dst / "person_boxes_xywh.txt", ann, fmt="%.2f", delimiter=",")
    fps = clip_dir / "fps.txt"
    (dst / "fps.txt").write_text(fps.read_text() if fps.is_file() else "10\n")
    return dst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default=None, help="resize the source frames, WxH (e.g. 1280x720)")
    ap.add_argument("--frames", type=int, default=105, help="source frames per clip")
    ap.add_argument("--backends", nargs="+", default=["yolo", "mediapipe"])
    ap.add_argument("--clips", nargs="*", default=None, help="clip folder names (default: all)")
    args = ap.parse_args()
    if os.environ.get("OMP_NUM_THREADS") != "1":
        print("note: set OMP_NUM_THREADS=1 for one-thread timings")
    import torch

    torch.set_num_threads(1)
    size = tuple(int(v) for v in args.size.split("x")) if args.size else None
    names = args.clips or sorted(p.name for p in REAL.iterdir() if (p / "person_boxes_xywh.txt").is_file())
    rows: list[tuple] = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in names:
            clip = discover_clips(resized_copy(REAL / name, tmp / "src", size, args.frames))[0]
            n_src = len(list((tmp / "src" / name / "frames").glob("*.jpg")))
            IngestStage().run(clip, tmp / "b")
            for backend in args.backends:
                b = tmp / f"b_{backend}"
                (b / "stages").mkdir(parents=True, exist_ok=True)
                if not (b / "stages/ingest").exists():
                    (b / "stages/ingest").symlink_to(tmp / "b/stages/ingest")
                st = stage(backend)
                t, c = time.perf_counter(), time.process_time()
                try:
                    out = st.run(clip, b)
                    status = "built"
                except ClipRejected:
                    out, status = {}, "rejected"
                wall, cpu = time.perf_counter() - t, time.process_time() - c
                acc = detection_rows(b, [clip])[0]
                n = acc["annotated"]
                rows.append((name, backend, status, 1e3 * wall / max(out.get("frames", n), 1),
                             1e3 * cpu / max(out.get("frames", n), 1), acc["found_correct"], acc["iou_median"],
                             acc["id_switches"], n, 1e3 * cpu / max(n_src, 1)))
                print(f"{name} {backend}: {rows[-1][3]:.0f} ms/frame wall, found & correct {acc['found_correct']}",
                      flush=True)
    src = args.size or "as stored"
    print(f"\n| clip ({src}) | backend | status | ms/frame wall | ms/frame CPU | ms/source frame CPU | found & correct "
          "| IoU median | id switches |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.0f} | {r[4]:.0f} | {r[9]:.0f} | {r[5]:.3f} | {r[6]:.3f} | {r[7]} |")
    for backend in args.backends:
        sel = [r for r in rows if r[1] == backend]
        n = sum(r[8] for r in sel)
        ok = sum(round(r[5] * r[8]) for r in sel)
        wall = np.mean([r[3] for r in sel])
        print(f"{backend}: found & correct {ok}/{n} = {ok / max(n, 1):.3f}, mean {wall:.0f} ms/frame wall, "
              f"{np.mean([r[4] for r in sel]):.0f} CPU, {np.mean([r[9] for r in sel]):.0f} CPU per source frame")
    if {"yolo", "mediapipe"} <= set(args.backends):
        y = np.mean([r[4] for r in rows if r[1] == "yolo"])
        m = np.mean([r[4] for r in rows if r[1] == "mediapipe"])
        print(f"CPU time ratio yolo / mediapipe: {y / m:.2f}")


if __name__ == "__main__":
    main()
