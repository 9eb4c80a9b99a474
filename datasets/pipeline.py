"""The dataset build as a chain of named stages, each skipping clips it has already done.

Every stage reads the caches of the stages before it and writes one cache per clip under
`<build_root>/stages/<stage name>/`, atomically (temp file + rename), so an interrupted build loses
nothing and a rerun picks up where it stopped. A clip that cannot succeed raises `ClipRejected`
with a reason; the runner reports it and goes on with the other clips.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


class ClipRejected(Exception):
    """A clip that a stage cannot process; the message names the file and the reason."""

    def __init__(self, clip_id: str, stage: str, reason: str):
        super().__init__(f"clip {clip_id!r} rejected at stage {stage!r}: {reason}")
        self.clip_id, self.stage, self.reason = clip_id, stage, reason


@dataclass
class ClipRef:
    """One input clip: a synthetic clip folder, a video file or a folder of frames."""

    clip_id: str
    path: str                     # video file, frames folder, or synthetic clip folder
    kind: str                     # "synthetic" | "video" | "frames"
    source: str = ""              # human-readable origin, stored in the dataset metadata
    gt_path: str | None = None    # synthetic: <clip>/gt.npz
    meta: dict[str, Any] = field(default_factory=dict)  # synthetic: meta.json contents

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Stage:
    """Base class of a named build stage. Subclasses set `name` and implement `run`."""

    name: str = "stage"
    suffix: str = ".npz"

    def output_path(self, build_root: Path, clip_id: str) -> Path:
        return Path(build_root) / "stages" / self.name / f"{clip_id}{self.suffix}"

    def done(self, build_root: Path, clip_id: str) -> bool:
        return self.output_path(build_root, clip_id).exists()

    def run(self, clip: ClipRef, build_root: Path) -> dict[str, Any]:
        """Process one clip, write its cache atomically, return a small summary dict."""
        raise NotImplementedError


def atomic_save_npz(path: Path, **arrays: Any) -> None:
    """Write an .npz so that `path` either does not exist or is complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """Load a stage cache fully into memory (closing the file)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
