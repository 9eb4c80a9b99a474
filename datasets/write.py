"""Stage 5: the LeRobot dataset (lerobot 0.4.4), seeded splits and shard merging (docs/interface.md §3).

The dataset is always rebuilt from the per-clip stage caches (they hold everything) into a temporary
folder beside the target, then swapped in with a rename: an interrupted build never leaves a
half-written dataset in place and loses nothing already computed. A manifest of the written clips
(`meta/build_manifest.json`) lets a rerun with unchanged caches skip the rewrite.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mimicam.core.jsonio import atomic_write_json
from mimicam.datasets.geometry import NON_STYLES, STYLE_IDS, STYLE_NAMES
from mimicam.datasets.pipeline import ClipRef, load_npz

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # never touch the hub: local roots only

UNKNOWN_STYLE = -1
UNKNOWN_TASK = "unlabelled"
SPLITS = ("train", "val", "test")


def lerobot_features() -> dict[str, dict[str, Any]]:
    """Feature spec of the written dataset (docs/interface.md §3)."""
    f32 = "float32"
    return {
        "observation.image": {"dtype": "image", "shape": (160, 320, 3), "names": ["height", "width", "channels"]},
        "observation.keypoint_maps": {"dtype": f32, "shape": (13, 20, 40), "names": None},
        "observation.flow": {"dtype": f32, "shape": (2, 20, 40), "names": None},
        "observation.bg_motion": {"dtype": f32, "shape": (2, 8, 8), "names": None},
        "observation.fg": {"dtype": f32, "shape": (6,), "names": None},
        "observation.keypoints2d": {"dtype": f32, "shape": (13, 3), "names": None},
        "observation.shot": {"dtype": f32, "shape": (5,), "names": None},
        "action.camera_motion": {"dtype": f32, "shape": (7,), "names": None},
        "action.camera_motion_gt": {"dtype": f32, "shape": (7,), "names": None},
        "camera.R_c2w": {"dtype": f32, "shape": (3, 3), "names": None},
        "camera.t_c2w": {"dtype": f32, "shape": (3,), "names": None},
        "source.timestamp": {"dtype": f32, "shape": (1,), "names": None},
        "style": {"dtype": "int64", "shape": (1,), "names": None},
        "frame_valid": {"dtype": "bool", "shape": (1,), "names": None},
    }


# ------------------------------------------------------------------------------------------ styles

def clip_styles(clip: ClipRef, default_styles: list[str] | None = None) -> list[str]:
    """Style names of a clip in order: meta.json styles (synthetic) or a configured default."""
    styles = clip.meta.get("styles") if clip.meta else None
    if not styles and clip.meta and clip.meta.get("segments"):
        styles = [s["style"] for s in clip.meta["segments"]]
    if not styles:
        styles = list(default_styles or [])
    out: list[str] = []
    for s in styles:
        if s not in STYLE_IDS and s not in NON_STYLES:
            raise ValueError(f"clip {clip.clip_id!r} ({clip.path}): unknown style {s!r}; "
                             f"known: {', '.join(STYLE_NAMES)}")
        if not out or out[-1] != s:
            out.append(s)
    return out


def task_string(styles: list[str]) -> str:
    """The task string of a clip: its style name, mixed clips joined by '+'."""
    return "+".join(styles) if styles else UNKNOWN_TASK


def frame_styles(clip: ClipRef, ingest: dict[str, np.ndarray], styles: list[str]) -> np.ndarray:
    """Per sampled frame style id (T,): GT per-frame styles for synthetic clips, else the clip style."""
    T = len(ingest["timestamps"])
    gi = ingest["gt_index"]
    if clip.gt_path and Path(clip.gt_path).is_file() and (gi >= 0).all():
        with np.load(clip.gt_path) as z:
            if "style" in z.files:
                return z["style"][gi].astype(np.int64)
    if len(set(styles)) == 1:
        return np.full(T, STYLE_IDS[styles[0]], np.int64)
    return np.full(T, UNKNOWN_STYLE, np.int64)


def segments_of(style_ids: np.ndarray) -> list[dict[str, Any]]:
    """Runs of equal style id as [{"style", "style_id", "start", "end"}] (end exclusive)."""
    out = []
    s = np.asarray(style_ids)
    start = 0
    for i in range(1, len(s) + 1):
        if i == len(s) or s[i] != s[start]:
            sid = int(s[start])
            out.append({"style": STYLE_NAMES[sid] if sid >= 0 else UNKNOWN_TASK, "style_id": sid,
                        "start": start, "end": i})
            start = i
    return out


# ------------------------------------------------------------------------------------------ splits

def assign_splits(clip_tasks: dict[str, str], val_fraction: float = 0.15, test_fraction: float = 0.15,
                  held_out_styles: list[str] | None = None, seed: int = 0) -> dict[str, str]:
    """Seeded split by clip, stratified by task string (style or style mix).

    Every clip containing one of `held_out_styles` goes to test. The others are shuffled per task
    with a generator seeded by (seed, task), so a clip's split depends only on the seed and the set
    of clips of its task (not on the order clips were found or on sharding).
    """
    held = set(held_out_styles or [])
    for s in held:
        if s not in STYLE_IDS and s not in NON_STYLES:
            raise ValueError(f"held_out_styles: unknown style {s!r}; known: {', '.join(STYLE_NAMES)}")
    if val_fraction < 0 or test_fraction < 0 or val_fraction + test_fraction > 1:
        raise ValueError(f"bad split fractions val={val_fraction} test={test_fraction}")
    out: dict[str, str] = {}
    groups: dict[str, list[str]] = {}
    for cid, task in clip_tasks.items():
        if held & set(task.split("+")):
            out[cid] = "test"
        else:
            groups.setdefault(task, []).append(cid)
    for task, ids in sorted(groups.items()):
        ids = sorted(ids)
        rng = np.random.default_rng([seed, zlib.crc32(task.encode())])
        order = [ids[i] for i in rng.permutation(len(ids))]
        n = len(ids)
        n_test = round(n * test_fraction)
        n_val = round(n * val_fraction)
        if n_test + n_val >= n > 0:  # keep at least one training clip per task
            n_val = max(0, min(n_val, n - 1 - n_test))
            n_test = max(0, min(n_test, n - 1))
        for k, cid in enumerate(order):
            out[cid] = "test" if k < n_test else "val" if k < n_test + n_val else "train"
    return out


# ------------------------------------------------------------------------------------------- write

def _cache_paths(build_root: Path, clip_id: str) -> dict[str, Path]:
    st = Path(build_root) / "stages"
    return {s: st / s / f"{clip_id}.npz" for s in ("ingest", "perception", "maps", "camera")}


def clip_frames(build_root: Path, clip: ClipRef, default_styles: list[str] | None = None):
    """The LeRobot frames of one built clip (a generator) plus its episode metadata."""
    paths = _cache_paths(build_root, clip.clip_id)
    ing, per = load_npz(paths["ingest"]), load_npz(paths["perception"])
    mot, cam = load_npz(paths["maps"]), load_npz(paths["camera"])
    W, H = (float(v) for v in ing["image_size"])
    a, b = (int(v) for v in cam["keep"])
    styles = clip_styles(clip, default_styles)
    sid = frame_styles(clip, ing, styles)  # (T,)
    task = task_string(styles)
    kp = np.concatenate([per["keypoints2d"] / np.array([W, H], np.float32),
                         per["confidence"][..., None]], -1).astype(np.float32)  # (T, 13, 3)

    def frames():
        for i in range(a, b):
            yield {
                "observation.image": mot["image_small"][i],
                "observation.keypoint_maps": mot["keypoint_maps"][i].astype(np.float32),
                "observation.flow": mot["flow"][i].astype(np.float32),
                "observation.bg_motion": mot["bg_motion"][i].astype(np.float32),
                "observation.fg": mot["fg"][i].astype(np.float32),
                "observation.keypoints2d": kp[i],
                "observation.shot": cam["shot"][i].astype(np.float32),
                "action.camera_motion": cam["camera_motion"][i].astype(np.float32),
                "action.camera_motion_gt": cam["camera_motion_gt"][i].astype(np.float32),
                "camera.R_c2w": cam["R_c2w"][i].astype(np.float32),
                "camera.t_c2w": cam["t_c2w"][i].astype(np.float32),
                "source.timestamp": np.array([ing["timestamps"][i]], np.float32),
                "style": np.array([sid[i]], np.int64),
                "frame_valid": np.array([bool(cam["valid"][i])]),
                "task": task,
            }

    meta = {"clip_id": clip.clip_id, "source": clip.source or clip.path, "kind": clip.kind,
            "styles": styles, "task": task, "segments": segments_of(sid[a:b]), "frames": b - a,
            "keep": [a, b], "pose_source": str(cam["pose_source"]) if "pose_source" in cam else "unknown"}
    return frames, meta


class WriteStage:
    """Stage 5: write every built clip of a build root as one LeRobot episode.

    Not a per-clip Stage: LeRobot appends episodes to one dataset, so this stage runs once at the end
    of a build over the clips whose camera cache exists, rebuilding the dataset atomically.
    """

    name = "write"

    def __init__(self, repo_id: str = "mimicam/synthetic", fps: int = 4, image_writer_threads: int = 2,
                 default_styles: list[str] | None = None, progress: bool = True):
        self.repo_id, self.fps = repo_id, int(fps)
        self.image_writer_threads = int(image_writer_threads)
        self.default_styles = list(default_styles) if default_styles else None
        self.progress = progress

    def dataset_root(self, build_root: Path) -> Path:
        return Path(build_root) / "lerobot"

    def built_clips(self, build_root: Path, clips: list[ClipRef]) -> list[ClipRef]:
        """The clips whose every stage cache exists (the rest were rejected or are not built yet)."""
        return [c for c in clips if all(p.is_file() for p in _cache_paths(build_root, c.clip_id).values())]

    def _manifest(self, build_root: Path, clips: list[ClipRef], splits: dict[str, str]) -> dict[str, Any]:
        entries = []
        for c in clips:
            p = _cache_paths(build_root, c.clip_id)["camera"]
            entries.append([c.clip_id, splits.get(c.clip_id, "train"), p.stat().st_mtime_ns, p.stat().st_size])
        return {"repo_id": self.repo_id, "fps": self.fps, "clips": entries}

    def run(self, build_root: Path, clips: list[ClipRef], splits: dict[str, str]) -> dict[str, Any]:
        """Write the dataset of `clips` (those fully built) under `<build_root>/lerobot`; skipped when the
        manifest of the dataset there already lists the same clips and caches."""
        build_root = Path(build_root)
        todo = self.built_clips(build_root, clips)
        final = self.dataset_root(build_root)
        man_path = final / "meta" / "build_manifest.json"
        manifest = self._manifest(build_root, todo, splits)
        if man_path.is_file() and json.loads(man_path.read_text()) == json.loads(json.dumps(manifest)):
            n = sum(1 for _ in (final / "meta" / "episodes_extra.jsonl").open())
            return {"episodes": n, "frames": _total_frames(final), "skipped": True, "root": str(final)}
        if not todo:
            raise RuntimeError(f"{build_root}: no fully built clip to write")
        stream = self.open(build_root, splits)
        for clip in tqdm(todo, desc="write", disable=not self.progress):
            stream.add(clip)
        return stream.close()

    def open(self, build_root: Path, splits: dict[str, str]) -> "EpisodeStream":
        """A new dataset in a temporary folder beside `<build_root>/lerobot`, to add built clips to in
        order (`mimicam-build` adds each one as soon as its chain is done) and `close` into place."""
        return EpisodeStream(self, Path(build_root), splits)


class EpisodeStream:
    """An open write of `WriteStage`: `add` one built clip at a time, then `close` (atomic swap into
    `<build_root>/lerobot`); on any error while adding, the temporary dataset is removed."""

    def __init__(self, stage: WriteStage, build_root: Path, splits: dict[str, str]):
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self.stage, self.build_root, self.splits = stage, build_root, splits
        t0 = time.perf_counter()
        for stale in build_root.glob(".lerobot.tmp-*"):  # left by a killed build
            shutil.rmtree(stale, ignore_errors=True)
        self.tmp = build_root / f".lerobot.tmp-{os.getpid()}"
        self.ds = LeRobotDataset.create(stage.repo_id, stage.fps, root=self.tmp, features=lerobot_features(),
                                        use_videos=False, image_writer_threads=stage.image_writer_threads)
        self.clips: list[ClipRef] = []
        self.extras: list[dict[str, Any]] = []
        self.busy = time.perf_counter() - t0  # seconds spent writing (the stream may stay open for long)

    def add(self, clip: ClipRef) -> None:
        """Append the built clip as the next episode (its stage caches must all exist)."""
        t0 = time.perf_counter()
        try:
            frames, meta = clip_frames(self.build_root, clip, self.stage.default_styles)
            for fr in frames():
                self.ds.add_frame(fr)
            self.ds.save_episode()
        except BaseException:
            self.abort()
            raise
        self.clips.append(clip)
        self.extras.append({"episode_index": len(self.extras), "clip_id": meta["clip_id"], "source": meta["source"],
                            "split": self.splits.get(clip.clip_id, "train"), "styles": meta["styles"],
                            "segments": meta["segments"], "fps": self.stage.fps, "keep": meta["keep"],
                            "kind": meta["kind"], "pose_source": meta["pose_source"]})
        self.busy += time.perf_counter() - t0

    def close(self) -> dict[str, Any]:
        """Finish the dataset and swap it in; the manifest lists the clips added."""
        t0 = time.perf_counter()
        if not self.clips:
            self.abort()
            raise RuntimeError(f"{self.build_root}: no fully built clip to write")
        try:
            self.ds.finalize()
        except BaseException:
            self.abort()
            raise
        write_episodes_extra(self.tmp, self.extras)
        atomic_write_json(self.tmp / "meta" / "build_manifest.json",
                          self.stage._manifest(self.build_root, self.clips, self.splits))
        final = self.stage.dataset_root(self.build_root)
        _swap_in(self.tmp, final)
        self.busy += time.perf_counter() - t0
        return {"episodes": len(self.extras), "frames": _total_frames(final), "skipped": False,
                "seconds": round(self.busy, 2), "root": str(final)}

    def abort(self) -> None:
        """Stop lerobot's writer threads and buffers, then delete the temporary dataset."""
        try:
            self.ds.stop_image_writer()
            self.ds.finalize()
        except Exception:  # noqa: BLE001 - cleaning up after an error already being raised
            pass
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)


