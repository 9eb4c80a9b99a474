"""BVH motion-capture loader: any standard hierarchy, joint-name convention, channel layout and
rotation order; every loaded motion is checked for plausibility.

`load_bvh` parses the file, `Bvh.positions` runs forward kinematics (position channels on any joint,
rotations composed in the order the CHANNELS line lists them), `joint_map` finds the 13 keypoints (plus
the two hip joints and the neck) by name, `bvh_body` finds the up axis, converts to the z-up world,
scales the skeleton to a subject height and refuses an implausible motion (`BvhError` naming the file
and the failed check).

Joint names: the side is a `Left`/`Right`/`L`/`R` word before or after the part (`LeftUpLeg`,
`mixamorig:LeftForeArm`, `LShoulder`, `lhand`, `UpperArm_L`, `Thigh.L`, `HandLeft`, `upperarm_l`), the
part is the rest of the name without separators, matched against `BODY_PARTS` (best first, so
`LeftArm`/`UpperArm` wins over a clavicle-like `LeftShoulder` when both exist). A `namespace:` prefix
and a few rig prefixes (`Bip01`, `DEF`, `CC_Base`) are ignored. User aliases (exact joint names) are
tried before the conventions.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mimicam.datasets.synthetic.errors import BvhError

#: body joints of the synthetic subject: the 13 keypoints, then the hip joints and the neck
BODY_NAMES: tuple[str, ...] = (
    "head", "nose", "hip",
    "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_hand", "r_hand",
    "l_knee", "r_knee", "l_foot", "r_foot",
    "l_hipj", "r_hipj", "neck",
)
L_HIPJ, R_HIPJ, NECK = 13, 14, 15

#: body joint → joint-name parts that map to it (a name without its side word and separators,
#: lower case), best first. Side joints (`l_*`/`r_*`) need a side word, `head`/`neck` must have none.
BODY_PARTS: dict[str, tuple[str, ...]] = {
    "head": ("head", "headtop", "head1", "skull"),
    "neck": ("neck", "neck01", "neck1", "lowerneck", "upperneck"),
    "shoulder": ("upperarm", "arm", "uparm", "humerus", "shoulder"),
    "elbow": ("elbow", "forearm", "lowerarm", "lowarm"),
    "hand": ("wrist", "hand"),
    "hipj": ("upleg", "upperleg", "thigh", "femur", "hip"),
    "knee": ("knee", "lowerleg", "lowleg", "shin", "calf", "tibia", "leg"),
    "foot": ("ankle", "foot"),
}
_SIDES = {"l": "l", "left": "l", "r": "r", "right": "r"}
_IGNORED_WORDS = {"mixamorig", "bip", "bip01", "bip001", "def", "cc", "base", "jnt"}
_ALL_PARTS = {p for parts in BODY_PARTS.values() for p in parts}
#: the body joints looked up, in this order (errors list missing ones in it)
_LOOKUP = ("head", "neck", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_hand", "r_hand",
           "l_hipj", "r_hipj", "l_knee", "r_knee", "l_foot", "r_foot")
_REQUIRED = ("head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_hand", "r_hand",
             "l_hipj", "r_hipj", "l_knee", "r_knee", "l_foot", "r_foot")

# ---------------------------------------------------------------- plausibility thresholds
# Defined once for every file (never tuned per file). The CMU walk/hop files sit far inside them:
# bone lengths constant to 1e-14, standing height / body length 1.03-1.04, the head top at least 0.47
# body lengths above both ankles in every frame, fastest joint 9.5 m/s.
#: ankle → sole: a standing height is the head-top-to-ankle extent times this
SOLE_FACTOR = 1.06
#: standing height from the motion frames: this percentile over frames of the head-top-to-lowest-ankle
#: extent along the up axis. The median under-reads a walk (bent knees, heel lift): on the CMU files
#: it is 2.5-5 % below the upright height, the 90th percentile within 1 %.
STANDING_PERCENTILE = 90.0
#: the zero-rotation pose gives the height only when it is itself upright (head-to-feet direction
#: within ~18 degrees of the up axis, hips between) and agrees with the frames' standing height
#: within this ratio range; otherwise (bones along each joint's local x, a rest pose lying flat, ...)
#: the frames' standing height is used
REST_UPRIGHT_COS = 0.95
REST_AGREES_RATIO = (0.85, 1.2)
#: a bone (parent → child joint on the path to a keypoint) may change length over frames by at most
#: this fraction of its median length plus BONE_LENGTH_SLACK of the body length (mocap rounding,
#: short bones); rotations keep lengths exactly, so only broken position channels fail this
BONE_LENGTH_TOL = 0.05
BONE_LENGTH_SLACK = 0.005
#: standing height / body length (the summed ankle-knee-hip, hips-neck, neck-head-top segments): an
#: upright person gives ~1.0-1.06 (the sole factor; CMU 1.03-1.04); below the range the body is
#: never upright, so the scale would be wrong, above it the keypoints are mismapped
STANDING_TO_BODY_LENGTH = (0.8, 1.15)
#: scaled standing height, metres: a person (the dataset samples subjects of 1.6-1.9 m)
STANDING_HEIGHT_M = (0.5, 2.5)
#: the head top must be above both ankles by this fraction of the body length in at least this
#: fraction of frames (a fall, or a cartwheel in under a fifth of the frames, passes; a body upside
#: down, lying or read with a wrong up axis does not)
HEAD_ABOVE_FEET_MARGIN = 0.25
HEAD_ABOVE_FEET_MIN_FRACTION = 0.8
#: fastest plausible speed of any body joint between two frames, m/s: above the fastest human limb
#: motions (a thrower's hand, ~25 m/s; sprinting 12 m/s; CMU walks 9.5 m/s at most); a jump beyond it
#: is a teleport (a glitch or a misread channel)
JOINT_SPEED_MAX = 30.0


@dataclass
class Bvh:
    """A parsed BVH file. Joints are in file order (parents before children); end sites are joints
    named `<parent>_End` without channels."""

    path: str
    names: list[str]
    parents: list[int]
    offsets: np.ndarray                  # (J, 3) in file units
    channels: list[list[str]]            # per joint, e.g. ["Xposition", ..., "Zrotation"]
    motion: np.ndarray                   # (F, C) all channels, file order
    frame_time: float
    channel_start: list[int] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return self.motion.shape[0]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def position_replaces_offset(self) -> list[bool]:
        """Per joint: whether its position channels hold the whole local translation (they replace the
        OFFSET: MotionBuilder/Blender-style files with 6 channels on every joint, whose values repeat
        the offsets) rather than a displacement added to it. Decided from the data: replace where the
        channels' median is closer to the OFFSET than to zero. A zero OFFSET (the usual root) reads
        the same both ways."""
        out = []
        for j, chans in enumerate(self.channels):
            ks = [k for k, c in enumerate(chans) if c.endswith("position")]
            o = np.array([self.offsets[j]["XYZ".index(chans[k][0])] for k in ks])
            if not ks or not np.any(o):
                out.append(False)
                continue
            m = np.median(self.motion[:, [self.channel_start[j] + k for k in ks]], axis=0)
            out.append(bool(np.linalg.norm(m - o) < np.linalg.norm(m)))
        return out

    def rest_motion(self) -> np.ndarray:
        """The zero-rotation pose as one motion row (1, C): every rotation and the root's position at
        zero, other joints' position channels at their median over frames (so bones keep their
        length in files whose position channels replace the offsets)."""
        row = np.zeros((1, self.motion.shape[1]))
        for j, chans in enumerate(self.channels):
            if self.parents[j] < 0:
                continue
            for k, c in enumerate(chans):
                if c.endswith("position"):
                    i = self.channel_start[j] + k
                    row[0, i] = np.median(self.motion[:, i])
        return row

    def positions(self, frames: np.ndarray | None = None, rest: bool = False) -> np.ndarray:
        """Forward kinematics: joint positions (F, J, 3) in file units and file axes. `rest=True`
        gives the zero-rotation pose (`rest_motion`, one frame)."""
        replace = self.position_replaces_offset()
        motion = self.rest_motion() if rest else self.motion
        if frames is not None and not rest:
            motion = motion[frames]
        F, J = motion.shape[0], len(self.names)
        G_R = np.zeros((F, J, 3, 3))
        G_t = np.zeros((F, J, 3))
        for j in range(J):
            R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
            t = np.broadcast_to(self.offsets[j], (F, 3)).copy()
            for k, ch in enumerate(self.channels[j]):
                v = motion[:, self.channel_start[j] + k]
                kind, axis = ch[1:], ch[0].upper()
                if kind == "position":
                    if replace[j]:
                        t[:, "XYZ".index(axis)] = v
                    else:
                        t[:, "XYZ".index(axis)] += v
                else:  # rotations compose in the listed order (intrinsic): "Z X Y" is Rz @ Rx @ Ry
                    R = R @ _axis_rotation(axis, np.deg2rad(v))
            p = self.parents[j]
            if p < 0:
                G_R[:, j], G_t[:, j] = R, t
            else:
                G_R[:, j] = G_R[:, p] @ R
                G_t[:, j] = G_t[:, p] + np.einsum("fij,fj->fi", G_R[:, p], t)
        return G_t


def _axis_rotation(axis: str, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j], R[..., j, k], R[..., k, j], R[..., k, k] = c, -s, s, c
    return R


def load_bvh(path: str | Path) -> Bvh:
    """Parse a BVH file; any problem raises `BvhError` naming the file."""
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise BvhError(f"{path}: cannot read BVH file ({e})") from None
    tokens = text.split()
    try:
        return _parse(str(path), tokens)
    except BvhError:
        raise
    except (IndexError, ValueError) as e:
        raise BvhError(f"{path}: malformed BVH ({e})") from None


def _parse(path: str, tok: list[str]) -> Bvh:
    if not tok or tok[0].upper() != "HIERARCHY":
        raise BvhError(f"{path}: not a BVH file (no HIERARCHY header)")
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    i = 1
    last = -1
    while i < len(tok) and tok[i].upper() != "MOTION":
        t = tok[i]
        u = t.upper()
        if u in ("ROOT", "JOINT"):
            names.append(tok[i + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append(np.zeros(3))
            channels.append([])
            last = len(names) - 1
            i += 2
        elif u == "END":  # End Site
            parent = stack[-1]
            names.append(f"{names[parent]}_End")
            parents.append(parent)
            offsets.append(np.zeros(3))
            channels.append([])
            last = len(names) - 1
            i += 2
        elif t == "{":
            stack.append(last)
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif u == "OFFSET":
            offsets[last] = np.array([float(x) for x in tok[i + 1:i + 4]])
            i += 4
        elif u == "CHANNELS":
            n = int(tok[i + 1])
            chans = tok[i + 2:i + 2 + n]
            for c in chans:
                if c[1:].lower() not in ("position", "rotation") or c[0].upper() not in "XYZ":
                    raise BvhError(f"{path}: unknown channel {c!r} of joint {names[last]!r}")
            channels[last] = [c[0].upper() + c[1:].lower() for c in chans]
            i += 2 + n
        else:
            raise BvhError(f"{path}: unexpected token {t!r} in HIERARCHY")
    if not names:
        raise BvhError(f"{path}: no joints in HIERARCHY")
    if i >= len(tok):
        raise BvhError(f"{path}: no MOTION section")
    # MOTION / Frames: n / Frame Time: dt
    n_frames = int(tok[i + 2])
    frame_time = float(tok[i + 5])
    values = np.array(tok[i + 6:], dtype=float)
    starts, c = [], 0
    for ch in channels:
        starts.append(c)
        c += len(ch)
    if n_frames <= 0 or values.size < n_frames * c:
        raise BvhError(f"{path}: MOTION has {values.size} values, expected {n_frames} frames x {c} channels")
    if frame_time <= 0:
        raise BvhError(f"{path}: frame time {frame_time} is not positive")
    motion = values[: n_frames * c].reshape(n_frames, c)
    return Bvh(path, names, parents, np.array(offsets), channels, motion, frame_time, starts)


def _norm(name: str) -> str:
    return name.split(":")[-1].lower()


def name_key(name: str) -> tuple[str | None, str] | None:
    """(side, part) of a joint name: `'l'`/`'r'`/None and the name's other words joined in lower
    case, e.g. `mixamorig:LeftForeArm` → ('l', 'forearm'), `UpperArm_L` → ('l', 'upperarm'),
    `Thigh.L` → ('l', 'thigh'), `lhand` → ('l', 'hand'), `Neck` → (None, 'neck'). None when the name
    carries two different sides."""
    n = name.split(":")[-1]
    n = re.sub(r"([a-z0-9])([A-Z])", r"\1_\2", n)        # camelCase → camel_Case
    n = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1_\2", n)     # LShoulder → L_Shoulder
    words = [w for w in re.split(r"[^a-z0-9]+", n.lower()) if w and w not in _IGNORED_WORDS]
    sides = {_SIDES[w] for w in words if w in _SIDES}
    if len(sides) > 1:
        return None
    side = sides.pop() if sides else None
    part = "".join(w for w in words if w not in _SIDES)
    if side is None:  # a side glued to the part: lhand, lefthand, handleft
        for pre, sd in (("left", "l"), ("right", "r"), ("l", "l"), ("r", "r")):
            if part.startswith(pre) and part[len(pre):] in _ALL_PARTS:
                return sd, part[len(pre):]
        for suf, sd in (("left", "l"), ("right", "r")):
            if part.endswith(suf) and part[:-len(suf)] in _ALL_PARTS:
                return sd, part[:-len(suf)]
    return side, part


def joint_map(bvh: Bvh, aliases: dict[str, list[str]] | None = None) -> dict[str, int]:
    """Map body joint names → BVH joint indices: user `aliases` (exact joint names, case-insensitive,
    any "prefix:" removed) first, then the naming conventions (`BODY_PARTS`). Missing keypoints raise
    `BvhError` naming them and listing the skeleton's joints."""
    exact, keyed = {}, {}
    for j, n in enumerate(bvh.names):
        if n.endswith("_End"):
            continue
        exact.setdefault(_norm(n), j)
        k = name_key(n)
        if k is not None:
            keyed.setdefault(k, j)
    out, missing = {}, []
    for key in _LOOKUP:
        side, part = (key[0], key[2:]) if key[:2] in ("l_", "r_") else (None, key)
        j = next((exact[_norm(a)] for a in (aliases or {}).get(key, ()) if _norm(a) in exact), None)
        if j is None:
            j = next((keyed[(side, p)] for p in BODY_PARTS[part] if (side, p) in keyed), None)
        if j is not None:
            out[key] = j
        elif key in _REQUIRED:
            missing.append(key)
    if missing:
        raise BvhError(f"{bvh.path}: skeleton has no joint for keypoints {missing} "
                       f"(joints: {', '.join(n for n in bvh.names if not n.endswith('_End'))}); "
                       "pass name aliases for them")
    return out


