"""Frames, keypoints and styles shared by every part of Mimicam (see docs/interface.md §1).

World: right-handed, z up, metres. Camera: OpenCV (x right, y down, z forward). Poses are stored
camera-to-world: a world point X maps to camera coordinates R_c2w.T @ (X - t_c2w).
"""

from __future__ import annotations

import numpy as np

STYLE_NAMES: tuple[str, ...] = ("fly-by", "fly-through", "follow", "orbiting", "super-dolly")
STYLE_IDS: dict[str, int] = {name: i for i, name in enumerate(STYLE_NAMES)}
#: styles whose sense of turning is the operator's free choice (the renderer draws it: an orbit's direction, the
#: side a fly-by passes on), so that a one-shot policy must take it from the demo (recipe.data.turn_aligned)
FREE_TURN_STYLES: tuple[str, ...] = ("fly-by", "orbiting")
#: rendered cameras of no style (style id -1): random waypoints (thesis Table 4.2's baseline) and a hovering
#: drone; `dataset.camera: other` keeps those that pass none of the five geometric tests
RANDOM_STYLE, HOVER_STYLE = "random", "hover"
NON_STYLES: tuple[str, ...] = (RANDOM_STYLE, HOVER_STYLE)
#: the style extractor's sixth class when trained with clips of no style (`recipe.data.other_roots`): real
#: footage holds clips of none of the five (issue #16), which a five-way classifier can only force
OTHER = "other"
STYLE_CLASSES: tuple[str, ...] = STYLE_NAMES + (OTHER,)
OTHER_ID = STYLE_CLASSES.index(OTHER)

KEYPOINT_NAMES: tuple[str, ...] = (
    "head", "nose", "hip",
    "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_hand", "r_hand",
    "l_knee", "r_knee", "l_foot", "r_foot",
)
NUM_KEYPOINTS = len(KEYPOINT_NAMES)
L_SHOULDER, R_SHOULDER = KEYPOINT_NAMES.index("l_shoulder"), KEYPOINT_NAMES.index("r_shoulder")


def _flip_perm() -> tuple[int, ...]:
    perm = []
    for name in KEYPOINT_NAMES:
        if name.startswith("l_"):
            name = "r_" + name[2:]
        elif name.startswith("r_"):
            name = "l_" + name[2:]
        perm.append(KEYPOINT_NAMES.index(name))
    return tuple(perm)


#: keypoint index permutation that swaps the subject's left and right (horizontal flip)
FLIP_PERM: tuple[int, ...] = _flip_perm()


def style_id(name: str) -> int:
    """Style id of a style name; a clear error lists the known names."""
    try:
        return STYLE_IDS[name]
    except KeyError:
        raise ValueError(f"unknown style {name!r}; known styles: {', '.join(STYLE_NAMES)}") from None


def intrinsics(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """Pinhole K (square pixels, principal point at the image centre) for a horizontal field of view."""
    f = 0.5 * width / np.tan(np.deg2rad(hfov_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def world_to_camera(points_w: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray) -> np.ndarray:
    """Points (..., 3) in world → camera coordinates, for one pose R_c2w (3, 3), t_c2w (3,)."""
    return (np.asarray(points_w) - t_c2w) @ R_c2w


def project(points_w: np.ndarray, K: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray):
    """Project world points (..., 3) → pixels (..., 2) and depth (...,) for one camera pose."""
    pc = world_to_camera(points_w, R_c2w, t_c2w)
    z = pc[..., 2]
    safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = (pc[..., :2] / safe[..., None]) * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])
    return uv, z


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """Camera-to-world rotation (OpenCV axes) of a camera at `eye` looking at `target`."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z = z / max(np.linalg.norm(z), 1e-12)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight up/down: pick any horizontal x
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def yaw_pitch_to_R(yaw: float, pitch: float) -> np.ndarray:
    """Camera-to-world rotation for a level camera (no roll) with heading `yaw` (rad, from world +x
    towards +y) and `pitch` (rad, positive looks up)."""
    d = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    return look_at(np.zeros(3), d)


def skeleton_centre(keypoints3d: np.ndarray) -> np.ndarray:
    """Centre of the 3D skeleton (mean of the 13 keypoints), (..., 13, 3) → (..., 3)."""
    return np.asarray(keypoints3d).mean(axis=-2)


def subject_frame(keypoints3d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Subject-oriented frame of thesis Eq. 4.1 for keypoints (..., 13, 3).

    Returns (R_s2w (..., 3, 3) with columns x_s, y_s, z_s; origin (..., 3)). x_s is the subject's
    forward direction (horizontal), y_s its left, z_s world up.
    """
    kp = np.asarray(keypoints3d, float)
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), kp.shape[:-2] + (3,))
    shoulder = kp[..., L_SHOULDER, :] - kp[..., R_SHOULDER, :]
    shoulder = shoulder / np.maximum(np.linalg.norm(shoulder, axis=-1, keepdims=True), 1e-12)
    return _upright_frame(np.cross(shoulder, z)), skeleton_centre(kp)


