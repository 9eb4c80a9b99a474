"""BVH loading: the CMU files, other joint names and channel orders, clear errors."""

import numpy as np
import pytest

from mimicam.datasets.geometry import subject_frame
from mimicam.datasets.synthetic.bvh import BODY_NAMES, bvh_body, joint_map, load_bvh
from mimicam.datasets.synthetic.errors import BvhError
from mimicam.datasets.synthetic.motion import bvh_motion


def test_cmu_files_load_and_scale(mocap_dir):
    files = sorted(mocap_dir.glob("*.bvh"))
    assert len(files) == 3
    for f in files:
        b = load_bvh(f)
        assert b.n_frames > 900 and abs(b.frame_time - 1 / 120) < 1e-4
        body = bvh_body(b, 1.8)                                              # (F, 16, 3)
        assert body.shape == (b.n_frames, len(BODY_NAMES), 3)
        rest = bvh_body(type(b)(**{**b.__dict__, "motion": np.zeros_like(b.motion[:1])}), 1.8)[0]
        height = (rest[0, 2] - min(rest[11, 2], rest[12, 2])) * 1.06
        assert abs(height - 1.8) < 0.02
        kp = body[:, :13]
        assert (kp[:, 0, 2] > kp[:, 2, 2]).all() and (kp[:, 2, 2] > kp[:, 11, 2]).all()  # head > hip > feet
        # the nose is ahead of the head, along the subject frame's forward axis
        R, _ = subject_frame(kp)
        nose_fwd = np.einsum("fi,fi->f", kp[:, 1] - kp[:, 0], R[:, :, 0])
        assert (nose_fwd > 0).mean() > 0.99


# sum and sum of squares of bvh_body(file, 1.8), (F, 16, 3), as loaded before issue #14's loader changes
CMU_BODY_1_8 = {"cmu_131_01_walk": (8276.408231502248, 71121.26790187813),
                "cmu_131_02_walk": (22953.895985260573, 49298.54105696578),
                "cmu_131_03_hop": (20299.969006601095, 66930.06343261676)}


def test_cmu_files_unchanged_and_plausible(mocap_dir):
    """The CMU files load as before #14 (auto up axis = y, upright rest pose gives the height) and pass
    every plausibility check; the frames' standing height agrees with the rest pose within 1.5 %."""
    for f in sorted(mocap_dir.glob("*.bvh")):
        b = load_bvh(f)
        body = bvh_body(b, 1.8)
        np.testing.assert_allclose([body.sum(), (body * body).sum()], CMU_BODY_1_8[f.stem], rtol=1e-12)
        np.testing.assert_array_equal(bvh_body(b, 1.8, up_axis="y"), body)
        ext = (body[:, 0, 2] - body[:, [11, 12], 2].min(axis=1)) * 1.06
        assert abs(np.percentile(ext, 90) / 1.8 - 1) < 0.015
        assert not any(len(c) == 6 for c in b.channels[1:]) and len(b.channels[0]) == 6


def test_bvh_motion_rerooted_on_path(mocap_dir):
    t = np.arange(0, 12, 1 / 12)
    m = bvh_motion(np.random.default_rng(0), t, 1.7, str(mocap_dir / "cmu_131_01_walk.bvh"), path="straight")
    step = np.linalg.norm(np.diff(m.root[:, :2], axis=0), axis=1) * 12
    assert 0.3 < np.median(step) < 2.0            # the file's own (slow) walking speed, m/s
    assert np.ptp(step) < 1e-6                    # constant speed along the generated path
    assert np.abs(m.body[..., 2].min() - 0.077) < 0.05                       # ankles just above the ground
    assert np.isfinite(m.body).all() and m.body.shape == (len(t), 16, 3)