#: file up axis → (index permutation into world x, y, z; cyclic, so handedness is kept)
_PERMS = {"x": [1, 2, 0], "y": [2, 0, 1], "z": [0, 1, 2]}


def _implausible(bvh: Bvh, check: str, detail: str) -> BvhError:
    return BvhError(f"{bvh.path}: implausible motion, failed check '{check}': {detail}")


def bvh_body(bvh: Bvh, height: float, aliases: dict | None = None, up_axis: str = "auto") -> np.ndarray:
    """Body joints (F, 16, 3) in world axes (z up, metres), scaled so that the standing height is
    `height`. The BVH's own root translation is kept (re-rooting is done in `motion.py`).

    `up_axis`: "auto" (the file axis along which head and feet are farthest apart over the frames,
    positive direction), or "x"/"y"/"z", optionally signed ("-y"). The standing height comes from the
    motion frames (`STANDING_PERCENTILE`), or from the zero-rotation pose where that is an upright
    pose agreeing with the frames. The motion is checked (bone lengths, head above feet, standing
    height, joint speed) and an implausible one raises `BvhError` naming the file and the check."""
    jm = joint_map(bvh, aliases)
    P = bvh.positions()                                              # (F, J, 3)
    if not np.isfinite(P).all():
        raise _implausible(bvh, "finite values", "the motion has NaN or infinite channel values")
    head_j = jm["head"]
    end = [j for j, p in enumerate(bvh.parents) if p == head_j and bvh.names[j].endswith("_End")]
    neck_j = jm.get("neck")
    feet = [jm["l_foot"], jm["r_foot"]]

    def top_of_head(X):
        if end:
            return X[..., end[0], :]
        below = X[..., neck_j, :] if neck_j is not None else 0.5 * (X[..., jm["l_shoulder"], :] + X[..., jm["r_shoulder"], :])
        return X[..., head_j, :] + 0.8 * (X[..., head_j, :] - below)

    length = _body_length(P, jm, top_of_head)
    _check_bones(bvh, P, jm, end, length)
    ax = up_axis.lower().lstrip("+")
    if ax == "auto":
        d = np.median(top_of_head(P) - 0.5 * (P[:, feet[0]] + P[:, feet[1]]), axis=0)
        ax = "xyz"[int(np.argmax(np.abs(d)))]
    sign = -1.0 if ax.startswith("-") else 1.0
    perm = _PERMS.get(ax.lstrip("-"))
    if perm is None:
        raise BvhError(f"{bvh.path}: up_axis must be 'auto', 'x', 'y' or 'z' (optionally '-y' ...), got {up_axis!r}")
    rest = bvh.positions(rest=True)[0]                               # (J, 3)
    P, rest = P[..., perm], rest[..., perm]                          # cyclic: keeps handedness
    if sign < 0:  # 180 degrees about the world x axis: up and y flip
        P, rest = P * [1.0, -1.0, -1.0], rest * [1.0, -1.0, -1.0]
    top = top_of_head(P)
    above = top[:, 2] - P[:, feet, 2].max(axis=1) > HEAD_ABOVE_FEET_MARGIN * length
    if above.mean() < HEAD_ABOVE_FEET_MIN_FRACTION:
        raise _implausible(bvh, "head above feet", f"the head is above the feet in {above.mean():.0%} of frames "
                           f"along the up axis {ax!r} (at least {HEAD_ABOVE_FEET_MIN_FRACTION:.0%} needed): the "
                           "body is upside down or lying, or up_axis is wrong")
    extent = top[:, 2] - P[:, feet, 2].min(axis=1)
    standing = float(np.percentile(extent, STANDING_PERCENTILE)) * SOLE_FACTOR
    rest_top = top_of_head(rest)
    rest_low = rest[feet, 2].min()
    raw_h = (rest_top[2] - rest_low) * SOLE_FACTOR  # ankle → sole
    if not _rest_is_standing(rest, rest_top, jm, raw_h, standing):
        raw_h = standing
    ratio = standing / length if length > 0 else np.inf
    if not raw_h > 0 or not STANDING_TO_BODY_LENGTH[0] <= ratio <= STANDING_TO_BODY_LENGTH[1]:
        raise _implausible(bvh, "standing height", f"the standing height over frames is {ratio:.2f} of the body "
                           f"length (ankle-knee-hip-neck-head), expected {STANDING_TO_BODY_LENGTH[0]}-"
                           f"{STANDING_TO_BODY_LENGTH[1]}: the body is never upright or keypoints are mismapped")
    s = height / raw_h
    if not STANDING_HEIGHT_M[0] <= standing * s <= STANDING_HEIGHT_M[1]:
        raise _implausible(bvh, "standing height", f"the standing height after scaling is {standing * s:.2f} m, "
                           f"outside {STANDING_HEIGHT_M[0]}-{STANDING_HEIGHT_M[1]} m")
    P = P * s
    F = P.shape[0]
    body = np.zeros((F, len(BODY_NAMES), 3))
    for k, name in enumerate(BODY_NAMES):
        if name in jm and name != "head":
            body[:, k] = P[:, jm[name]]
    body[:, 0] = top_of_head(P)
    if neck_j is None:
        body[:, NECK] = 0.5 * (body[:, 3] + body[:, 4])
    body[:, 2] = 0.5 * (body[:, L_HIPJ] + body[:, R_HIPJ])
    body[:, 1] = nose_point(body, height)
    _check_speed(bvh, body)
    return body


