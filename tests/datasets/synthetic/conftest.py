"""Shared fixtures: a tiny synthetic dataset rendered once per session."""

from pathlib import Path

import pytest

from mimicam.datasets.synthetic.generate import SyntheticDataset

MOCAP = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "mocap"


def tiny_spec(**kw) -> SyntheticDataset:
    """Small clips that render in about a second each."""
    base = dict(n_clips=3, clip_seconds=1.0, fps=12, width=320, height=240, workers=1, mixed_fraction=0.0,
                world={"texture_size": 1024, "n_objects": 14}, effects={"shake_deg": 0.15, "noise_sigma": 1.0})
    base.update(kw)
    return SyntheticDataset(**base)


@pytest.fixture(name="tiny_spec", scope="session")
def tiny_spec_fixture():
    """The `tiny_spec` factory (conftest modules cannot be imported with --import-mode=importlib)."""
    return tiny_spec


@pytest.fixture(scope="session")
def mocap_dir():
    if not MOCAP.is_dir():
        pytest.skip(f"shared mocap folder {MOCAP} is absent")
    return MOCAP


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    tiny_spec(clip_seconds=4.0, mixed_fraction=0.34).generate(out, seed=3, progress=False)
    return out
