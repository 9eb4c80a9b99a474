"""`mimicam-build`: run the dataset-builder stages per clip and write each built clip into the LeRobot
dataset as soon as it and the clips before it are done (the write overlaps the other clips' chains).

Stages come from the config (`dataset.stages.<name>._target_`, run in `dataset.stage_order`); each
skips a clip it has already done, so an interrupted build resumes where it stopped. Clips run in
parallel processes (`workers`), each process running one clip's whole chain. A clip that fails
(ClipRejected, or any exception) is reported and skipped; the build goes on. At the end: the LeRobot
dataset (stage 5), a summary table (`build_summary.json/.md`) and, for synthetic clips with SfM
poses, the label-accuracy report (`label_accuracy.json/.md`).

`shard=i/n` builds clips[i::n] into `<build_root>/shards/<i>-of-<n>/`; `mode=merge` merges the shard
datasets into `<build_root>/lerobot` with lerobot's own aggregation.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mimicam.core.jsonio import atomic_write_json
from mimicam.datasets.labels import label_accuracy_report, report_markdown
from mimicam.datasets.perception import detection_markdown, detection_rows
from mimicam.datasets.pipeline import ClipRef, ClipRejected, load_npz

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def parse_shard(shard: str | None) -> tuple[int, int] | None:
    """'i/n' → (i, n) with 0 ≤ i < n; None stays None."""
    if shard in (None, "", "null"):
        return None
    try:
        i, n = (int(x) for x in str(shard).split("/"))
    except ValueError:
        raise ValueError(f"shard must look like 'i/n' (e.g. 0/4), got {shard!r}") from None
    if not 0 <= i < n:
        raise ValueError(f"shard {shard!r}: need 0 <= i < n")
    return i, n


def shard_root(build_root: Path, i: int, n: int) -> Path:
    return Path(build_root) / "shards" / f"{i}-of-{n}"


def save_clip_list(build_root: Path, clips: list[ClipRef]) -> None:
    """`<build_root>/clips.json`: the clips of this build (lets stages 4-5 be rerun from caches)."""
    atomic_write_json(Path(build_root) / "clips.json", [c.to_dict() for c in clips])


def cached_clips(root: str | Path) -> list[ClipRef]:
    """The clips recorded in `<root>/clips.json` by an earlier build (a `discover` target)."""
    path = Path(root) / "clips.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: no earlier build in {root}")
    return [ClipRef(**d) for d in json.loads(path.read_text())]


def _summarise_exception(e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)
    where = "; ".join(f"{Path(f.filename).name}:{f.lineno} in {f.name}" for f in tb[-3:])
    return f"{type(e).__name__}: {e} (at {where})"


def run_clip_chain(clip: ClipRef, stages: list, build_root: Path) -> dict[str, Any]:
    """Run the stages on one clip in order, skipping the ones already done. Never raises."""
    out: dict[str, Any] = {"clip_id": clip.clip_id, "status": "built", "stage": None, "reason": "",
                           "seconds": {}, "info": {}}
    for st in stages:
        if st.done(build_root, clip.clip_id):
            out["seconds"][st.name] = 0.0
            out["info"][st.name] = "cached"
            continue
        t0 = time.perf_counter()
        try:
            info = st.run(clip, build_root)
        except ClipRejected as e:
            out.update(status="rejected", stage=st.name, reason=e.reason)
        except Exception as e:  # noqa: BLE001 - a bad clip must not kill the build
            out.update(status="error", stage=st.name, reason=_summarise_exception(e))
        else:
            out["info"][st.name] = info
        out["seconds"][st.name] = round(time.perf_counter() - t0, 3)
        if out["status"] != "built":
            break
    return out


def _clip_frames(build_root: Path, clip_id: str) -> int:
    p = Path(build_root) / "stages" / "camera" / f"{clip_id}.npz"
    if not p.is_file():
        return 0
    keep = load_npz(p)["keep"]
    return int(keep[1] - keep[0])


def _clip_pose_source(build_root: Path, clip_id: str) -> str:
    """The camera-pose path of a built clip (stage-4 cache `pose_source`: sfm / rotation_only / gt)."""
    p = Path(build_root) / "stages" / "camera" / f"{clip_id}.npz"
    return str(load_npz(p)["pose_source"]) if p.is_file() else ""


def _clip_lens(build_root: Path, clip_id: str) -> dict[str, Any]:
    """The lens of a clip's stored frames (ingest cache `lens_k1`, `lens_status`); {} for a pinhole clip."""
    p = Path(build_root) / "stages" / "ingest" / f"{clip_id}.npz"
    z = load_npz(p) if p.is_file() else {}
    if str(z.get("lens_model", "pinhole")) == "pinhole":
        return {}
    return {"lens_k1": float(z["lens_k1"]), "lens_status": str(z["lens_status"])}


