"""A tiny synthetic dataset, rendered and built on demand (for notebooks and smoke tests).

`ensure_debug_data(root)` renders `n_clips` short clips with `mimicam-synth`'s code and builds them
with `mimicam-build`'s code into `root/synthetic` and `root/built/lerobot`, skipping whatever already
exists, so a second call costs nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")


def compose(config_name: str, overrides: list[str]):
    """Compose one of Mimicam's Hydra configs outside a Hydra app."""
    from hydra import compose as _compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return _compose(config_name=config_name, overrides=overrides)


def ensure_debug_data(root: str | Path, n_clips: int = 10, clip_seconds: float = 6.0, width: int = 640,
                      height: int = 480, pose_source: str = "gt", seed: int = 0, workers: int = 1,
                      progress: bool = False) -> dict[str, Path]:
    """Render and build a small dataset of all five styles; returns its folders."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from mimicam.datasets.build import run_from_config
    from mimicam.datasets.synthetic.main import run as synth_run

    root = Path(root)
    synth, built = root / "synthetic", root / "built"
    size = [f"size.n_clips={n_clips}", f"size.clip_seconds={clip_seconds}", f"size.width={width}",
            f"size.height={height}", f"size.workers={workers}", f"seed={seed}"]
    if not (synth / "manifest.json").exists():
        synth_run(compose("synth", size + [f"out_dir={synth}", f"progress={progress}"]))
    if not (built / "lerobot" / "meta" / "info.json").exists():
        cfg = compose("build", size + [f"paths.synthetic={synth}", f"build_root={built}", f"progress={progress}",
                                       f"dataset.stages.camera.pose_source={pose_source}"])
        run_from_config(cfg)
    return {"synthetic": synth, "built": built, "lerobot": built / "lerobot"}