MIXAMO = """HIERARCHY
ROOT mixamorig:Hips
{
  OFFSET 0 100 0
  CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
  JOINT mixamorig:Spine { OFFSET 0 30 0 CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT mixamorig:Neck { OFFSET 0 30 0 CHANNELS 3 Xrotation Zrotation Yrotation
      JOINT mixamorig:Head { OFFSET 0 10 0 CHANNELS 3 Xrotation Zrotation Yrotation
        End Site { OFFSET 0 18 0 } } }
    JOINT mixamorig:LeftArm { OFFSET 18 25 0 CHANNELS 3 Xrotation Zrotation Yrotation
      JOINT mixamorig:LeftForeArm { OFFSET 28 0 0 CHANNELS 3 Xrotation Zrotation Yrotation
        JOINT mixamorig:LeftHand { OFFSET 25 0 0 CHANNELS 3 Xrotation Zrotation Yrotation } } }
    JOINT mixamorig:RightArm { OFFSET -18 25 0 CHANNELS 3 Xrotation Zrotation Yrotation
      JOINT mixamorig:RightForeArm { OFFSET -28 0 0 CHANNELS 3 Xrotation Zrotation Yrotation
        JOINT mixamorig:RightHand { OFFSET -25 0 0 CHANNELS 3 Xrotation Zrotation Yrotation } } } }
  JOINT mixamorig:LeftUpLeg { OFFSET 10 -5 0 CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT mixamorig:LeftLeg { OFFSET 0 -45 0 CHANNELS 3 Xrotation Zrotation Yrotation
      JOINT mixamorig:LeftFoot { OFFSET 0 -42 0 CHANNELS 3 Xrotation Zrotation Yrotation } } }
  JOINT mixamorig:RightUpLeg { OFFSET -10 -5 0 CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT mixamorig:RightLeg { OFFSET 0 -45 0 CHANNELS 3 Xrotation Zrotation Yrotation
      JOINT mixamorig:RightFoot { OFFSET 0 -42 0 CHANNELS 3 Xrotation Zrotation Yrotation } } }
}
MOTION
Frames: 2
Frame Time: 0.033333
"""


def test_other_names_and_channel_order(tmp_path):
    n_ch = 6 + 3 * 15                 # 16 joints, the root with 6 channels
    f0 = np.zeros(n_ch)
    f1 = np.zeros(n_ch)
    f1[4] = 90.0                      # root Yrotation (second rotation channel, order X Z Y... here X Y Z)
    text = MIXAMO + " ".join(map(str, f0)) + "\n" + " ".join(map(str, f1)) + "\n"
    p = tmp_path / "mixamo.bvh"
    p.write_text(text)
    b = load_bvh(p)
    assert len(joint_map(b)) >= 13
    body = bvh_body(b, 1.75)
    # frame 0: Y-up file, left arm along file +x → world +y (z up, cyclic axes x,y,z ← z,x,y)
    assert body[0, 7, 1] > body[0, 8, 1]
    # frame 1: yaw 90° about the file's up axis turns the left hand from file +x to file -z (world -x)
    hand = body[1, 7] - body[1, 2]
    assert hand[0] < -0.3 and abs(hand[1]) < 0.05
    assert abs(body[0, 0, 2] - min(body[0, 11, 2], body[0, 12, 2]) - 1.75 / 1.06) < 0.02


def test_unknown_skeleton_names_missing_keypoints(tmp_path):
    p = tmp_path / "robot.bvh"
    p.write_text(MIXAMO.replace("LeftForeArm", "Lfa").replace("RightUpLeg", "Rthing") + "0 " * 51 + "\n" + "0 " * 51 + "\n")
    with pytest.raises(BvhError, match=r"robot.bvh.*\['l_elbow', 'r_hipj'\]"):
        joint_map(load_bvh(p))
    # the same file loads once the alias is given
    assert "l_elbow" in joint_map(load_bvh(p), {"l_elbow": ["Lfa"], "r_hipj": ["Rthing"]})


def test_unreadable_or_malformed_files(tmp_path):
    with pytest.raises(BvhError, match="cannot read"):
        load_bvh(tmp_path / "nope.bvh")
    bad = tmp_path / "short.bvh"
    bad.write_text(MIXAMO + "1 2 3\n")
    with pytest.raises(BvhError, match="short.bvh.*MOTION has 3 values"):
        load_bvh(bad)
    (tmp_path / "text.bvh").write_text("hello world")
    with pytest.raises(BvhError, match="not a BVH file"):
        load_bvh(tmp_path / "text.bvh")
