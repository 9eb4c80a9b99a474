"""BVH motion-capture loader: any standard hierarchy, any joint names and channel order.

`load_bvh` parses the file, `Bvh.positions` runs forward kinematics, `bvh_body` maps the joints to
the 13 keypoints (plus the two hip joints and the neck used by the renderer) through name aliases,
converts to the z-up world and scales the skeleton to a subject height.
"""

from __future__ import annotations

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

#: default name aliases (case-insensitive, any "prefix:" removed), tried in order
DEFAULT_ALIASES: dict[str, tuple[str, ...]] = {
    "head": ("Head", "head", "HeadTop", "Head1"),
    "neck": ("Neck", "Neck1", "lowerneck", "upperneck"),
    "l_shoulder": ("LeftArm", "LeftShoulder", "LShoulder", "L_Shoulder", "LeftUpperArm", "l_upperarm"),
    "r_shoulder": ("RightArm", "RightShoulder", "RShoulder", "R_Shoulder", "RightUpperArm", "r_upperarm"),
    "l_elbow": ("LeftForeArm", "LeftElbow", "LElbow", "L_Elbow", "LeftLowerArm", "l_forearm"),
    "r_elbow": ("RightForeArm", "RightElbow", "RElbow", "R_Elbow", "RightLowerArm", "r_forearm"),
    "l_hand": ("LeftHand", "LeftWrist", "LWrist", "L_Wrist", "LHand", "l_hand"),
    "r_hand": ("RightHand", "RightWrist", "RWrist", "R_Wrist", "RHand", "r_hand"),
    "l_hipj": ("LeftUpLeg", "LeftHip", "LHip", "L_Hip", "LeftThigh", "LeftUpperLeg", "l_thigh"),
    "r_hipj": ("RightUpLeg", "RightHip", "RHip", "R_Hip", "RightThigh", "RightUpperLeg", "r_thigh"),
    "l_knee": ("LeftLeg", "LeftKnee", "LKnee", "L_Knee", "LeftShin", "LeftLowerLeg", "l_calf"),
    "r_knee": ("RightLeg", "RightKnee", "RKnee", "R_Knee", "RightShin", "RightLowerLeg", "r_calf"),
    "l_foot": ("LeftFoot", "LeftAnkle", "LAnkle", "L_Ankle", "l_foot"),
    "r_foot": ("RightFoot", "RightAnkle", "RAnkle", "R_Ankle", "r_foot"),
}
_REQUIRED = ("head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_hand", "r_hand",
             "l_hipj", "r_hipj", "l_knee", "r_knee", "l_foot", "r_foot")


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

    def positions(self, frames: np.ndarray | None = None, rest: bool = False) -> np.ndarray:
        """Forward kinematics: joint positions (F, J, 3) in file units and file axes. `rest=True`
        gives the rest pose (all channels zero, one frame)."""
        motion = np.zeros((1, self.motion.shape[1])) if rest else self.motion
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
                    t[:, "XYZ".index(axis)] += v
                else:  # rotations compose in the listed order (intrinsic)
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


def joint_map(bvh: Bvh, aliases: dict[str, list[str]] | None = None) -> dict[str, int]:
    """Map body joint names → BVH joint indices; missing keypoints raise `BvhError` naming them."""
    al = {k: tuple(v) for k, v in DEFAULT_ALIASES.items()}
    for k, v in (aliases or {}).items():
        al[k] = tuple(v) + al.get(k, ())
    lookup = {}
    for j, n in enumerate(bvh.names):
        if not n.endswith("_End"):
            lookup.setdefault(_norm(n), j)
    out, missing = {}, []
    for key, names in al.items():
        for n in names:
            if _norm(n) in lookup:
                out[key] = lookup[_norm(n)]
                break
        else:
            if key in _REQUIRED:
                missing.append(key)
    if missing:
        raise BvhError(f"{bvh.path}: skeleton has no joint for keypoints {missing} "
                       f"(joints: {', '.join(n for n in bvh.names if not n.endswith('_End'))}); "
                       "pass name aliases for them")
    return out


def bvh_body(bvh: Bvh, height: float, aliases: dict | None = None, up_axis: str = "y") -> np.ndarray:
    """Body joints (F, 16, 3) in world axes (z up, metres), scaled so that the rest pose is `height`
    tall. The BVH's own root translation is kept (re-rooting is done in `motion.py`)."""
    jm = joint_map(bvh, aliases)
    P = bvh.positions()                                              # (F, J, 3)
    rest = bvh.positions(rest=True)[0]                               # (J, 3)
    perm = {"y": [2, 0, 1], "z": [0, 1, 2]}.get(up_axis.lower())
    if perm is None:
        raise BvhError(f"{bvh.path}: up_axis must be 'y' or 'z', got {up_axis!r}")
    P, rest = P[..., perm], rest[..., perm]                          # cyclic: keeps handedness
    head_j = jm["head"]
    end = [j for j, p in enumerate(bvh.parents) if p == head_j and bvh.names[j].endswith("_End")]
    neck_j = jm.get("neck")

    def top_of_head(X):
        if end:
            return X[..., end[0], :]
        below = X[..., neck_j, :] if neck_j is not None else 0.5 * (X[..., jm["l_shoulder"], :] + X[..., jm["r_shoulder"], :])
        return X[..., head_j, :] + 0.8 * (X[..., head_j, :] - below)

    rest_top = top_of_head(rest)
    feet = [jm["l_foot"], jm["r_foot"]]
    rest_low = rest[feet, 2].min()
    raw_h = (rest_top[2] - rest_low) * 1.06  # ankle → sole
    if not raw_h > 0:
        raise BvhError(f"{bvh.path}: rest pose has no height along the {up_axis!r} axis; set up_axis")
    s = height / raw_h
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
    return body


def nose_point(body: np.ndarray, height: float) -> np.ndarray:
    """A point ahead of the head centre, along the body's forward direction (..., 16, 3) → (..., 3)."""
    sh = body[..., 3, :] - body[..., 4, :]
    fwd = np.cross(sh, np.array([0.0, 0.0, 1.0]))
    fwd /= np.maximum(np.linalg.norm(fwd, axis=-1, keepdims=True), 1e-9)
    head_c = body[..., 0, :] - np.array([0.0, 0.0, 0.065 * height])
    return head_c + 0.06 * height * fwd - np.array([0.0, 0.0, 0.01 * height])