def write_episodes_extra(root: Path, extras: list[dict[str, Any]]) -> None:
    """`meta/episodes_extra.jsonl`, one JSON line per episode, written atomically."""
    path = Path(root) / "meta" / "episodes_extra.jsonl"
    tmp = path.with_suffix(".jsonl.tmp")
    with tmp.open("w") as f:
        for e in extras:
            f.write(json.dumps(e) + "\n")
    os.replace(tmp, path)


def read_episodes_extra(root: Path) -> list[dict[str, Any]]:
    """The per-episode builder metadata of a written dataset."""
    path = Path(root) / "meta" / "episodes_extra.jsonl"
    with path.open() as f:
        return [json.loads(line) for line in f if line.strip()]


def _total_frames(root: Path) -> int:
    return int(json.loads((Path(root) / "meta" / "info.json").read_text())["total_frames"])


def _swap_in(tmp: Path, final: Path) -> None:
    """Replace `final` by `tmp` with renames only (the old dataset stays until the new one is whole)."""
    old = final.with_name(final.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def merge_datasets(roots: list[Path], out_root: Path, repo_id: str) -> dict[str, Any]:
    """Merge shard datasets into one with lerobot's `aggregate_datasets`, episodes_extra included."""
    from lerobot.datasets.aggregate import aggregate_datasets

    roots = [Path(r) for r in roots]
    for r in roots:
        if not (r / "meta" / "info.json").is_file():
            raise FileNotFoundError(f"{r}: not a LeRobot dataset (meta/info.json missing)")
    out_root = Path(out_root)
    tmp = out_root.with_name(f".{out_root.name}.merge-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    # data_files_size_in_mb ~ 0 puts each shard's data in its own file: appending to one file goes
    # through pandas.concat, which fails on the multi-dim array columns under pandas 3
    # ('PandasArrayExtensionDtype' object has no attribute 'v', lerobot 0.4.4 + pandas 3.1)
    aggregate_datasets([repo_id] * len(roots), repo_id, roots=roots, aggr_root=tmp, data_files_size_in_mb=1e-9)
    extras, offset = [], 0
    for r in roots:
        for e in read_episodes_extra(r):
            extras.append({**e, "episode_index": e["episode_index"] + offset})
        offset += int(json.loads((r / "meta" / "info.json").read_text())["total_episodes"])
    write_episodes_extra(tmp, extras)
    _swap_in(tmp, out_root)
    return {"episodes": len(extras), "frames": _total_frames(out_root), "root": str(out_root)}