def run_clips(clips: list[ClipRef], stages: list, build_root: Path, workers: int = 1,
              progress: bool = True, on_result=None) -> list[dict[str, Any]]:
    """Run every clip's chain, `workers` processes at a time; results in the clips' order.
    `on_result(clip, result)`: called in this process, in the clips' order, as soon as a clip and every
    clip before it are done (while the workers go on with the next ones)."""
    build_root = Path(build_root)
    results: dict[str, dict[str, Any]] = {}
    bar = tqdm(total=len(clips), desc="clips", disable=not progress)
    delivered = 0

    def deliver() -> None:
        nonlocal delivered
        while delivered < len(clips) and clips[delivered].clip_id in results:
            if on_result is not None:
                on_result(clips[delivered], results[clips[delivered].clip_id])
            delivered += 1

    if workers <= 1 or len(clips) <= 1:
        for c in clips:
            results[c.clip_id] = run_clip_chain(c, stages, build_root)
            bar.update(1)
            deliver()
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futs = {pool.submit(run_clip_chain, c, stages, build_root): c for c in clips}
            for f in as_completed(futs):
                c = futs[f]
                try:
                    results[c.clip_id] = f.result()
                except Exception as e:  # a worker that died (e.g. out of memory)
                    results[c.clip_id] = {"clip_id": c.clip_id, "status": "error", "stage": None,
                                          "reason": _summarise_exception(e), "seconds": {}, "info": {}}
                bar.update(1)
                deliver()
    bar.close()
    return [results[c.clip_id] for c in clips]


class _Streamer:
    """`on_result` of `run_clips` that writes each built clip into the dataset as soon as it and the
    clips before it are done, so the LeRobot write overlaps the other clips' chains. Nothing is opened
    while every built clip so far came from its caches: a rerun of a finished build ends in
    `writer.run`, which keeps the dataset when its manifest matches. An error while writing stops
    the streaming (the caches stay) and is raised by `finish`."""

    def __init__(self, writer, build_root: Path, splits: dict[str, str]):
        self.writer, self.build_root, self.splits = writer, build_root, splits
        self.stream, self.waiting, self.error = None, [], None

    def __call__(self, clip: ClipRef, result: dict[str, Any]) -> None:
        if result["status"] != "built" or self.error is not None:
            return
        self.waiting.append(clip)
        ran = any(v != "cached" for v in result["info"].values())
        if self.stream is None and not ran:
            return
        try:
            if self.stream is None:
                self.stream = self.writer.open(self.build_root, self.splits)
            while self.waiting:
                self.stream.add(self.waiting.pop(0))
        except Exception as e:  # noqa: BLE001 - reported by finish, the build goes on
            self.error = e

    def finish(self, built: list[ClipRef]) -> dict[str, Any]:
        if self.error is not None:
            raise self.error
        if self.stream is None:
            return self.writer.run(self.build_root, built, self.splits)
        return self.stream.close()


def accuracy_inputs(build_root: Path, clips: list[ClipRef]) -> list[dict[str, Any]]:
    """Per clip SfM and GT labels from the camera caches (synthetic clips with SfM poses only)."""
    from mimicam.datasets.write import clip_styles, task_string

    rows = []
    for c in clips:
        p = Path(build_root) / "stages" / "camera" / f"{c.clip_id}.npz"
        if not p.is_file():
            continue
        z = load_npz(p)
        if str(z["pose_source"]) not in ("sfm", "rotation_only") or not np.isfinite(z["camera_motion_gt"]).any():
            continue
        a, b = (int(v) for v in z["keep"])
        try:
            style = task_string(clip_styles(c))
        except ValueError:
            style = "unlabelled"
        rows.append({"clip_id": c.clip_id, "style": style, "camera_motion": z["camera_motion"][a:b],
                     "camera_motion_gt": z["camera_motion_gt"][a:b], "valid": z["valid"][a:b],
                     "registered_ratio": float(z["registered"].mean()),
                     "interpolated": int((z["valid"] & ~z["registered"])[a:b].sum()),
                     "reproj_error": float(z["sfm_reproj_error"]), "gt_speed": z["gt_speed"][a:b],
                     "pose_source": str(z["pose_source"]),
                     "direction_valid": z["direction_valid"][a:b] if "direction_valid" in z else None})
    return rows


