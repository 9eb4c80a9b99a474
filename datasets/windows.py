"""Training windows from the LeRobot datasets that the builders write (docs/interface.md §3–§4).

The LeRobot dataset is the format on disk; reading random windows through `LeRobotDataset.__getitem__`
is too slow to train from (~50 ms a window), so a split is loaded once into per-episode arrays
(`load_episodes`) and each stage's `*Data` class slices its samples from them. Horizontal flips, with
the sign changes of docs/interface.md, are in `flip_frames`, the one implementation.

The model owns its windows (lerobot's delta-index pattern): every `*Data` class has
`from_spec(episodes, model.window_spec, ...)`, which reads K / min_window, M / N or the snippet length /
stride from the model's declared spec. Snippets are cut by `mimicam.models.style_extractor.cut_snippets`
and content → style snippets are matched by `mimicam.models.matching.matched_index`. No network runs
here: the motion pairs get the frozen style extractor's embeddings as arrays (`MotionData(embeddings=)`).
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from mimicam.datasets.geometry import FLIP_PERM, STYLE_NAMES
from mimicam.models.matching import match_videos, matched_index
from mimicam.models.style_extractor import SNIPPET_LENGTH, SNIPPET_STRIDE, clip_snippets, snippet_last_frame

FLIP_SUFFIX = "~flip"  # clip id of a mirrored copy: clip_id + FLIP_SUFFIX


class DatasetError(Exception):
    """A dataset that is missing, empty, or lacks what a stage needs."""


class MissingEmbeddings(DatasetError):
    """MotionData was handed no style embeddings for some of its clips."""


@dataclass
class Episode:
    """One clip of a built dataset, fully in memory: feature key → (T, ...) array."""

    index: int
    clip_id: str
    split: str
    styles: list[str]
    data: dict[str, np.ndarray]
    segments: list[dict[str, Any]] = field(default_factory=list)

    @property
    def length(self) -> int:
        return len(next(iter(self.data.values())))

    @property
    def single_style(self) -> int | None:
        """Style id of a single-style clip, None for mixed or unlabelled clips."""
        ids = np.unique(self.data["style"]) if "style" in self.data else []
        return int(ids[0]) if len(ids) == 1 and ids[0] >= 0 else None


# -- loading ------------------------------------------------------------------------------------
def _read_extra(root: Path) -> dict[int, dict[str, Any]]:
    path = root / "meta" / "episodes_extra.jsonl"
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            out[int(rec["episode_index"])] = rec
    return out


def _root_cause(e: BaseException) -> str:
    """The innermost error of a chain (`datasets` wraps e.g. a full disk in DatasetGenerationError), with
    where `datasets` writes its cache, since that is where such a load fails."""
    inner, seen = e, {id(e)}
    while True:
        nxt = inner.__cause__ or (None if inner.__suppress_context__ else inner.__context__)
        if nxt is None or id(nxt) in seen:
            break
        inner = nxt
        seen.add(id(inner))
    msg = f"{type(inner).__name__}: {inner}"
    if inner is not e:
        msg = f"{type(e).__name__} ({msg})"
    if isinstance(inner, OSError):
        from datasets import config  # HuggingFace's: where it put the cache (HF_HOME included) at import

        cache = os.environ.get("HF_DATASETS_CACHE") or str(config.HF_DATASETS_CACHE)
        msg += f"; the datasets cache is {cache} (HF_DATASETS_CACHE): check its free space"
    return msg


def load_episodes(root: str | Path, repo_id: str = "mimicam/synthetic", keys: Sequence[str] | None = None,
                  splits: Sequence[str] | None = None) -> list[Episode]:
    """Load the episodes of the given splits from a LeRobot dataset into memory.

    `keys` picks the feature columns (default: all non-image features plus `style`); the split of an
    episode comes from `meta/episodes_extra.jsonl` (written by the builder).
    """
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise DatasetError(f"no LeRobot dataset at {root} (missing meta/info.json): build it with mimicam-build")
    try:
        ds = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    except Exception as e:
        raise DatasetError(f"could not load the LeRobot dataset at {root}: {_root_cause(e)}") from e
    extra = _read_extra(root)
    hf = ds.hf_dataset
    available = set(hf.column_names)
    if keys is None:
        keys = [k for k, f in ds.meta.features.items() if f["dtype"] not in ("image", "video")
                and k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")]
    missing = [k for k in keys if k not in available]
    if missing:
        raise DatasetError(f"dataset {root} lacks features {missing}; it has {sorted(available)}")
    ep_index = np.asarray(hf.with_format("numpy")["episode_index"][:])
    wanted = [e for e in np.unique(ep_index)
              if splits is None or extra.get(int(e), {}).get("split", "train") in splits]
    if not wanted:
        raise DatasetError(f"dataset {root} has no episodes in splits {list(splits or [])}")
    rows = np.nonzero(np.isin(ep_index, wanted))[0]
    sub = hf.select(rows.tolist())
    table = sub.with_format("arrow")[:]
    cols = {}
    for k in keys:
        feat = ds.meta.features[k]
        if feat["dtype"] == "image":
            cols[k] = _decode_images(table.column(k))
        elif feat["dtype"] == "video":
            cols[k] = _stack(sub.with_format("numpy")[k][:])
        else:  # numeric columns: straight from arrow, ~100x faster than per-row conversion
            cols[k] = _arrow_to_numpy(table.column(k), tuple(feat["shape"]))
    eps = ep_index[rows]
    episodes = []
    for e in wanted:
        sel = eps == e
        meta = extra.get(int(e), {})
        data = {k: v[sel] for k, v in cols.items()}
        if "style" in data:
            data["style"] = data["style"].reshape(-1).astype(np.int64)
        for flag in ("frame_valid",):
            if flag in data:
                data[flag] = data[flag].reshape(-1).astype(bool)
        episodes.append(Episode(int(e), str(meta.get("clip_id", f"episode_{int(e):04d}")),
                                str(meta.get("split", "train")), list(meta.get("styles", [])), data,
                                list(meta.get("segments", []))))
    return episodes


def _arrow_to_numpy(col: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A (possibly nested-list or Array-extension) arrow column → (N, *shape) array."""
    import pyarrow as pa

    arr = col.combine_chunks() if hasattr(col, "combine_chunks") else col
    n = len(arr)
    while True:
        if isinstance(arr.type, pa.ExtensionType):
            arr = arr.storage
        elif pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type) or pa.types.is_fixed_size_list(arr.type):
            arr = arr.flatten()
        else:
            break
    return arr.to_numpy(zero_copy_only=False).reshape((n,) + shape)