def _upright_frame(forward: np.ndarray) -> np.ndarray:
    """Columns x_s (the horizontal `forward` (..., 3), normalised), y_s = z_s × x_s, z_s = world up."""
    x = forward / np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-12)
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), x.shape)
    return np.stack([x, np.cross(z, x), z], axis=-1)


#: the subject's heading is smoothed over this Gaussian sigma (s): the rendered operators frame against it
#: (`styles.subject_ref`, `style_tests.travel_heading`), and the shot's subject frame uses it (a walker's
#: shoulder line swings 4-13 degrees a frame at 4 fps with each stride; README, session 40)
HEADING_SMOOTH_S = 0.8


def camera_in_subject_frame(keypoints3d: np.ndarray, t_c2w: np.ndarray, fps: float | None = None) -> np.ndarray:
    """Camera position T_s (..., 3) in the subject-oriented frame (the viewpoint part of the shot). With
    `fps` (keypoints (T, 13, 3) of consecutive frames) the frame's heading is smoothed over time
    (`smoothed_subject_frame`); without it, each frame's own Eq. 4.1 frame."""
    R_s2w, origin = subject_frame(keypoints3d) if fps is None else smoothed_subject_frame(keypoints3d, fps)
    d = np.asarray(t_c2w, float) - origin
    return np.einsum("...ji,...j->...i", R_s2w, d)


def smoothed_subject_frame(keypoints3d: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 4.1's frame of (T, 13, 3) keypoints at `fps` with its forward direction x_s smoothed over
    `HEADING_SMOOTH_S` (Gaussian): the heading the person travels and is framed by, not the shoulder
    line's swing with each stride. Frames without keypoints (NaN) stay NaN and do not count."""
    R, origin = subject_frame(keypoints3d)
    fwd = R[:, :2, 0]                                                      # (T, 2) horizontal x_s
    ok = np.isfinite(fwd).all(axis=1)
    if ok.sum() < 2:
        return R, origin
    # a Gaussian over the frames there are, not a padded one (a reflection at the clip's ends would repeat
    # the last stride's swing there); only the sum's direction is kept, so the weights need no normalising
    sigma = max(HEADING_SMOOTH_S * float(fps), 1e-9)
    r = int(4 * sigma) + 1
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    f = np.stack([np.convolve(np.where(ok, fwd[:, c], 0.0), k)[r:r + len(fwd)] for c in range(2)], axis=1)
    R_s = _upright_frame(np.concatenate([f, np.zeros((len(f), 1))], axis=1))
    R_s[~ok] = np.nan
    return R_s, origin


def upper_body_orientation(keypoints3d: np.ndarray, R_c2w: np.ndarray) -> np.ndarray:
    """Upper-body yaw θ relative to the camera (docs/interface.md §1): 0 faces the camera,
    +π/2 faces screen-right. keypoints3d (..., 13, 3), R_c2w (..., 3, 3) → (...,)."""
    R_s2w, _ = subject_frame(keypoints3d)
    fwd_w = R_s2w[..., :, 0]
    f = np.einsum("...ji,...j->...i", np.asarray(R_c2w, float), fwd_w)  # forward in camera frame
    return np.arctan2(f[..., 0], -f[..., 2])


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (..., 3) of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, float)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(angle)
    small = s < 1e-6
    scale = np.where(small, 0.5, angle / (2.0 * np.where(small, 1.0, s)))
    out = w * scale[..., None]
    # near π the antisymmetric part vanishes: recover the axis from the symmetric part
    near_pi = small & (angle > 1.0)
    if np.any(near_pi):
        Rp = R[near_pi]
        axes = []
        for M in Rp:
            B = (M + np.eye(3)) / 2.0
            k = int(np.argmax(np.diag(B)))
            a = B[:, k] / np.sqrt(max(B[k, k], 1e-12))
            axes.append(a * np.pi)
        out[near_pi] = np.array(axes)
    return out


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from axis-angle vectors (..., 3) (Rodrigues)."""
    w = np.asarray(w, float)
    theta = np.linalg.norm(w, axis=-1, keepdims=True)
    k = w / np.maximum(theta, 1e-12)
    Kx = np.zeros(w.shape[:-1] + (3, 3))
    Kx[..., 0, 1], Kx[..., 0, 2] = -k[..., 2], k[..., 1]
    Kx[..., 1, 0], Kx[..., 1, 2] = k[..., 2], -k[..., 0]
    Kx[..., 2, 0], Kx[..., 2, 1] = -k[..., 1], k[..., 0]
    th = theta[..., None]
    return np.eye(3) + np.sin(th) * Kx + (1.0 - np.cos(th)) * (Kx @ Kx)
