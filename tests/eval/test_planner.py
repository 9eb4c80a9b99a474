"""eval/planner.py: the cached background maps give the numbers of the plain forward."""

from __future__ import annotations

import numpy as np
import torch

from mimicam.datasets import windows as W
from mimicam.eval.planner import window_errors
from mimicam.models.convlstm_planner import ConvLSTMPlanner


def _episode(index: int, T: int, seed: int) -> W.Episode:
    rng = np.random.default_rng(seed)
    data = {"observation.image": rng.integers(0, 256, (T, 160, 320, 3), dtype=np.uint8),
            "observation.keypoint_maps": rng.random((T, 13, 20, 40), dtype=np.float32),
            "observation.flow": rng.normal(0, 0.5, (T, 2, 20, 40)).astype(np.float32),
            "frame_valid": np.ones(T, bool), "style": np.zeros(T, np.int64)}
    return W.Episode(index, f"clip{index}", "test", ["fly-by"], data)


def test_window_errors_with_cached_background_maps_match_the_forward():
    torch.manual_seed(0)
    data = W.PlannerData([_episode(0, 9, 0), _episode(1, 7, 1)], 3, 2, flip=False)
    m = ConvLSTMPlanner(n_input=3, n_output=2, background_channels=[4, 8])
    torch.nn.init.normal_(m.ptconv1.weight, std=0.1)  # the image path reaches the output
    cached = window_errors(m, data, 2, batch_size=4)

    class Plain(torch.nn.Module):  # the model without background_maps: windows through forward
        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def forward(self, *a):
            return self.inner(*a)

    plain = window_errors(Plain(m), data, 2, batch_size=4)
    for k in cached["model"]:
        np.testing.assert_allclose(cached["model"][k], plain["model"][k], rtol=1e-5, atol=1e-6)
    assert cached["model"]["flow_epe"].shape == (len(data), 2)
