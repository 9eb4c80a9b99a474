"""Per-stage training data: which windows each stage trains on, built from the LeRobot dataset.

Each builder returns {"train": WindowSet, "val": WindowSet}; the loop only sees those. The window
shape (K / min_window, M / N, snippet length / stride) is the model's: the loop passes
`window_spec=model.window_spec` to the builder, which hands it to the windows' `from_spec`.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mimicam.datasets import windows as W
from mimicam.datasets.geometry import FREE_TURN_STYLES, OTHER, OTHER_ID, STYLE_NAMES
from mimicam.models.style_extractor import clip_snippets


def clip_subset(episodes: Sequence[W.Episode], n: int | None, seed: int = 0) -> list[W.Episode]:
    """`n` of the clips, the same share of each style (single-style clips by their style, mixed clips as
    one more group), drawn with `seed`; None: all of them. The learning curve against the number of
    training clips (eval/curves.py) trains on these."""
    eps = list(episodes)
    if n is None or n >= len(eps):
        return eps
    if int(n) < 1:
        raise W.DatasetError(f"max_train_clips must be >= 1 (or null: every clip), got {n}")
    rng = np.random.default_rng(seed)
    groups: dict[int, list[W.Episode]] = {}
    for e in eps:
        s = e.single_style
        groups.setdefault(len(STYLE_NAMES) if s is None else int(s), []).append(e)  # mixed: the last group
    queues = [[g[i] for i in rng.permutation(len(g))] for _, g in sorted(groups.items())]
    picked: list[W.Episode] = []
    while len(picked) < n:  # round robin over the styles: each keeps its share as n shrinks
        for q in queues:
            if q and len(picked) < n:
                picked.append(q.pop(0))
    return sorted(picked, key=lambda e: e.index)


def _episodes(root: str, repo_id: str, keys: list[str] | None, exclude_styles: Sequence[int] = (),
              max_train_clips: int | None = None, seed: int = 0, extra: bool = False):
    """Training and validation clips; `exclude_styles`: drop every clip with a frame of those styles
    (held-out-style runs: the style is never seen, mixed clips included); `max_train_clips`: train on
    that many of the training clips (`clip_subset`; validation keeps all of its clips). Returns (train,
    val, the whole training split); `extra`: a dataset trained on besides the run's own (no warning when it
    has no validation clips: they are not used)."""
    eps = W.load_episodes(Path(root), repo_id, keys=keys)
    ex = sorted({int(s) for s in exclude_styles})
    if ex:
        eps = [e for e in eps if not np.isin(e.data["style"], ex).any()]
    every = [e for e in eps if e.split == "train"]
    train = clip_subset(every, max_train_clips, seed)
    val = [e for e in eps if e.split == "val"]
    if not train:
        raise W.DatasetError(f"dataset {root} has no training clips"
                             + (f" outside the held-out styles {ex}" if ex else ""))
    if not val and not extra:
        warnings.warn(f"dataset {root} has no validation clips; validating on the training clips")
        val = train
    return train, val, every


def _clips(train: Sequence[W.Episode], val: Sequence[W.Episode], every: Sequence[W.Episode]) -> dict[str, Any]:
    """What a builder trained on, for the checkpoint's `run` block (train/loop.py): clip counts and
    whether `max_train_clips` left some training clips out."""
    return {"train": len(train), "val": len(val), "subset": len(train) < len(every)}


def viewpoint(root: str, repo_id: str, window_spec: dict[str, Any], flip: bool = True,
              max_tuples_per_clip: int | None = None, seed: int = 0,
              exclude_styles: Sequence[int] = (), max_train_clips: int | None = None) -> dict[str, Any]:
    """Shot tuples (s_≤t, s_d → s_e) of thesis §4.2; K and min_window from the model's window_spec."""
    train, val, every = _episodes(root, repo_id, ["observation.shot", "frame_valid", "style"], exclude_styles,
                                  max_train_clips, seed)
    kw = {"max_tuples_per_clip": max_tuples_per_clip, "seed": seed}
    return {"train": W.ViewpointData.from_spec(train, window_spec, flip=flip, **kw),
            "val": W.ViewpointData.from_spec(val, window_spec, flip=False, **kw),
            "clips": _clips(train, val, every)}


