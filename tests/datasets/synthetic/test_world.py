"""Ground textures (datasets/synthetic/world.py): the disk cache gives the texture the generator makes."""

from __future__ import annotations

import numpy as np
import pytest

from mimicam.datasets.synthetic import world as W


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(W.CACHE_ENV, str(tmp_path))
    W.cached_material.cache_clear()
    yield tmp_path / "materials"
    W.cached_material.cache_clear()


def _made(material: str, variant: int, size: int = 64, texel: float = 0.03) -> np.ndarray:
    return W.material_texture(np.random.default_rng([variant, W.ALL_MATERIALS.index(material)]), material, size, texel)


def test_cached_texture_is_the_generated_one_and_is_read_back_from_disk(cache, monkeypatch):
    a = W.cached_material("gravel", 1, 64, 0.03)
    np.testing.assert_array_equal(a, _made("gravel", 1))
    (f,) = cache.glob("gravel_1_64_0.03_*.npy")
    assert not a.flags.writeable
    # another process (a cleared cache) reads the file instead of making the texture again
    W.cached_material.cache_clear()
    monkeypatch.setattr(W, "material_texture", lambda *a, **k: pytest.fail("made again despite the disk cache"))
    np.testing.assert_array_equal(W.cached_material("gravel", 1, 64, 0.03), a)


def test_a_damaged_or_stale_cache_file_is_replaced(cache):
    W.cached_material("sand", 0, 64, 0.03)
    (f,) = cache.glob("sand_0_64_0.03_*.npy")
    f.write_bytes(b"not an array")
    stale = cache / "sand_0_64_0.03_000000000000.npy"  # an earlier version's texture
    np.save(stale, np.zeros((64, 64, 3), np.uint8))
    W.cached_material.cache_clear()
    np.testing.assert_array_equal(W.cached_material("sand", 0, 64, 0.03), _made("sand", 0))
    assert np.array_equal(np.load(f), _made("sand", 0)) and not stale.exists()


def test_an_empty_cache_variable_keeps_textures_off_disk(tmp_path, monkeypatch):
    monkeypatch.setenv(W.CACHE_ENV, "")
    W.cached_material.cache_clear()
    assert W.material_cache_dir() is None
    np.testing.assert_array_equal(W.cached_material("tiles", 2, 64, 0.03), _made("tiles", 2))
    W.cached_material.cache_clear()
    assert not any(tmp_path.iterdir())