def _body_length(P: np.ndarray, jm: dict[str, int], top_of_head) -> float:
    """Median over frames of the summed ankle-knee-hip (mean of both legs), hips-neck and
    neck-head-top segment lengths (file units): about the upright height whatever the pose."""
    def seg(a, b):
        return np.linalg.norm(a - b, axis=-1)

    legs = 0.5 * sum(seg(P[:, jm[f"{s}_foot"]], P[:, jm[f"{s}_knee"]]) + seg(P[:, jm[f"{s}_knee"]], P[:, jm[f"{s}_hipj"]])
                     for s in "lr")
    neck = P[:, jm["neck"]] if "neck" in jm else 0.5 * (P[:, jm["l_shoulder"]] + P[:, jm["r_shoulder"]])
    hips = 0.5 * (P[:, jm["l_hipj"]] + P[:, jm["r_hipj"]])
    head = P[:, jm["head"]]
    trunk = seg(hips, neck) + seg(neck, head) + seg(head, top_of_head(P))
    return float(np.median(legs + trunk))


def _check_bones(bvh: Bvh, P: np.ndarray, jm: dict[str, int], end: list[int], length: float) -> None:
    """Every bone on the paths from the root to the mapped joints keeps its length over frames."""
    bones = set()
    for j in list(jm.values()) + end[:1]:
        while bvh.parents[j] >= 0:
            bones.add(j)
            j = bvh.parents[j]
    for j in sorted(bones):
        p = bvh.parents[j]
        ln = np.linalg.norm(P[:, j] - P[:, p], axis=-1)               # (F,)
        med = float(np.median(ln))
        dev = np.abs(ln - med)
        f = int(np.argmax(dev))
        if dev[f] > BONE_LENGTH_TOL * med + BONE_LENGTH_SLACK * length:
            raise _implausible(bvh, "bone lengths", f"bone {bvh.names[p]} -> {bvh.names[j]} is {ln[f]:.4g} long in "
                               f"frame {f} and {med:.4g} (median) over the motion (file units; allowed change "
                               f"{BONE_LENGTH_TOL:.0%} + {BONE_LENGTH_SLACK:.1%} of the body length)")


