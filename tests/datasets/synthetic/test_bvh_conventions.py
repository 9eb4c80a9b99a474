"""BVH files of other conventions, written here: joint names (CMU, Mixamo, Left*/Right*, L*/R*, *_L/*_R,
*.L/*.R, Unreal *_l), rotation orders, 6 channels on every joint, rest poses that are not upright; and
implausible motions refused with the failed check named.

Every file animates the same person (an upright skeleton, y up, facing +z, left = +x, cm) with the same
motion; a convention only changes the names, the channel layout and the joints' rest frames, so the
loaded body must be the same known answer (the motion's own forward kinematics, scaled) for all.
"""

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mimicam.datasets.synthetic.bvh import (
    BODY_NAMES,
    HEAD_ABOVE_FEET_MIN_FRACTION,
    JOINT_SPEED_MAX,
    bvh_body,
    joint_map,
    load_bvh,
    name_key,
)
from mimicam.datasets.synthetic.errors import BvhError
from mimicam.datasets.synthetic.motion import bvh_motion

# generic joint, parent, upright position (cm, y up); right side mirrored (x → -x)
SKELETON = [
    ("hips", None, (0.0, 95.0, 0.0)),
    ("spine", "hips", (0.0, 105.0, -1.0)),
    ("chest", "spine", (0.0, 125.0, -2.0)),
    ("neck", "chest", (0.0, 145.0, 0.0)),
    ("head", "neck", (0.0, 158.0, 1.0)),
]
for _s, _x in (("l", 1.0), ("r", -1.0)):
    SKELETON += [
        (f"{_s}_clav", "chest", (3.0 * _x, 143.0, 0.0)),
        (f"{_s}_upperarm", f"{_s}_clav", (17.0 * _x, 143.0, 0.0)),
        (f"{_s}_forearm", f"{_s}_upperarm", (19.0 * _x, 115.0, -1.0)),
        (f"{_s}_hand", f"{_s}_forearm", (20.0 * _x, 90.0, 2.0)),
        (f"{_s}_thigh", "hips", (9.0 * _x, 91.0, 0.0)),
        (f"{_s}_shin", f"{_s}_thigh", (10.0 * _x, 49.0, 2.0)),
        (f"{_s}_foot", f"{_s}_shin", (10.0 * _x, 8.0, 0.0)),
        (f"{_s}_toe", f"{_s}_foot", (10.0 * _x, 2.0, 12.0)),
    ]
GEN = [g for g, _, _ in SKELETON]
PARENT = [GEN.index(p) if p else -1 for _, p, _ in SKELETON]
POS = np.array([x for _, _, x in SKELETON])
BONE = np.array([POS[j] - POS[p] if p >= 0 else POS[j] for j, p in enumerate(PARENT)])
END = {"head": (0.0, 17.0, 0.0), "l_hand": (0.0, -9.0, 0.0), "r_hand": (0.0, -9.0, 0.0),
       "l_toe": (0.0, 0.0, 6.0), "r_toe": (0.0, 0.0, 6.0)}
# body joint (BODY_NAMES) ← generic joint; the head row is the head top (end site)
KEYPOINT = {"neck": "neck", "l_shoulder": "l_upperarm", "r_shoulder": "r_upperarm", "l_elbow": "l_forearm",
            "r_elbow": "r_forearm", "l_hand": "l_hand", "r_hand": "r_hand", "l_hipj": "l_thigh",
            "r_hipj": "r_thigh", "l_knee": "l_shin", "r_knee": "r_shin", "l_foot": "l_foot", "r_foot": "r_foot"}
TOP_TO_ANKLE = 175.0 - 8.0        # cm, head top to ankle when upright


def _names(center: dict, side) -> dict:
    out = dict(center)
    for s, word in (("l", "Left"), ("r", "Right")):
        for g, n in side(word, s).items():
            out[f"{s}_{g}"] = n
    return out