def _decode_images(col: Any) -> np.ndarray:
    """An arrow column of encoded images ({"bytes", "path"} structs) → (N, H, W, 3) uint8 RGB."""
    import cv2

    arr = col.combine_chunks() if hasattr(col, "combine_chunks") else col
    blobs = arr.field("bytes").to_pylist()
    out = []
    for b in blobs:
        img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError("an image of the dataset cannot be decoded (corrupt PNG/JPEG bytes)")
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return np.stack(out)


def _stack(col: Any) -> np.ndarray:
    arr = np.asarray(col)
    if arr.dtype == object:
        arr = np.stack([np.asarray(x) for x in col])
    return arr


# -- horizontal flip ----------------------------------------------------------------------------
def flip_frames(key: str, x: np.ndarray) -> np.ndarray:
    """Mirror a (T, ...) feature array left↔right with the sign changes of docs/interface.md."""
    x = np.array(x, copy=True)
    if key == "observation.image":           # (T, H, W, 3) or (T, 3, H, W)
        axis = 2 if x.shape[-1] == 3 else 3
        return np.flip(x, axis=axis).copy()
    if key == "observation.keypoint_maps":   # (T, 13, 20, 40)
        return x[:, list(FLIP_PERM), :, ::-1].copy()
    if key in ("observation.flow", "observation.bg_motion"):  # (T, 2, h, w): u → -u
        x = x[..., ::-1].copy()
        x[:, 0] *= -1.0
        return x
    if key == "observation.fg":              # (T, 6): cx → 1 - cx, sin θ → -sin θ
        x[:, 0] = 1.0 - x[:, 0]
        x[:, 5] *= -1.0
        return x
    if key == "observation.keypoints2d":     # (T, 13, 3): u → 1 - u, swap left/right
        x = x[:, list(FLIP_PERM)]
        x[..., 0] = 1.0 - x[..., 0]
        return x
    if key == "observation.shot":            # (T, 5): screen x and subject-frame lateral (y_s) flip
        x[:, 0] *= -1.0
        x[:, 3] *= -1.0
        return x
    if key.startswith("action.camera_motion"):  # (T, 7): ω → (ωx, -ωy, -ωz), v → (-vx, vy, vz)
        x[:, 1] *= -1.0
        x[:, 2] *= -1.0
        x[:, 3] *= -1.0
        return x
    return x  # style, validity, poses etc. are not used flipped