def _check_speed(bvh: Bvh, body: np.ndarray) -> None:
    """No body joint moves faster than `JOINT_SPEED_MAX` between two frames."""
    if body.shape[0] < 2:
        return
    v = np.linalg.norm(np.diff(body, axis=0), axis=-1) / bvh.frame_time     # (F-1, 16) m/s
    f, k = np.unravel_index(int(np.argmax(v)), v.shape)
    if v[f, k] > JOINT_SPEED_MAX:
        n = int((v[f] > JOINT_SPEED_MAX).sum())
        raise _implausible(bvh, "joint speed", f"joint {BODY_NAMES[k]} jumps {v[f, k] * bvh.frame_time:.2f} m "
                           f"between frames {f} and {f + 1} ({v[f, k]:.0f} m/s, at most {JOINT_SPEED_MAX:.0f} m/s "
                           f"for a person; {n} of {v.shape[1]} body joints too fast there): a teleport")


def _rest_is_standing(rest: np.ndarray, rest_top: np.ndarray, jm: dict[str, int], raw_h: float,
                      standing: float) -> bool:
    """Whether the zero-rotation pose (world axes) is an upright standing pose agreeing with the
    frames' standing height."""
    feet = rest[[jm["l_foot"], jm["r_foot"]]]
    up = rest_top - feet.mean(axis=0)
    hips_z = 0.5 * (rest[jm["l_hipj"], 2] + rest[jm["r_hipj"], 2])
    if not (raw_h > 0 and standing > 0 and feet[:, 2].max() < hips_z < rest_top[2]):
        return False
    upright = up[2] >= REST_UPRIGHT_COS * np.linalg.norm(up)
    return bool(upright and REST_AGREES_RATIO[0] <= raw_h / standing <= REST_AGREES_RATIO[1])


def nose_point(body: np.ndarray, height: float) -> np.ndarray:
    """A point ahead of the head centre, along the body's forward direction (..., 16, 3) → (..., 3)."""
    sh = body[..., 3, :] - body[..., 4, :]
    fwd = np.cross(sh, np.array([0.0, 0.0, 1.0]))
    fwd /= np.maximum(np.linalg.norm(fwd, axis=-1, keepdims=True), 1e-9)
    head_c = body[..., 0, :] - np.array([0.0, 0.0, 0.065 * height])
    return head_c + 0.06 * height * fwd - np.array([0.0, 0.0, 0.01 * height])
