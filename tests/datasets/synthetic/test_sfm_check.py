"""pycolmap incremental SfM recovers the GT camera path of rendered clips (texture and geometry are
consistent): >= 90% of frames registered, camera centres within 2% of the trajectory length."""

import numpy as np
import pytest

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.datasets.synthetic.generate import SyntheticDataset, render_clip
from mimicam.datasets.synthetic.sfm_check import run_sfm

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


# Measured (2026-12-13, 640x480, 40 frames, seed 1, current renderer): fly-by 0.06 %, follow 0.11 %,
# orbiting 0.05 % of the trajectory length, all frames registered for every style. Styles that move
# along the optical axis drift in scale in pycolmap's incremental mapping although every frame
# registers: fly-through 35 %, super-dolly 27 % (24 % at 320x240; 7 % when the same super-dolly is
# sampled at 36 fps). The renderer is consistent there too (GT re-projection of SIFT-matched ground
# points: median 0.3 px); open problem, see the synthetic-source report.
_ALONG_AXIS = pytest.mark.xfail(reason="pycolmap scale drift when the camera moves along its optical axis",
                                strict=False)


@pytest.mark.slow
@pytest.mark.parametrize("style", [pytest.param(s, marks=_ALONG_AXIS) if s in ("fly-through", "super-dolly")
                                   else s for s in STYLE_NAMES])
def test_sfm_every_style_40_frames(tmp_path, style):
    out = _clip(style, 40, 640, seed=1)
    gt = out["gt"]
    r = run_sfm(out["frames"], gt["K"], gt["t_c2w"], tmp_path)
    print(style, r)
    assert r.registered_fraction >= 0.9, r
    assert r.relative_error < 0.02, r
    assert np.isfinite(r.centre_error_max)
