"""Guard: run from the repository root, `datasets` must still be HuggingFace's package."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_datasets_is_huggingface_from_repo_root():
    code = (
        "import datasets, lerobot; "
        "from lerobot.datasets.lerobot_dataset import LeRobotDataset; "
        "print(datasets.__file__)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    path = Path(out.stdout.strip().splitlines()[-1])
    assert "site-packages" in path.parts, path
    assert REPO / "datasets" not in path.parents


def test_no_init_files_in_top_level_folders():
    for folder in ("configs", "core", "datasets", "models", "train", "eval", "export", "tests"):
        found = list((REPO / folder).rglob("__init__.py"))
        assert not found, f"namespace folders must not hold __init__.py: {found}"


def test_mimicam_subpackages_map_to_folders():
    import mimicam.core.checkpoint as checkpoint
    import mimicam.datasets.geometry as geometry

    assert Path(geometry.__file__).resolve() == REPO / "datasets" / "geometry.py"
    assert Path(checkpoint.__file__).resolve() == REPO / "core" / "checkpoint.py"