def summary_markdown(summary: dict[str, Any]) -> str:
    """The build summary as markdown tables."""
    lines = ["# Build summary", "", f"Build root: `{summary['build_root']}`", "",
             (f"Clips: {summary['n_clips']}, built {summary['n_built']}, rejected {summary['n_rejected']}, "
             f"errors {summary['n_errors']}; frames written {summary['frames']}"), "",
             "| stage | clips run | seconds total | seconds per clip |", "| --- | --- | --- | --- |"]
    for name, s in summary["stage_seconds"].items():
        lines.append(f"| {name} | {s['clips']} | {s['total']:.2f} | {s['per_clip']:.2f} |")
    paths: dict[str, int] = {}
    for r in summary["clips"]:
        if r.get("pose_source"):
            paths[r["pose_source"]] = paths.get(r["pose_source"], 0) + 1
    if paths:  # which camera-pose path each built clip took (sfm / rotation_only / gt, issue #14)
        lines += ["", "Pose paths: " + ", ".join(f"{k} {v}" for k, v in sorted(paths.items()))]
    lens = [f"{r['clip_id']} k1 {r['lens_k1']:.4f} ({r['lens_status']})" for r in summary["clips"] if "lens_k1" in r]
    if lens:  # the ingest lens option (issue #14): k1 each clip's frames were undistorted with
        lines += ["", "Lens: " + "; ".join(lens)]
    lines += ["", "| clip | status | stage | frames | reason | pose |", "| --- | --- | --- | --- | --- | --- |"]
    for r in summary["clips"]:
        reason = r["reason"].replace("|", "/").replace("\n", " ")
        lines.append(f"| {r['clip_id']} | {r['status']} | {r['stage'] or ''} | {r.get('frames', 0)} | {reason} | "
                     f"{r.get('pose_source') or ''} |")
    lines += detection_markdown(summary.get("detection") or [])
    if summary.get("write"):
        w = summary["write"]
        lines += ["", f"Dataset: `{w.get('root')}`: {w.get('episodes')} episodes, {w.get('frames')} frames"]
    return "\n".join(lines) + "\n"


