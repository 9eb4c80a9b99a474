"""Slow: SfM camera-motion labels against GT labels on >= 5 rendered clips of every style (issue #4).

Measured 2026-12-13 (25 clips of 32 frames, 2 cores): every clip built and within the thresholds.
SIFT first_octave 0 (default): 3 min 9 s, per-style median ω error 0.0007-0.0020 rad/s, direction
0.15-0.25 deg (worst clip 0.0039 rad/s, 0.50 deg); first_octave -1: 24 min (loaded machine),
0.0004-0.0012 rad/s, 0.08-0.12 deg."""

import json

import numpy as np
import pytest

from mimicam.datasets.geometry import STYLE_NAMES
from mimicam.datasets.labels import MIN_CLIPS_PER_STYLE, report_markdown

PER_STYLE = MIN_CLIPS_PER_STYLE


@pytest.mark.slow
def test_sfm_label_accuracy_every_style(tmp_path):
    from mimicam.datasets.build import build
    from mimicam.datasets.maps import MapsStage
    from mimicam.datasets.perception import PerceptionStage
    from mimicam.datasets.sfm import CameraStage
    from mimicam.datasets.sources import IngestStage, discover_clips
    from mimicam.datasets.synthetic.generate import SyntheticDataset

    spec = SyntheticDataset(n_clips=PER_STYLE * len(STYLE_NAMES), clip_seconds=8.0, fps=12.0, width=640,
                            height=480, mixed_fraction=0.0, workers=2)
    spec.generate(tmp_path / "synthetic", seed=11, progress=False)
    clips = discover_clips(tmp_path / "synthetic")
    # labels only: a subject outside the frame (fly-through passes it) must not reject the clip here
    stages = [IngestStage(fps=4.0), PerceptionStage(backend="gt", min_detect_ratio=0.0), MapsStage(),
              CameraStage(num_threads=1, seed=0)]
    summary = build(clips, stages, None, tmp_path / "built", {}, workers=2, progress=False)
    rep = summary["label_accuracy"]
    print("\n" + report_markdown(rep))
    (tmp_path / "report.json").write_text(json.dumps(rep))
    not_built = [(r["clip_id"], r["stage"], r["reason"]) for r in summary["clips"] if r["status"] != "built"]
    print("not built:", not_built)
    for style in STYLE_NAMES:
        s = rep["styles"].get(style)
        assert s is not None and s["clips"] >= PER_STYLE, (style, s, not_built)
        assert s["omega_err"] <= 0.02, (style, s, rep["beyond"])
        assert s["dir_err_deg"] <= 5.0, (style, s, rep["beyond"])
    assert np.isfinite([r["omega_err"] for r in rep["clips"]]).all()