def flip_episode(ep: Episode, keys: Sequence[str] | None = None) -> Episode:
    """The mirrored copy of a clip (id `clip_id~flip`); `keys` keeps only those features (default all)."""
    return Episode(ep.index, ep.clip_id + FLIP_SUFFIX, ep.split, ep.styles,
                   {k: flip_frames(k, v) for k, v in ep.data.items() if keys is None or k in keys}, ep.segments)


# -- offset windows (lerobot-style delta indices) ------------------------------------------------
def window(ep: Episode, key: str, t: int, offsets: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Frames `t + offsets` of one feature, clamped at the clip ends, with an `is_pad` mask."""
    idx = t + np.asarray(offsets)
    pad = (idx < 0) | (idx >= ep.length)
    return ep.data[key][np.clip(idx, 0, ep.length - 1)], pad


def valid_starts(ep: Episode, offsets: Sequence[int]) -> np.ndarray:
    """Sample frames t whose whole window lies inside the clip and on valid frames."""
    lo, hi = -min(offsets), ep.length - max(offsets)
    ts = np.arange(max(lo, 0), max(hi, 0))
    if "frame_valid" in ep.data and len(ts):
        ok = ep.data["frame_valid"]
        ts = np.array([t for t in ts if ok[t + np.asarray(offsets)].all()], dtype=np.int64)
    return ts


# -- snippets (cut by mimicam.models.style_extractor.cut_snippets) ---------------------------------
def fg_bg_snippets(ep: Episode, length: int = SNIPPET_LENGTH, stride: int = SNIPPET_STRIDE
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The style extractor's inputs of one clip: fg (S, 8, 6), bg (S, 8, 128), float32."""
    try:
        return clip_snippets(ep.data["observation.fg"], ep.data["observation.bg_motion"], length, stride)
    except ValueError as e:
        raise DatasetError(f"clip {ep.clip_id}: {e}") from e


def _spec(window_spec: dict[str, Any], unit: str, keys: Sequence[str], what: str) -> list[int]:
    """The integer fields `keys` of a model's window_spec, after checking it declares `unit` windows."""
    if window_spec.get("unit") != unit:
        raise DatasetError(f"{what} needs a model whose window_spec has unit {unit!r}; got {dict(window_spec)}")
    missing = [k for k in keys if k not in window_spec]
    if missing:
        raise DatasetError(f"window_spec {dict(window_spec)} lacks {missing} (needed by {what})")
    return [int(window_spec[k]) for k in keys]


# -- stage data -----------------------------------------------------------------------------------
class WindowSet:
    """Samples of one training stage as tensors. Subclasses fill `self.tensors` (key → (N, ...))."""

    tensors: dict[str, torch.Tensor]

    def __len__(self) -> int:
        return len(next(iter(self.tensors.values())))

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return {k: v[idx] for k, v in self.tensors.items()}


def _splits(episodes: list[Episode], split: str) -> list[Episode]:
    out = [e for e in episodes if e.split == split]
    return out


class ViewpointData(WindowSet):
    """Thesis §4.2 training tuples: in a window of N frames (N from `min_window` to the clip length),
    the first K shots are s_≤t, shot K+1 is the next shot s_e and shot N the desired shot s_d."""

    def __init__(self, episodes: list[Episode], k: int = 5, min_window: int = 20, flip: bool = True,
                 max_tuples_per_clip: int | None = None, seed: int = 0):
        rng = np.random.default_rng(seed)
        past, desired, nxt = [], [], []
        eps = list(episodes) + ([flip_episode(e) for e in episodes] if flip else [])
        for ep in eps:
            shot = ep.data["observation.shot"].astype(np.float32)              # (T, 5)
            valid = ep.data.get("frame_valid", np.ones(len(shot), bool))
            T = len(shot)
            tuples = [(s, n) for n in range(min(min_window, T), T + 1) for s in range(0, T - n + 1)
                      if n > k and valid[s:s + n].all()]
            if max_tuples_per_clip and len(tuples) > max_tuples_per_clip:
                tuples = [tuples[i] for i in rng.choice(len(tuples), max_tuples_per_clip, replace=False)]
            for s, n in tuples:
                past.append(shot[s:s + k])
                nxt.append(shot[s + k])
                desired.append(shot[s + n - 1])
        if not past:
            raise DatasetError(f"no viewpoint tuples: clips shorter than K+1={k + 1} frames or all invalid")
        self.tensors = {"shot_past": torch.from_numpy(np.stack(past)),          # (N, K, 5)
                        "shot_desired": torch.from_numpy(np.stack(desired)),    # (N, 5)
                        "shot_next": torch.from_numpy(np.stack(nxt))}           # (N, 5)

    @classmethod
    def from_spec(cls, episodes: list[Episode], window_spec: dict[str, Any], **kw: Any) -> "ViewpointData":
        """K = `history` and `min_window` from the model's window_spec (ViewpointLSTM.window_spec)."""
        k, min_window = _spec(window_spec, "shot_tuple", ("history", "min_window"), cls.__name__)
        return cls(episodes, k, min_window, **kw)


class PlannerData(WindowSet):
    """ConvLSTM windows: M observed frames (image, keypoint maps, flow) and the next N frames' maps.

    Windows are sliced from the episodes on demand (images would not fit in memory as windows)."""

    KEYS = {"image": "observation.image", "keypoint_maps": "observation.keypoint_maps",
            "flow": "observation.flow"}

    def __init__(self, episodes: list[Episode], m: int, n: int, flip: bool = True):
        self.episodes = list(episodes) + ([flip_episode(e) for e in episodes] if flip else [])
        self.n_source = len(episodes)
        self.past = list(range(-m + 1, 1))
        self.future = list(range(1, n + 1))
        for ep in self.episodes:
            img = ep.data["observation.image"]
            if img.shape[-1] == 3:                                             # (T, H, W, 3) → (T, 3, H, W)
                ep.data["observation.image"] = np.ascontiguousarray(img.transpose(0, 3, 1, 2))
        self.index = [(i, int(t)) for i, ep in enumerate(self.episodes)
                      for t in valid_starts(ep, self.past + self.future)]
        if not self.index:
            raise DatasetError(f"no planner windows of {m}+{n} frames in {len(episodes)} clips")

    @classmethod
    def from_spec(cls, episodes: list[Episode], window_spec: dict[str, Any], **kw: Any) -> "PlannerData":
        """M = `n_input`, N = `n_output` from the model's window_spec (ConvLSTMPlanner.window_spec)."""
        m, n = _spec(window_spec, "frame_window", ("n_input", "n_output"), cls.__name__)
        return cls(episodes, m, n, **kw)

    def __len__(self) -> int:
        return len(self.index)

    def normalization_batches(self):
        """Each training frame once, per episode (B=1): {"image" (1, T, 3, H, W) in [0, 1], "flow"
        (1, T, 2, h, w), "frame_valid" (1, T) where the clip has it}. Windows repeat every frame M + N times and the mirrored copies change neither
        the RGB means nor the flow RMS, so these frames give the statistics at a fraction of the cost."""
        for ep in self.episodes[:self.n_source]:
            img = torch.from_numpy(ep.data[self.KEYS["image"]])
            b = {"image": (img.float() / 255.0 if img.dtype == torch.uint8 else img.float())[None],
                 "flow": torch.from_numpy(ep.data[self.KEYS["flow"]]).float()[None]}
            if "frame_valid" in ep.data:  # the planner cuts its own windows for its flow kernel
                b["frame_valid"] = torch.from_numpy(np.asarray(ep.data["frame_valid"], bool))[None]
            yield b

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        cols: dict[str, list[np.ndarray]] = {}
        for i in idx.tolist():
            e, t = self.index[i]
            ep = self.episodes[e]
            for name, key in self.KEYS.items():
                cols.setdefault(name, []).append(window(ep, key, t, self.past)[0])
            for name in ("keypoint_maps", "flow"):
                cols.setdefault("future_" + name, []).append(window(ep, self.KEYS[name], t, self.future)[0])
        b = {k: torch.from_numpy(np.stack(v)) for k, v in cols.items()}
        img = b["image"]
        b["image"] = img.float() / 255.0 if img.dtype == torch.uint8 else img.float()  # (B, M, 3, 160, 320)
        for k in ("keypoint_maps", "flow", "future_keypoint_maps", "future_flow"):
            b[k] = b[k].float()                                               # (B, M|N, C, 20, 40)
        return b


def _pad_snippets(items: list[tuple[np.ndarray, np.ndarray]]):
    s_max = max(len(fg) for fg, _ in items)
    B = len(items)
    fg_out = np.zeros((B, s_max) + items[0][0].shape[1:], np.float32)
    bg_out = np.zeros((B, s_max) + items[0][1].shape[1:], np.float32)
    mask = np.zeros((B, s_max), bool)
    for i, (fg, bg) in enumerate(items):
        fg_out[i, :len(fg)], bg_out[i, :len(bg)], mask[i, :len(fg)] = fg, bg, True
    return torch.from_numpy(fg_out), torch.from_numpy(bg_out), torch.from_numpy(mask)


class StyleData(WindowSet):
    """Style classification samples: whole single-style clips (and, for training, random temporal
    crops of at least `min_snippets` snippets), as padded snippet sequences with a mask."""

    def __init__(self, episodes: list[Episode], flip: bool = True, crops_per_clip: int = 0,
                 min_snippets: int = 4, seed: int = 0, snippet_length: int = SNIPPET_LENGTH,
                 snippet_stride: int = SNIPPET_STRIDE, mixed_segments: bool = False):
        """`mixed_segments`: each labelled segment of a mixed clip (its frames of one style, >= 2 snippets)
        is a sample too: short single-style parts, what a mixed demo's segmentation classifies."""
        rng = np.random.default_rng(seed)
        items, labels, clip_ids = [], [], []
        eps = [e for e in episodes if e.single_style is not None]
        if not eps:
            raise DatasetError("no single-style clips for style training")
        if mixed_segments:  # parts of at least two snippets
            two = snippet_last_frame(1, snippet_length, snippet_stride) + 1
            eps += [part for e in episodes if e.single_style is None for part in segment_episodes(e, two)]
        eps = eps + ([flip_episode(e) for e in eps] if flip else [])
        for ep in eps:
            fg, bg = fg_bg_snippets(ep, snippet_length, snippet_stride)
            variants = [(fg, bg)]
            for _ in range(crops_per_clip):
                if len(fg) > min_snippets:
                    n = int(rng.integers(min_snippets, len(fg) + 1))
                    s = int(rng.integers(0, len(fg) - n + 1))
                    variants.append((fg[s:s + n], bg[s:s + n]))
            for v in variants:
                items.append(v)
                labels.append(ep.single_style)
                clip_ids.append(ep.clip_id)
        fg, bg, mask = _pad_snippets(items)
        self.clip_ids = clip_ids
        self.tensors = {"fg_snippets": fg, "bg_snippets": bg, "snippet_mask": mask,   # (N, S, 8, 6) ...
                        "style": torch.tensor(labels, dtype=torch.int64)}

    @classmethod
    def from_spec(cls, episodes: list[Episode], window_spec: dict[str, Any], **kw: Any) -> "StyleData":
        """Snippet length / stride from the model's window_spec (StyleExtractor.window_spec)."""
        length, stride = _spec(window_spec, "episode", ("snippet_length", "snippet_stride"), cls.__name__)
        return cls(episodes, snippet_length=length, snippet_stride=stride, **kw)


def segment_episodes(ep: Episode, min_frames: int) -> list[Episode]:
    """The labelled segments of a mixed clip (runs of one style id >= 0 in `style`, at least `min_frames`
    long) as single-style episodes `<clip_id>#<k>`."""
    if "style" not in ep.data:
        return []
    out = []
    for k, (a, b, sid) in enumerate(label_runs(ep.data["style"])):
        if sid >= 0 and b - a >= min_frames:
            out.append(Episode(ep.index, f"{ep.clip_id}#{k}", ep.split, [STYLE_NAMES[sid]],
                               {key: v[a:b] for key, v in ep.data.items()}))
    return out


def label_runs(labels: Sequence[int]) -> list[tuple[int, int, int]]:
    """Runs of equal labels as (start, end exclusive, label)."""
    labels = np.asarray(labels)
    if len(labels) == 0:
        return []
    cut = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts, ends = np.concatenate([[0], cut]), np.concatenate([cut, [len(labels)]])
    return [(int(a), int(b), int(labels[a])) for a, b in zip(starts, ends)]


def _style_runs(ep: Episode, n_snippets: int, length: int, stride: int) -> list[tuple[int, np.ndarray]]:
    """(style id, snippet indices) of each run of snippets whose last frame has one style: one run for a
    single-style clip, one per segment of a mixed clip."""
    if ep.single_style is not None:
        return [(ep.single_style, np.arange(n_snippets))]
    labels = np.asarray(ep.data["style"])[snippet_last_frame(np.arange(n_snippets), length, stride)]
    return [(sid, np.arange(a, b)) for a, b, sid in label_runs(labels)]


#: a DAgger rollout's corrective label per state (eval/flight/rollouts.py), the target in place of the next motion
EXPERT_KEY = "action.camera_motion_expert"


def _turn(motion: np.ndarray) -> float:
    """Sum of the yaw rate ω_y over (T, 7) motions: its sign is the sense of turning (a mirror negates it)."""
    return float(np.nansum(np.asarray(motion)[:, 1]))


def needs_dense_windows(content_stride: int | None, snippet_stride: int, unroll: int = 1) -> bool:
    """Whether `MotionData` slices the dense 8-frame windows (`fg_dense` / `bg_dense`) of its content: states
    between snippets (`content_stride`) or unrolled decisions a frame apart (`unroll` > 1)."""
    return (content_stride is not None and int(content_stride) != snippet_stride) or int(unroll) > 1


class MotionData(WindowSet):
    """Meta-learning pairs of thesis Eq. 4.15: a content clip and a style clip of the same style; each
    content snippet is matched to a style snippet by DTW on the concatenated snippet embeddings of the
    frozen style extractor (`mimicam.models.matching.matched_index`: the first match on the path).
    Current motion = label at the snippet's last frame, previous motion the one before, target the next one;
    a content clip with `target_key` (a DAgger rollout, eval/flight/rollouts.py) has its own target per
    state there (the motion back to the scripted camera's path) in place of the next flown motion.

    `embeddings` = {clip_id: {"fg": (S, 64), "bg": (S, 128), "style": (160,)}} of every single-style
    clip (and, with `flip`, of its mirrored copy `clip_id~flip`), computed beforehand by the embedding
    step (`StyleExtractor.embed_clip`, `mimicam.train.data.style_embeddings`); this class only slices.
    """

    def __init__(self, episodes: list[Episode], embeddings: dict[str, dict[str, np.ndarray]],
                 pairs_per_clip: int = 2, flip: bool = True, seed: int = 0,
                 motion_key: str = "action.camera_motion", demos: list[Episode] | None = None,
                 snippet_length: int = SNIPPET_LENGTH, snippet_stride: int = SNIPPET_STRIDE,
                 target_key: str = EXPERT_KEY, rollout_pairs: int | None = None,
                 mixed_content: bool = False, content_stride: int | None = None,
                 turn_aligned: Sequence[int] = (), unroll: int = 1):
        """Content snippets come from `episodes`, their style (demo) videos from `demos` (default: the
        same episodes; e.g. validation clips as content with training clips as demos). `rollout_pairs`:
        demos per content clip that has its own targets (a rollout; None: `pairs_per_clip`).
        `mixed_content`: mixed clips are content too, each run of snippets whose last frame has one style
        paired with demos of that style (a snippet just after a change still carries the previous style's
        motion: the states a one-shot policy meets when the demo's style changes, or at a start from rest).
        `content_stride` (None: the snippet stride): a content state every this many frames, each the
        8-frame window ending there (the decision rate onboard is every frame); embeddings then need
        "fg_dense" / "bg_dense" (T - 7 windows, `train.data.style_embeddings(dense=True)`), and the matched style snippet is
        shifted by the same number of frames.
        `turn_aligned`: style ids (`geometry.FREE_TURN_STYLES`) whose demo is taken as the copy, original or
        mirrored (when `flip` put both in the pool), that turns the same way as the content's run (the sum
        of its yaw rate ω_y), so that the demo's sense of turning tells which way to turn.
        `unroll` > 1 (the model's window_spec): each pair also holds the next unroll - 1 decisions, a frame
        apart as onboard (`unroll_fg_embed` / `unroll_bg_embed` (unroll - 1, *) of the dense windows,
        `unroll_demo_motion` the demo's motion a frame on, `unroll_size` the measured size, `unroll_target`
        the motion after); a pair without them (at a clip's end) is left out."""
        rng = np.random.default_rng(seed)
        unroll = int(unroll)
        aligned = {int(s) for s in turn_aligned}

        flipped: dict[int, Episode] = {}  # one mirrored copy per clip, shared by content and demo pools

        def mirror(e: Episode) -> Episode:
            if id(e) not in flipped:
                flipped[id(e)] = flip_episode(e)
            return flipped[id(e)]

        def single(pool: list[Episode]) -> list[Episode]:
            pool = [e for e in pool if e.single_style is not None]
            return pool + ([mirror(e) for e in pool] if flip else [])

        eps = single(episodes)
        demo_eps = eps if demos is None else single(demos)
        if mixed_content:
            mixed = [e for e in episodes if e.single_style is None and "style" in e.data
                     and (np.asarray(e.data["style"]) >= 0).all()]
            eps = eps + mixed + ([mirror(e) for e in mixed] if flip else [])
        step = snippet_stride if content_stride is None else int(content_stride)
        if not 1 <= step <= snippet_stride:
            raise ValueError(f"MotionData: content_stride must be 1..{snippet_stride} (the snippet stride), got {step}")
        missing = sorted({e.clip_id for e in eps + demo_eps} - set(embeddings))
        if missing:
            raise MissingEmbeddings(f"no style embeddings for clips {missing[:5]}{' ...' if len(missing) > 5 else ''}: "
                               "compute them for these episodes (with flip) with mimicam.train.data.style_embeddings")
        by_style: dict[int, list[Episode]] = {}
        for e in demo_eps:
            by_style.setdefault(e.single_style, []).append(e)
        by_id = {e.clip_id: e for e in demo_eps}
        demo_turn = {e.clip_id: _turn(e.data[motion_key]) for e in demo_eps} if aligned else {}

        def same_turn(style: Episode, content_turn: float) -> Episode:
            other = by_id.get(style.clip_id[:-len(FLIP_SUFFIX)] if style.clip_id.endswith(FLIP_SUFFIX)
                              else style.clip_id + FLIP_SUFFIX)
            return style if other is None or demo_turn[style.clip_id] * content_turn >= 0 else other
        cols: dict[str, list[np.ndarray]] = {}

        def add(**kw: np.ndarray) -> None:
            for k, v in kw.items():
                cols.setdefault(k, []).append(v)

        for content in eps:
            ce = embeddings[content.clip_id]
            if needs_dense_windows(step, snippet_stride, unroll) and "fg_dense" not in ce:
                raise MissingEmbeddings(f"clip {content.clip_id}: content_stride {step} / unroll {unroll} needs its dense window "
                                        "embeddings (mimicam.train.data.style_embeddings(dense=True))")
            # target of the state at t: the next flown motion, or a rollout's own label of that state
            own = target_key in content.data
            n_pairs = pairs_per_clip if not own or rollout_pairs is None else int(rollout_pairs)
            mc = content.data[motion_key]
            target = content.data[target_key] if own else mc[1:]
            ok = content.data["frame_valid"] if own and "frame_valid" in content.data else np.ones(len(mc), bool)
            for sid, snips in _style_runs(content, len(ce["fg"]), snippet_length, snippet_stride):
                partners = [e for e in by_style.get(sid, []) if e.clip_id.split("~")[0] != content.clip_id.split("~")[0]]
                if sid in aligned:
                    lo = max(snippet_last_frame(int(snips[0]), snippet_length, snippet_stride) - snippet_length + 1, 0)
                    content_turn = _turn(target[lo:snippet_last_frame(int(snips[-1]), snippet_length, snippet_stride) + 1])
                for j in rng.choice(len(partners), min(n_pairs, len(partners)), replace=False) if partners else []:
                    style = partners[int(j)]
                    if sid in aligned:
                        style = same_turn(style, content_turn)
                    se = embeddings[style.clip_id]
                    match = matched_index(match_videos(ce["fg"][snips], ce["bg"][snips], se["fg"], se["bg"]), len(snips))
                    ms = style.data[motion_key]
                    for a, b in zip(snips.tolist(), match.tolist()):
                        for shift in range(0, snippet_stride, step):
                            ta = snippet_last_frame(a, snippet_length, snippet_stride) + shift
                            tb = snippet_last_frame(int(b), snippet_length, snippet_stride) + shift
                            if ta >= len(target) or tb + 1 >= len(ms) or not ok[ta]:
                                continue
                            if not (np.isfinite(mc[ta - 1:ta + 1]).all() and np.isfinite(target[ta]).all()
                                    and np.isfinite(ms[tb - 1:tb + 2]).all()):
                                continue
                            w = ta - snippet_length + 1  # the window ending at ta
                            fg_e = ce["fg"][a] if shift == 0 else ce["fg_dense"][w]
                            bg_e = ce["bg"][a] if shift == 0 else ce["bg_dense"][w]
                            more: dict[str, np.ndarray] = {}
                            if unroll > 1:
                                js = np.arange(1, unroll)
                                if (ta + js[-1] >= len(target) or tb + js[-1] >= len(ms) or not ok[ta + js].all()
                                        or not (np.isfinite(target[ta + js]).all() and np.isfinite(ms[tb + js]).all()
                                                and np.isfinite(mc[ta + js, 6]).all())):
                                    continue
                                more = {"unroll_fg_embed": ce["fg_dense"][w + js], "unroll_bg_embed": ce["bg_dense"][w + js],
                                        "unroll_demo_motion": ms[tb + js], "unroll_size": mc[ta + js, 6],
                                        "unroll_target": target[ta + js]}
                            add(style_feature=se["style"], fg_embed=fg_e, bg_embed=bg_e,
                                motion_prev=mc[ta - 1], motion=mc[ta], motion_next=target[ta],
                                style_fg_embed=se["fg"][b], style_bg_embed=se["bg"][b],
                                style_motion_prev=ms[tb - 1], style_motion=ms[tb], style_motion_next=ms[tb + 1],
                                style_id=np.int64(sid), **more)
        if not cols:
            raise DatasetError("no motion-predictor pairs: each style needs at least two clips")
        self.tensors = {k: torch.from_numpy(np.stack(v).astype(np.int64 if k == "style_id" else np.float32))
                        for k, v in cols.items()}

    @classmethod
    def from_spec(cls, episodes: list[Episode], embeddings: dict[str, dict[str, np.ndarray]],
                  window_spec: dict[str, Any], **kw: Any) -> "MotionData":
        """Snippet length / stride from the model's window_spec (MotionPredictor.window_spec)."""
        length, stride = _spec(window_spec, "pair", ("snippet_length", "snippet_stride"), cls.__name__)
        return cls(episodes, embeddings, snippet_length=length, snippet_stride=stride,
                   unroll=int(window_spec.get("unroll", 1)), **kw)


def motion_train_val(train: list[Episode], val: list[Episode], embeddings: dict[str, dict[str, np.ndarray]],
                     window_spec: dict[str, Any], pairs_per_clip: int, flip: bool, seed: int,
                     root: str | Path = "", extra_content: Sequence[Episode] = (),
                     rollout_pairs: int | None = None, mixed_content: bool = False,
                     content_stride: int | None = None, val_demos: Sequence[Episode] | None = None,
                     turn_aligned: Sequence[int] = ()) -> dict[str, MotionData]:
    """Training pairs among the training clips; validation pairs with each validation clip as content
    and the validation + training clips of its style as demos (a style rarely has two val clips;
    `val_demos`: these instead of `train`, e.g. the whole split when `train` is a subset of it).
    Falls back to validating on the training pairs, with a warning, when there are no val clips.
    `embeddings` must hold the training clips' mirrored copies when `flip`. `extra_content`: clips that are
    training content only, never demos (DAgger rollouts), each paired with `rollout_pairs` demos (None:
    `pairs_per_clip`). `mixed_content` / `content_stride`: the training pairs' (`MotionData`); validation
    keeps the snippet stride and single-style content. `turn_aligned`: the training pairs' (`MotionData`;
    validation pairs have no mirrors to choose from)."""
    extra = list(extra_content)
    train_set = MotionData.from_spec(train + extra, embeddings, window_spec, pairs_per_clip=pairs_per_clip,
                                     flip=flip, seed=seed, demos=train if extra else None,
                                     rollout_pairs=rollout_pairs, mixed_content=mixed_content,
                                     content_stride=content_stride, turn_aligned=turn_aligned)
    try:
        # seed 0: the validation pairs are the dataset's, not the run's (seeds and subsets compare)
        val_set = MotionData.from_spec(val, embeddings, window_spec, pairs_per_clip=pairs_per_clip, flip=False,
                                       seed=0, demos=val + list(train if val_demos is None else val_demos))
    except MissingEmbeddings:
        raise
    except DatasetError as e:
        warnings.warn(f"dataset {root}: no validation pairs ({e}); validating on the training pairs")
        val_set = MotionData.from_spec(train, embeddings, window_spec, pairs_per_clip=pairs_per_clip, flip=False,
                                       seed=seed)
    return {"train": train_set, "val": val_set}


def style_name(i: int) -> str:
    return STYLE_NAMES[i] if 0 <= i < len(STYLE_NAMES) else "random"
