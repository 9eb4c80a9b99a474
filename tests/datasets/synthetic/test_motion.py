"""Root paths of the procedural subjects (datasets/synthetic/motion.py)."""

import numpy as np
import pytest

from mimicam.datasets.synthetic.errors import SynthConfigError
from mimicam.datasets.synthetic.motion import PATH_KINDS, WANDER, root_path


def test_a_wander_path_turns_every_few_seconds_at_its_speed_and_is_never_drawn_by_default():
    t = np.arange(12 * 12) / 12
    pos, heading = root_path(np.random.default_rng(0), t, 3.0, WANDER)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1) * 12
    np.testing.assert_allclose(step[1:], 3.0, rtol=1e-6)
    turning = np.abs(np.diff(heading)) * 12 > np.deg2rad(30)     # rad/s
    starts = np.flatnonzero(turning[1:] & ~turning[:-1])
    assert 4 <= len(starts) <= 12                                 # a turn every 1-3 s over 12 s
    assert np.ptp(heading) > np.deg2rad(90)
    assert WANDER not in PATH_KINDS
    with pytest.raises(SynthConfigError, match="unknown path kind 'zigzag'"):
        root_path(np.random.default_rng(0), t, 1.0, "zigzag")