def _stage_seconds(results: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    agg: dict[str, dict[str, float]] = {}
    for r in results:
        for name, s in r["seconds"].items():
            if r["info"].get(name) == "cached":
                continue
            a = agg.setdefault(name, {"clips": 0, "total": 0.0})
            a["clips"] += 1
            a["total"] += s
    for a in agg.values():
        a["per_clip"] = a["total"] / max(a["clips"], 1)
    return agg


def build(clips: list[ClipRef], stages: list, writer, build_root: Path, splits: dict[str, str],
          workers: int = 1, progress: bool = True) -> dict[str, Any]:
    """Build `clips` into `build_root`: stage chains, the LeRobot write, summary and label report."""
    build_root = Path(build_root)
    build_root.mkdir(parents=True, exist_ok=True)
    save_clip_list(build_root, clips)
    t0 = time.perf_counter()
    streamer = _Streamer(writer, build_root, splits) if writer is not None else None
    results = run_clips(clips, stages, build_root, workers, progress, on_result=streamer)
    for r in results:
        r["frames"] = _clip_frames(build_root, r["clip_id"]) if r["status"] == "built" else 0
        r["pose_source"] = _clip_pose_source(build_root, r["clip_id"]) if r["status"] == "built" else ""
        r.update(_clip_lens(build_root, r["clip_id"]))
    built = [c for c, r in zip(clips, results) if r["status"] == "built"]
    write_info: dict[str, Any] = {}
    if writer is not None and built:
        t1 = time.perf_counter()
        try:
            write_info = streamer.finish(built)
        except Exception as e:  # noqa: BLE001 - report, keep the caches
            write_info = {"error": _summarise_exception(e)}
        write_info.setdefault("seconds", round(time.perf_counter() - t1, 2))
    summary = {
        "build_root": str(build_root), "n_clips": len(clips),
        "n_built": sum(r["status"] == "built" for r in results),
        "n_rejected": sum(r["status"] == "rejected" for r in results),
        "n_errors": sum(r["status"] == "error" for r in results),
        "frames": int(sum(r["frames"] for r in results)),
        "stage_seconds": _stage_seconds(results), "clips": results, "write": write_info,
        "splits": {s: sum(1 for c in built if splits.get(c.clip_id) == s) for s in ("train", "val", "test")},
        "seconds": round(time.perf_counter() - t0, 2),
        "detection": detection_rows(build_root, clips),  # clips with annotated boxes (issue #13)
    }
    if write_info and "seconds" in write_info and "error" not in write_info:
        summary["stage_seconds"]["write"] = {"clips": len(built), "total": write_info["seconds"],
                                             "per_clip": write_info["seconds"] / max(len(built), 1)}
    atomic_write_json(build_root / "build_summary.json", summary)
    (build_root / "build_summary.md").write_text(summary_markdown(summary))
    acc = accuracy_inputs(build_root, built)
    if acc:
        report = label_accuracy_report(acc)
        atomic_write_json(build_root / "label_accuracy.json", report)
        (build_root / "label_accuracy.md").write_text(report_markdown(report))
        summary["label_accuracy"] = report
    return summary


def merge_shards(build_root: Path, n: int, repo_id: str) -> dict[str, Any]:
    """Merge the n shard datasets of a build root into `<build_root>/lerobot`."""
    from mimicam.datasets.write import merge_datasets

    roots = [shard_root(build_root, i, n) / "lerobot" for i in range(n)]
    missing = [str(r) for r in roots if not (r / "meta" / "info.json").is_file()]
    if missing:
        raise FileNotFoundError(f"cannot merge: shard datasets missing: {', '.join(missing)}")
    info = merge_datasets(roots, Path(build_root) / "lerobot", repo_id)
    summaries = []
    for i in range(n):
        p = shard_root(build_root, i, n) / "build_summary.json"
        if p.is_file():
            summaries.append(json.loads(p.read_text()))
    merged = {"build_root": str(build_root), "shards": n, "write": info,
              "n_clips": sum(s["n_clips"] for s in summaries), "n_built": sum(s["n_built"] for s in summaries),
              "n_rejected": sum(s["n_rejected"] for s in summaries),
              "n_errors": sum(s["n_errors"] for s in summaries), "frames": info["frames"],
              "clips": [r for s in summaries for r in s["clips"]], "stage_seconds": {},
              "detection": [r for s in summaries for r in s.get("detection") or []]}
    atomic_write_json(Path(build_root) / "build_summary.json", merged)
    (Path(build_root) / "build_summary.md").write_text(summary_markdown(merged))
    return merged


def _print_table(summary: dict[str, Any]) -> None:
    print(summary_markdown(summary))
    if summary.get("label_accuracy"):
        print(report_markdown(summary["label_accuracy"]))


def run_from_config(cfg) -> dict[str, Any]:
    """The body of `mimicam-build` for a composed config (usable from tests)."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from mimicam.datasets.write import assign_splits, clip_styles, task_string

    build_root = Path(cfg.build_root)
    ds = cfg.dataset
    writer = instantiate(ds.write)
    if cfg.mode == "merge":
        n = int(cfg.shards)
        return merge_shards(build_root, n, writer.repo_id)
    if cfg.mode != "build":
        raise ValueError(f"mode must be 'build' or 'merge', got {cfg.mode!r}")
    clips = list(instantiate(ds.discover))
    if cfg.get("max_clips"):
        clips = clips[: int(cfg.max_clips)]
    if not clips:
        raise FileNotFoundError(f"no clips found by {OmegaConf.to_container(ds.discover)}")
    tasks = {}
    for c in clips:
        try:
            tasks[c.clip_id] = task_string(clip_styles(c, writer.default_styles))
        except ValueError:
            tasks[c.clip_id] = "unlabelled"
    sp = ds.splits
    splits = assign_splits(tasks, sp.val_fraction, sp.test_fraction, list(sp.held_out_styles or []), int(sp.seed))
    shard = parse_shard(cfg.get("shard"))
    if shard is not None:
        i, n = shard
        clips = clips[i::n]
        build_root = shard_root(build_root, i, n)
    stages = [instantiate(ds.stages[name]) for name in ds.stage_order]
    summary = build(clips, stages, writer, build_root, splits, int(cfg.workers), bool(cfg.progress))
    return summary


def _config_dir() -> str:
    return str(Path(__file__).resolve().parents[1] / "configs")


def main() -> None:
    """Console entry of `mimicam-build`."""
    import hydra

    @hydra.main(version_base="1.3", config_path=_config_dir(), config_name="build")
    def _main(cfg) -> None:
        from hydra.errors import InstantiationException

        try:
            summary = run_from_config(cfg)
        except (FileNotFoundError, ValueError, InstantiationException) as e:
            cause = e.__cause__ if isinstance(e, InstantiationException) and e.__cause__ else e
            print(f"mimicam-build: error: {cause}", file=sys.stderr)
            sys.exit(2)
        _print_table(summary)
        w = summary.get("write") or {}
        if "error" in w:
            print(f"dataset write failed: {w['error']}", file=sys.stderr)
        elif w:
            print(f"dataset: {w.get('root')} ({w.get('episodes')} clips, {w.get('frames')} frames)")
        else:
            print(f"no dataset written: {summary.get('n_built', 0)} clips built")
        from hydra.core.hydra_config import HydraConfig

        print(f"[build] run folder: {HydraConfig.get().runtime.output_dir}")

    from mimicam.core.cli import run_command

    run_command(_main)


if __name__ == "__main__":
    main()