def planner(root: str, repo_id: str, window_spec: dict[str, Any], flip: bool = True,
            exclude_styles: Sequence[int] = (), max_train_clips: int | None = None,
            seed: int = 0) -> dict[str, Any]:
    """M observed + N future frames of maps for the ConvLSTM planner (thesis §4.3); M, N from the
    model's window_spec."""
    keys = ["observation.image", "observation.keypoint_maps", "observation.flow", "frame_valid", "style"]
    train, val, every = _episodes(root, repo_id, keys, exclude_styles, max_train_clips, seed)
    return {"train": W.PlannerData.from_spec(train, window_spec, flip=flip),
            "val": W.PlannerData.from_spec(val, window_spec, flip=False),
            "clips": _clips(train, val, every)}


def style(root: str, repo_id: str, window_spec: dict[str, Any], flip: bool = True, crops_per_clip: int = 4,
          min_snippets: int = 4, seed: int = 0, exclude_styles: Sequence[int] = (),
          mixed_segments: bool = False, max_train_clips: int | None = None,
          extra_roots: Sequence[str] = (), other_roots: Sequence[str] = ()) -> dict[str, Any]:
    """Snippet sequences of single-style clips for the style extractor (thesis §4.4); `exclude_styles`:
    the held-out styles, never seen; `mixed_segments`: the training split's mixed clips' labelled
    segments as samples too (`W.StyleData`); `extra_roots`: built datasets (of `repo_id`) whose training
    clips are trained on as well (another rendered world), validation staying `root`'s; `other_roots`:
    built datasets of clips of no style (`dataset=synthetic_other`), trained and validated on as the sixth
    class `geometry.OTHER` (the model needs `n_styles: 6`)."""
    keys = ["observation.fg", "observation.bg_motion", "style"]
    train, val, every = _episodes(root, repo_id, keys, exclude_styles, max_train_clips, seed)
    for i, extra in enumerate(extra_roots):
        more = _episodes(str(extra), repo_id, keys, exclude_styles, max_train_clips, seed, extra=True)[0]
        train = train + [dataclasses.replace(e, clip_id=f"extra{i}/{e.clip_id}") for e in more]
    for i, other in enumerate(other_roots):
        more_train, more_val, _ = _episodes(str(other), repo_id, keys, (), max_train_clips, seed, extra=True)
        train = train + _as_other(more_train, other, f"other{i}")
        val = val + _as_other(more_val, other, f"other{i}")
    return {"train": W.StyleData.from_spec(train, window_spec, flip=flip, crops_per_clip=crops_per_clip,
                                           min_snippets=min_snippets, seed=seed, mixed_segments=mixed_segments),
            "val": W.StyleData.from_spec(val, window_spec, flip=False, crops_per_clip=0,
                                         min_snippets=min_snippets, seed=seed),
            "clips": _clips(train, val, every)}


def _as_other(episodes: Sequence[W.Episode], root: str, tag: str) -> list[W.Episode]:
    """Clips of no style (style id -1 in every frame) relabelled `geometry.OTHER_ID`; a clip of a style
    in an `other_roots` dataset is an error naming it (the root is not a dataset of no-style clips)."""
    out = []
    for e in episodes:
        if (e.data["style"] >= 0).any():
            raise W.DatasetError(f"recipe.data.other_roots: {root} clip {e.clip_id!r} ({'+'.join(e.styles)}) has "
                                 f"style frames; other_roots takes clips of no style (dataset=synthetic_other)")
        data = dict(e.data, style=np.full_like(e.data["style"], OTHER_ID))
        out.append(dataclasses.replace(e, clip_id=f"{tag}/{e.clip_id}", styles=[OTHER], data=data))
    return out


def style_extractor(style_ckpt: str | Path) -> Any:
    """The frozen style extractor of a recipe=style checkpoint (folder or its root), checked."""
    from mimicam.core.checkpoint import load_model

    if not style_ckpt:
        raise W.DatasetError("recipe=motion needs a trained style extractor: pass "
                             "recipe.data.style_ckpt=<checkpoint dir of recipe=style>")
    style_model = load_model(style_ckpt)
    if not hasattr(style_model, "embed_clip"):
        raise W.DatasetError(f"{style_ckpt} is a {type(style_model).__name__}, not a style extractor "
                             "(it has no embed_clip)")
    return style_model


