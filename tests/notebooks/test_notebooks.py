"""Every notebook runs top to bottom (nbclient) on a small debug dataset."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))


@pytest.fixture(scope="module")
def nb_data(tmp_path_factory):
    from mimicam.eval.debug_data import ensure_debug_data

    root = tmp_path_factory.mktemp("nbdata")
    ensure_debug_data(root, n_clips=10, clip_seconds=4.0)
    return root


def test_there_are_three_notebooks():
    assert len(NOTEBOOKS) >= 3, NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, nb_data, monkeypatch):
    monkeypatch.setenv("MIMICAM_NB_DATA", str(nb_data))
    monkeypatch.setenv("MIMICAM_NB_EPOCHS", "5")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}).execute()
    images = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert images >= 2, f"{path.name} produced {images} figures"