PARTS = ("clav", "upperarm", "forearm", "hand", "thigh", "shin", "foot", "toe")
CONVENTIONS = {
    "cmu": _names({"hips": "Hips", "spine": "lowerback", "chest": "Chest", "neck": "Neck", "head": "Head"},
                  lambda w, s: dict(zip(PARTS, [f"{w}{p}" for p in ("Collar", "Shoulder", "Elbow", "Wrist", "Hip",
                                                                    "Knee", "Ankle", "Toe")]))),
    "mixamo": _names({"hips": "mixamorig:Hips", "spine": "mixamorig:Spine", "chest": "mixamorig:Spine1",
                      "neck": "mixamorig:Neck", "head": "mixamorig:Head"},
                     lambda w, s: dict(zip(PARTS, [f"mixamorig:{w}{p}" for p in ("Shoulder", "Arm", "ForeArm", "Hand",
                                                                                 "UpLeg", "Leg", "Foot", "ToeBase")]))),
    "left_right": _names({"hips": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck", "head": "Head"},
                         lambda w, s: dict(zip(PARTS, [f"{w}{p}" for p in ("Shoulder", "UpperArm", "LowerArm", "Hand",
                                                                           "UpperLeg", "LowerLeg", "Foot", "Toes")]))),
    "l_r": _names({"hips": "pelvis", "spine": "spine", "chest": "chest", "neck": "neck", "head": "head"},
                  lambda w, s: dict(zip(PARTS, [f"{w[0]}{p}" for p in ("Clavicle", "Shoulder", "Elbow", "Wrist", "Hip",
                                                                       "Knee", "Ankle", "Toe")]))),
    "suffix_L": _names({"hips": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck", "head": "Head"},
                       lambda w, s: dict(zip(PARTS, [f"{p}_{w[0]}" for p in ("Shoulder", "UpperArm", "LowerArm", "Hand",
                                                                             "UpperLeg", "LowerLeg", "Foot", "Toes")]))),
    "dot_L": _names({"hips": "hips", "spine": "spine", "chest": "chest", "neck": "neck", "head": "head"},
                    lambda w, s: dict(zip(PARTS, [f"{p}.{w[0]}" for p in ("shoulder", "upper_arm", "forearm", "hand",
                                                                          "thigh", "shin", "foot", "toe")]))),
    "unreal": _names({"hips": "pelvis", "spine": "spine_01", "chest": "spine_02", "neck": "neck_01", "head": "head"},
                     lambda w, s: dict(zip(PARTS, [f"{p}_{s}" for p in ("clavicle", "upperarm", "lowerarm", "hand",
                                                                        "thigh", "calf", "foot", "ball")]))),
}


def _rot(axis: str, deg) -> np.ndarray:
    return Rotation.from_euler(axis, np.atleast_1d(deg)[:, None], degrees=True).as_matrix()  # (F, 3, 3)


def motion(F: int = 40, kind: str = "walk") -> tuple[np.ndarray, np.ndarray]:
    """The person's motion in upright-skeleton terms: local rotations A (F, J, 3, 3), root translation
    (F, 3) cm. A slow turn and walk, the left arm raised and lowered, the right elbow bending, the trunk
    bending forward (5-20 degrees) over the last tenth of the frames."""
    f = np.arange(F, dtype=float)
    A = np.broadcast_to(np.eye(3), (F, len(GEN), 3, 3)).copy()
    root = np.stack([np.zeros(F), np.full(F, 95.0), 3.0 * f], -1)
    A[:, GEN.index("hips")] = _rot("y", 1.5 * f)
    A[:, GEN.index("l_upperarm")] = _rot("z", 40.0 * np.sin(np.pi * f / (F - 1)))
    A[:, GEN.index("r_forearm")] = _rot("x", -30.0 * f / (F - 1))
    A[F - F // 10:, GEN.index("spine")] = _rot("x", np.linspace(5.0, 20.0, F // 10))
    if kind == "fold":  # knees folded up to the hips in every frame: never upright
        for s in "lr":
            A[:, GEN.index(f"{s}_thigh")] = _rot("x", np.full(F, -90.0))
            A[:, GEN.index(f"{s}_shin")] = _rot("x", np.full(F, 170.0))
    return A, root


def fk(A: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Joint positions (F, J, 3) and head top of the upright skeleton, independent of the loader."""
    F, J = A.shape[:2]
    U = np.zeros((F, J, 3, 3))
    X = np.zeros((F, J + 1, 3))
    for j, p in enumerate(PARENT):
        if p < 0:
            U[:, j], X[:, j] = A[:, j], root
        else:
            U[:, j] = U[:, p] @ A[:, j]
            X[:, j] = X[:, p] + U[:, p] @ BONE[j]
    h = GEN.index("head")
    X[:, J] = X[:, h] + U[:, h] @ np.array(END["head"])
    return X


def expected_body(A, root, height: float) -> np.ndarray:
    """The 13 keypoints and hip/neck joints of `BODY_NAMES` in the loader's world (z up: x, y, z ←
    file z, x, y), relative to the hip centre, scaled to `height` from the standing head-top-to-ankle
    extent (the motion's 90th percentile, here the upright pose)."""
    X = fk(A, root)[..., [2, 0, 1]]
    ext = X[:, -1, 2] - X[:, [GEN.index("l_foot"), GEN.index("r_foot")], 2].min(axis=1)
    s = height / (np.percentile(ext, 90) * 1.06)
    out = np.full((len(X), len(BODY_NAMES), 3), np.nan)
    for k, name in enumerate(BODY_NAMES):
        if name in KEYPOINT:
            out[:, k] = X[:, GEN.index(KEYPOINT[name])]
    out[:, 0] = X[:, -1]
    out[:, 2] = 0.5 * (out[:, BODY_NAMES.index("l_hipj")] + out[:, BODY_NAMES.index("r_hipj")])
    return (out - out[:, 2:3]) * s


def rest_frames(rest: str) -> np.ndarray:
    """Per joint the rotation Q from its BVH rest frame to the upright skeleton's frame: identity for an
    upright rest pose, a quarter turn about x for one lying flat, and for `local_x` the frame whose x
    axis runs along the joint's (first) bone, as in files whose bones all lie on each joint's local x."""
    J = len(GEN)
    if rest == "upright":
        return np.broadcast_to(np.eye(3), (J, 3, 3)).copy()
    if rest == "flat":
        return np.broadcast_to(_rot("x", 90.0)[0], (J, 3, 3)).copy()
    Q = np.zeros((J, 3, 3))
    for j in range(J):
        kids = [c for c, p in enumerate(PARENT) if p == j]
        b = BONE[kids[0]] if kids else np.array(END.get(GEN[j], (0.0, -1.0, 0.0)))
        x = b / np.linalg.norm(b)
        ref = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        y = np.cross(ref, x)
        y /= np.linalg.norm(y)
        Q[j] = np.stack([x, y, np.cross(x, y)], axis=1)
    return Q


def write_bvh(path, names: dict, A, root, order: str = "ZYX", rest: str = "upright", positions: str = "root",
              frame_time: float = 1 / 30, z_up: bool = False) -> None:
    """A BVH file of the motion (A, root) with the joint `names`, rotation channel `order` (e.g. "ZXY":
    `Zrotation Xrotation Yrotation`), rest frames `rest_frames(rest)` and position channels on the root
    only (`positions="root"`) or on every joint, holding the whole translation (`"replace"`, the
    offsets repeated) or a displacement from the offset (`"add"`). `z_up` turns the file to z up."""
    F, J = A.shape[:2]
    Q = rest_frames(rest)
    W = _rot("x", 90.0)[0] if z_up else np.eye(3)             # file axes ← y-up axes
    root = root @ W.T
    offsets = [np.zeros(3) if p < 0 else Q[p].T @ BONE[j] for j, p in enumerate(PARENT)]
    local = np.zeros((F, J, 3, 3))
    for j, p in enumerate(PARENT):
        local[:, j] = W @ A[:, j] @ Q[j] if p < 0 else Q[p].T @ A[:, j] @ Q[j]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                        # gimbal lock: still an exact rotation
        eul = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_euler(order, degrees=True).reshape(F, J, 3)
    rot_ch = " ".join(f"{a}rotation" for a in order)
    lines, cols = ["HIERARCHY"], []

    def emit(j, depth):
        pad = "  " * depth
        six = PARENT[j] < 0 or positions != "root"
        lines.append(f"{pad}{'ROOT' if PARENT[j] < 0 else 'JOINT'} {names[GEN[j]]}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {' '.join(f'{v:.9f}' for v in offsets[j])}")
        lines.append(f"{pad}  CHANNELS {6 if six else 3} {'Xposition Yposition Zposition ' if six else ''}{rot_ch}")
        if six:
            if PARENT[j] < 0:
                cols.append(root)
            else:
                cols.append(np.broadcast_to(offsets[j] if positions == "replace" else np.zeros(3), (F, 3)))
        cols.append(eul[:, j])
        kids = [c for c, p in enumerate(PARENT) if p == j]
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            end = Q[j].T @ np.array(END.get(GEN[j], (0.0, -3.0, 0.0)))
            lines.append(f"{pad}  End Site {{ OFFSET {' '.join(f'{v:.9f}' for v in end)} }}")
        lines.append(pad + "}")

    emit(0, 0)
    data = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {F}", f"Frame Time: {frame_time:.9f}"]
    lines += [" ".join(f"{v:.9f}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")


# convention → (rotation order, rest pose, position channels)
CASES = {
    "cmu": ("ZYX", "upright", "root"),
    "mixamo": ("ZXY", "upright", "root"),
    "left_right": ("XYZ", "upright", "root"),
    "l_r": ("YXZ", "flat", "root"),
    "suffix_L": ("ZXY", "local_x", "replace"),      # the file: 6 channels everywhere, Z-X-Y, bones on x
    "dot_L": ("XYZ", "flat", "root"),
    "unreal": ("YZX", "local_x", "add"),
}


@pytest.mark.parametrize("conv", list(CASES))
def test_conventions_give_the_known_body(tmp_path, conv):
    order, rest, pos = CASES[conv]
    names = CONVENTIONS[conv]
    A, root = motion()
    p = tmp_path / f"{conv}.bvh"
    write_bvh(p, names, A, root, order, rest, pos)
    b = load_bvh(p)
    jm = joint_map(b)                                      # the default conventions, no aliases
    for key, gen in KEYPOINT.items():
        assert b.names[jm[key]] == names[gen], key        # e.g. l_shoulder is the upper arm, not the clavicle
    assert b.names[jm["head"]] == names["head"]
    body = bvh_body(b, 1.77)
    exp = expected_body(A, root, 1.77)
    rel = body - body[:, 2:3]
    keep = ~np.isnan(exp[0, :, 0])
    np.testing.assert_allclose(rel[:, keep], exp[:, keep], atol=1e-6)
    # standing height 1.77 m (head top to ankle x 1.06 while upright), head above the feet, pelvis between
    height = (body[:, 0, 2] - body[:, [11, 12], 2].min(axis=1)) * 1.06
    np.testing.assert_allclose(height[:36], 1.77, atol=1e-6)
    assert (height[36:] < 1.7699).all()                    # the last tenth bends forward
    assert (body[:, 0, 2] > body[:, 2, 2]).all() and (body[:, 2, 2] > body[:, [11, 12], 2].max(1)).all()
    # frame 0: facing file +z = world +x, left = world +y; the left hand hangs 75 cm (x scale) below its shoulder
    s = 1.77 / (TOP_TO_ANKLE * 1.06)
    assert body[0, 1, 0] > body[0, 0, 0] and body[0, 3, 1] > body[0, 4, 1]
    np.testing.assert_allclose(body[0, 7] - body[0, 3], np.array([2.0, 3.0, -53.0]) * s, atol=1e-6)


def test_rest_pose_lying_flat_or_along_local_x(tmp_path):
    """The zero-rotation pose of these files is not a standing pose; the height comes from the frames."""
    A, root = motion()
    for rest in ("flat", "local_x"):
        p = tmp_path / f"{rest}.bvh"
        write_bvh(p, CONVENTIONS["suffix_L"], A, root, "ZXY", rest, "replace")
        b = load_bvh(p)
        R = b.positions(rest=True)[0]
        top, feet = R[b.index("Head_End")], R[[b.index("Foot_L"), b.index("Foot_R")]]
        assert abs(top[1] - feet[:, 1].max()) < 0.5 * TOP_TO_ANKLE       # the rest pose is no standing pose
        body = bvh_body(b, 1.6)
        assert abs((body[0, 0, 2] - body[0, [11, 12], 2].min()) * 1.06 - 1.6) < 1e-6


def test_six_channels_every_joint_zxy_matches_root_only(tmp_path):
    A, root = motion()
    bodies = []
    for pos in ("root", "replace", "add"):
        p = tmp_path / f"six_{pos}.bvh"
        write_bvh(p, CONVENTIONS["suffix_L"], A, root, "ZXY", "local_x", pos)
        b = load_bvh(p)
        assert all(len(c) == (3 if pos == "root" and i else 6) for i, c in enumerate(b.channels) if c)
        assert b.channels[0][3:] == ["Zrotation", "Xrotation", "Yrotation"]
        bodies.append(bvh_body(b, 1.8))
    np.testing.assert_allclose(bodies[1], bodies[0], atol=1e-6)
    np.testing.assert_allclose(bodies[2], bodies[0], atol=1e-6)


def test_z_up_file_found_automatically(tmp_path):
    A, root = motion()
    p = tmp_path / "zup.bvh"
    write_bvh(p, CONVENTIONS["mixamo"], A, root, "XYZ", "upright", "root", z_up=True)
    b = load_bvh(p)
    body = bvh_body(b, 1.7)                                             # up_axis="auto" finds +z
    exp = expected_body(A, root, 1.7)
    rel = body - body[:, 2:3]
    keep = ~np.isnan(exp[0, :, 0])
    np.testing.assert_allclose(rel[:, keep, 2], exp[:, keep, 2], atol=1e-6)
    # the same body turned about the vertical (a proper rotation: no mirror), here by -90 degrees
    a, e = rel[0, 3] - rel[0, 4], exp[0, 3] - exp[0, 4]
    phi = np.arctan2(a[1], a[0]) - np.arctan2(e[1], e[0])
    assert abs(np.rad2deg(phi) % 360 - 270) < 1e-6
    Rz = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
    np.testing.assert_allclose(rel[:, keep], exp[:, keep] @ Rz.T, atol=1e-6)
    np.testing.assert_allclose(bvh_body(b, 1.7, up_axis="z"), body)
    with pytest.raises(BvhError, match=r"zup.bvh: implausible motion, failed check 'head above feet'"):
        bvh_body(b, 1.7, up_axis="y")


def test_name_conventions():
    cases = {
        "UpperArm_L": ("l", "upperarm"), "LowerLeg_R": ("r", "lowerleg"), "LeftUpLeg": ("l", "upleg"),
        "mixamorig:LeftForeArm": ("l", "forearm"), "Thigh.L": ("l", "thigh"), "LShoulder": ("l", "shoulder"),
        "lhand": ("l", "hand"), "RightHand": ("r", "hand"), "HandLeft": ("l", "hand"), "upperarm_r": ("r", "upperarm"),
        "Bip01_R_Calf": ("r", "calf"), "DEF-upper_arm.L": ("l", "upperarm"), "neck_01": (None, "neck01"),
        "Head": (None, "head"), "LHipJoint": ("l", "hipjoint"), "lowerneck": (None, "lowerneck"),
        "LeftHandIndex1": ("l", "handindex1"), "Leg": (None, "leg"),
    }
    for name, key in cases.items():
        assert name_key(name) == key, name
    assert name_key("L_Arm_R") is None


def test_user_aliases_still_first(tmp_path):
    names = dict(CONVENTIONS["suffix_L"], l_clav="Bone06", l_upperarm="Bone07", l_forearm="Bone08")
    A, root = motion(F=4)
    p = tmp_path / "bones.bvh"
    write_bvh(p, names, A, root, "ZXY", "upright")
    with pytest.raises(BvhError, match=r"bones.bvh.*\['l_shoulder', 'l_elbow'\].*joints: Hips, Spine.*Bone07"):
        joint_map(load_bvh(p))
    b = load_bvh(p)
    aliases = {"l_shoulder": ["Bone07"], "l_elbow": ["bone08"]}             # case-insensitive
    jm = joint_map(b, aliases)
    assert (jm["l_shoulder"], jm["l_elbow"]) == (b.index("Bone07"), b.index("Bone08"))
    body, exp = bvh_body(b, 1.77, aliases), expected_body(A, root, 1.77)
    np.testing.assert_allclose((body - body[:, 2:3])[:, 3:], exp[:, 3:], atol=1e-6)     # shoulders ... neck
    # an alias wins over the convention
    assert b.names[joint_map(b, {**aliases, "r_hand": ["LowerArm_R"]})["r_hand"]] == "LowerArm_R"


# ---------------------------------------------------------------- implausible files refused


def _refused(path, check: str, **kw):
    with pytest.raises(BvhError, match=rf"{path.name}: implausible motion, failed check '{check}'"):
        bvh_body(load_bvh(path), 1.75, **kw)
    with pytest.raises(BvhError, match=rf"{path.name}.*'{check}'"):                 # the clip loader too
        bvh_motion(np.random.default_rng(0), np.arange(0, 2, 1 / 12), 1.75, str(path), **kw)


def test_stretching_bone_refused(tmp_path):
    A, root = motion()
    p = tmp_path / "stretch.bvh"
    write_bvh(p, CONVENTIONS["suffix_L"], A, root, "ZXY", "upright", "replace")
    lines = p.read_text().splitlines()
    start = lines.index("MOTION") + 3
    b = load_bvh(p)
    j = b.index("LowerLeg_L")
    c = b.channel_start[j] + 1                                     # its Yposition: the thigh's length
    for f in range(40):
        row = lines[start + f].split()
        row[c] = f"{float(row[c]) * (1 + 0.3 * f / 39):.6f}"       # the thigh grows 30 % over the clip
        lines[start + f] = " ".join(row)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(BvhError, match=r"stretch.bvh.*'bone lengths'.*UpperLeg_L -> LowerLeg_L"):
        bvh_body(load_bvh(p), 1.75)
    _refused(p, "bone lengths")


def test_teleporting_joint_refused(tmp_path):
    A, root = motion()
    A[20, GEN.index("l_forearm")] = _rot("z", 180.0)[0]                 # the left forearm flips for one frame
    p = tmp_path / "flip.bvh"
    write_bvh(p, CONVENTIONS["mixamo"], A, root, "ZXY", frame_time=1 / 120)
    with pytest.raises(BvhError, match=r"flip.bvh.*'joint speed': joint l_hand jumps 0\.[0-9]+ m between frames 19 and 20"):
        bvh_body(load_bvh(p), 1.75)
    A, root = motion()
    root[25:27, 0] += 250.0                                           # the whole body 2.5 m aside, two frames
    p = tmp_path / "jump.bvh"
    write_bvh(p, CONVENTIONS["cmu"], A, root, "ZYX")
    _refused(p, "joint speed")
    # a fast but human motion passes: the same flip spread over 12 frames at 120 fps (~6 m/s)
    A, root = motion(F=60)
    A[20:32, GEN.index("l_forearm")] = _rot("z", np.linspace(15, 180, 12))
    A[32:, GEN.index("l_forearm")] = _rot("z", 180.0)[0]
    p = tmp_path / "swing.bvh"
    write_bvh(p, CONVENTIONS["mixamo"], A, root, "ZXY", frame_time=1 / 120)
    body = bvh_body(load_bvh(p), 1.75)
    assert (np.linalg.norm(np.diff(body, axis=0), axis=-1) * 120).max() < JOINT_SPEED_MAX


def test_upside_down_and_lying_bodies_refused(tmp_path):
    A, root = motion()
    A[:, 0] = _rot("x", np.full(40, 180.0)) @ A[:, 0]                  # head down in every frame
    p = tmp_path / "upside_down.bvh"
    write_bvh(p, CONVENTIONS["dot_L"], A, root, "XYZ")
    _refused(p, "head above feet")
    _refused(p, "head above feet", up_axis="y")
    with pytest.raises(BvhError, match=rf"in 0% of frames .*at least {HEAD_ABOVE_FEET_MIN_FRACTION:.0%}"):
        bvh_body(load_bvh(p), 1.75)
    A, root = motion()
    A[:, 0] = _rot("x", np.full(40, 90.0)) @ A[:, 0]                   # lying on the ground (y-up file)
    p = tmp_path / "lying.bvh"
    write_bvh(p, CONVENTIONS["l_r"], A, root, "YXZ")
    _refused(p, "head above feet", up_axis="y")


def test_never_upright_or_absurd_height_refused(tmp_path):
    A, root = motion(kind="fold")
    p = tmp_path / "folded.bvh"
    write_bvh(p, CONVENTIONS["unreal"], A, root, "ZXY", "upright")
    _refused(p, "standing height")
    A, root = motion()
    p = tmp_path / "giant.bvh"
    write_bvh(p, CONVENTIONS["unreal"], A, root, "ZXY", "upright")
    with pytest.raises(BvhError, match=r"giant.bvh.*'standing height'.*4\.00 m"):
        bvh_body(load_bvh(p), 4.0)
    assert bvh_body(load_bvh(p), 1.75).shape == (40, 16, 3)