def style_embeddings(style: Any, episodes: Sequence[W.Episode], flip: bool = True, mixed: bool = False,
                     dense: bool = False) -> dict[str, dict[str, np.ndarray]]:
    """The motion stage's embedding step: {clip_id: {"fg": (S, 64), "bg": (S, 128), "style": (160,)}}
    of every single-style clip (`mixed`: mixed clips too), and with `flip` of its mirrored copy
    `clip_id~flip`, from a frozen style extractor (`style`: a loaded StyleExtractor or its checkpoint).
    `dense`: also "fg_dense" (T - 7, 64) / "bg_dense" (T - 7, 128), the 8-frame window ending at every
    frame (`MotionData(content_stride=...)`). What `MotionData` slices."""
    model = style if hasattr(style, "embed_clip") else style_extractor(style)
    keys = ("observation.fg", "observation.bg_motion")
    length = model.window_spec["snippet_length"]
    out: dict[str, dict[str, np.ndarray]] = {}
    for ep in episodes:
        if ep.single_style is None and not mixed:
            continue
        for e in (ep, W.flip_episode(ep, keys)) if flip else (ep,):
            if e.clip_id not in out:
                out[e.clip_id] = model.embed_clip(*(e.data[k] for k in keys))
                if dense:
                    fg, bg = clip_snippets(*(e.data[k] for k in keys), length, 1)  # (T - 7, 8, ...)
                    with torch.no_grad():
                        fg_e, bg_e = model.embed_snippets(torch.from_numpy(fg)[None], torch.from_numpy(bg)[None])
                    out[e.clip_id] |= {"fg_dense": fg_e[0].numpy(), "bg_dense": bg_e[0].numpy()}
    return out


def rollouts(roots: Sequence[str], exclude_styles: Sequence[int] = ()) -> list[W.Episode]:
    """The DAgger rollouts of `mimicam-eval task=rollouts` (eval/flight/rollouts.py) under `roots`, as
    extra training content clips (their ids made unique per root)."""
    keys = ["observation.fg", "observation.bg_motion", "action.camera_motion", W.EXPERT_KEY, "style",
            "frame_valid"]
    out = []
    for i, r in enumerate(roots or ()):
        for e in W.load_episodes(Path(r), "mimicam/rollouts", keys=keys):
            if not np.isin(e.data["style"], [int(s) for s in exclude_styles]).any():
                e.clip_id = f"{e.clip_id}@{i}"
                out.append(e)
    return out


def motion(root: str, repo_id: str, style_ckpt: str, window_spec: dict[str, Any], pairs_per_clip: int = 3,
           flip: bool = True, seed: int = 0, exclude_styles: Sequence[int] = (),
           extra_roots: Sequence[str] = (), rollout_pairs: int | None = None, mixed_content: bool = False,
           content_stride: int | None = None, max_train_clips: int | None = None,
           turn_aligned: bool = False) -> dict[str, Any]:
    """DTW-matched content/style snippet pairs (thesis Eq. 4.15) from a frozen style extractor; snippet
    length / stride from the predictor's window_spec (they must be the extractor's). `extra_roots`: DAgger
    rollout datasets whose states join the training content (their demos stay the dataset's clips).
    `mixed_content` / `content_stride`: training content from mixed clips too / a state every this many
    frames (`MotionData`; validation keeps the thesis' pairs). `turn_aligned`: in the styles of
    `geometry.FREE_TURN_STYLES` each training demo turns the way its content does (`MotionData`)."""
    style_model = style_extractor(style_ckpt)
    own = {k: style_model.window_spec[k] for k in ("snippet_length", "snippet_stride")}
    if own != {k: window_spec.get(k) for k in own}:
        raise W.DatasetError(f"the motion model's snippets {dict(window_spec)} are not the style extractor's "
                             f"{own} ({style_ckpt})")
    keys = ["observation.fg", "observation.bg_motion", "action.camera_motion", "style"]
    train, val, every = _episodes(root, repo_id, keys, exclude_styles, max_train_clips, seed)
    extra = rollouts(extra_roots, exclude_styles)
    unroll = int(window_spec.get("unroll", 1))
    dense = W.needs_dense_windows(content_stride, own["snippet_stride"], unroll)
    taken = {e.clip_id for e in train}
    left_out = [e for e in every if e.clip_id not in taken]
    embeddings = style_embeddings(style_model, train + extra, flip, mixed=mixed_content, dense=dense) \
        | style_embeddings(style_model, val + left_out, flip=False,
                           dense=W.needs_dense_windows(None, own["snippet_stride"], unroll))  # validation: snippet stride
    # validation pairs: the whole training split's clips as demos, whatever the subset, so a learning
    # curve's runs validate on the same pairs
    return W.motion_train_val(train, val, embeddings, window_spec, pairs_per_clip, flip, seed, root, extra,
                              rollout_pairs, mixed_content=mixed_content, content_stride=content_stride,
                              val_demos=every,
                              turn_aligned=[STYLE_NAMES.index(s) for s in FREE_TURN_STYLES] if turn_aligned else ()) \
        | {"clips": _clips(train, val, every)}
