"""pycolmap incremental SfM recovers the GT camera path of rendered clips (texture and geometry are
consistent): >= 90% of frames registered, camera centres within 2% of the trajectory length."""

import numpy as np
import pytest

from mimicam.datasets.geometry import STYLE_NAMES, rotation_exp
from mimicam.datasets.synthetic.generate import SyntheticDataset, render_clip
from mimicam.datasets.synthetic.sfm_check import InitPair, _cycle_checked, run_sfm

pycolmap = pytest.importorskip("pycolmap")


def _clip(style, n_frames, width, seed=0):
    spec = SyntheticDataset(n_clips=1, clip_seconds=n_frames / 12, fps=12, width=width, height=width * 3 // 4,
                            styles=[style], mixed_fraction=0.0)
    return render_clip(spec, spec.plan(seed)[0])


def test_sfm_short_clip(tmp_path):
    out = _clip("fly-by", 12, 320)
    gt = out["gt"]
    r = run_sfm(out["frames"], gt["K"], gt["t_c2w"], tmp_path, max_features=1500)
    assert r.registered_fraction >= 0.9, r
    assert r.relative_error < 0.02, r


# Measured 2026-12-13 (16 frames, 320x240, seed 0): fly-through 0.19 %, super-dolly 0.30 %; with
# essential_init=False (colmap's own initial pair) 19.4 % and 4.8 %.
# colmap is not deterministic here even with every seed set: the fly-through reached 0.19 (the error of
# colmap's own initial pair) in 1 of 10 runs at 1 thread and 1 of 20 at 2 threads (2026-12-17), so a
# second run is allowed; both failing (well under 1 % if colmap works) fails the test.
@pytest.mark.parametrize("style", ["fly-through", "super-dolly"])
def test_sfm_short_clip_along_optical_axis(tmp_path, style):
    out = _clip(style, 16, 320)
    gt = out["gt"]
    runs = []
    for attempt in range(2):
        r = run_sfm(out["frames"], gt["K"], gt["t_c2w"], tmp_path / f"run{attempt}", max_features=1500)
        runs.append(r)
        if r.registered_fraction >= 0.9 and r.relative_error < 0.02:
            break
    assert r.registered_fraction >= 0.9, runs
    assert r.relative_error < 0.02, runs


def test_cycle_check_drops_the_wrong_pair():
    rng = np.random.default_rng(0)
    R_c2w = [rotation_exp(rng.normal(0, 0.1, 3)) for _ in range(5)]  # (3, 3) each

    def pair(a, b, extra=np.eye(3)):
        R = extra @ R_c2w[b].T @ R_c2w[a]  # cam_b from cam_a
        return InitPair(500, 10.0, 0.5, a, b, pycolmap.Rigid3d(pycolmap.Rotation3d(R), np.zeros(3)))

    wrong = rotation_exp(np.array([0.0, 0.6, 0.0]))  # the other decomposition: 34 deg off
    pairs = [pair(0, 1), pair(1, 2), pair(0, 2), pair(2, 3), pair(0, 3), pair(1, 3, wrong), pair(3, 4)]
    kept = {(q.image_id1, q.image_id2): q.checked for q in _cycle_checked(pairs, 1.0)}
    # (1, 3) closes no loop; (3, 4) shares no third image: kept, flagged unchecked
    assert kept == {(0, 1): True, (1, 2): True, (0, 2): True, (2, 3): True, (0, 3): True, (3, 4): False}


# Measured (2026-12-13, 640x480, 40 frames, current renderer, `essential_init` seeding): seed 1:
# fly-by 0.08 %, fly-through 0.02 %, follow 0.10-0.13 %, orbiting 0.05 %, super-dolly 0.02 % of the
# trajectory length, all frames registered; fly-through / super-dolly seeds 2-5 <= 0.05 %. Plain
# `pycolmap.incremental_mapping` (essential_init=False) gives fly-through 35 %, super-dolly 27 %
# (seed 1): its initial pair pose comes from a wrong homography decomposition (module doc).
@pytest.mark.slow
@pytest.mark.parametrize("style", STYLE_NAMES)
def test_sfm_every_style_40_frames(tmp_path, style):
    out = _clip(style, 40, 640, seed=1)
    gt = out["gt"]
    r = run_sfm(out["frames"], gt["K"], gt["t_c2w"], tmp_path)
    print(style, r)
    assert r.registered_fraction >= 0.9, r
    assert r.relative_error < 0.02, r
    assert np.isfinite(r.centre_error_max)
