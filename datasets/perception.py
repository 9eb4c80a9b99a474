"""Perception stage (stage 2 of `mimicam-build`, docs/interface.md §3 "Stage caches").

Per sampled frame: is the subject found, its 13 keypoints (pixels of the stored frame), a
confidence per keypoint, the subject box, the 3D pose and the upper-body orientation.

Backends:
- `gt` (synthetic clips): reads gt.npz at the ingest `gt_index`, maps the pixels through the ingest
  fit (scale + crop), and optionally mimics a detector: Gaussian pixel noise, per-keypoint dropout,
  whole-frame misses, all seeded per clip. Keypoints that are not visible in the render (occluded,
  behind the camera, outside the stored frame) count as not detected when `use_visibility`.
  `noise_rel` adds keypoint noise in units of the subject's box height (a detector's error grows with
  the person's size), and `orientation: lifted` takes the upper-body yaw from those noisy 2D keypoints
  with the yolo backend's own 2D lift (`lifted_orientation`) instead of the exact 3D skeleton, so that
  rendered and real clips get the feature from the same estimator (issue #16).
- `mediapipe` (real clips): detector + crop + pose, as the thesis did (YOLOv3 then OpenPose on the
  crop) because pose on a whole aerial frame misses small people: OpenCV's HOG people detector on a
  2x upscaled frame (searched near the previous box first), a square crop around the box with a
  margin, upscaled, mediapipe pose on it, landmarks mapped back. Without a HOG box the crop of the
  previous box is tried, then (optionally) pose on the full frame.
- `yolo` (real clips, default of `dataset=build_folder`): YOLO11n-pose on crops of the source-resolution
  frames and a tracker of the filmed person (`person_tracking.py`); 2D keypoints from the same
  detection, 3D lifted from them (or mediapipe on the crop), mapped to stored pixels by
  `source_to_ingest_detection`.

Clips with an annotation file (`person_boxes_xywh.txt` / `groundtruth_rect.txt`) get their detection
accuracy (`clip_detection_accuracy`) in `stages/perception/<clip_id>.detection.json` and the build summary.

A frame counts as detected when the subject box is found (HOG, or pose landmarks). Missing data is
filled from the previous frame (thesis §4.3.2): a missed frame copies the whole previous result; a
keypoint not found in a detected frame copies its previous position. Filled values get confidence 0.
Before the first detection, values are copied back from the first detection (still confidence 0).
"""

from __future__ import annotations

import json
import re
import time
import zlib
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from mimicam.core.jsonio import atomic_write_json
from mimicam.datasets.geometry import NUM_KEYPOINTS, upper_body_orientation
from mimicam.datasets.lens import map_boxes
from mimicam.datasets.pipeline import ClipRef, ClipRejected, Stage, atomic_save_npz, load_npz
from mimicam.datasets.sources import (
    IngestStage,
    ingest_frame_paths,
    lens_to_ingest_pixels,
    read_ingest_frame,
    read_source_frames,
    source_to_ingest_pixels,
)

# camera axes (x right, y down, z forward) → a z-up frame (x, z_c, -y_c), so that the world-frame
# helpers (subject_frame, upper_body_orientation) apply to camera-frame skeletons of a level camera
CAM_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def camera_frame_orientation(keypoints3d_cam: np.ndarray) -> np.ndarray:
    """Upper-body yaw θ (docs/interface.md §1) of skeletons (..., 13, 3) given in camera axes,
    taking camera -y as up (the shoulder line decides; a level camera is assumed)."""
    kp = np.asarray(keypoints3d_cam, float) @ CAM_TO_ZUP.T
    return upper_body_orientation(kp, CAM_TO_ZUP)


def ffill_index(mask: np.ndarray) -> np.ndarray:
    """Index (T,) of the last t' <= t with mask[t'] (before the first: the first one). mask must be non-empty."""
    T = len(mask)
    idx = np.maximum.accumulate(np.where(mask, np.arange(T), -1))
    idx[idx < 0] = int(np.argmax(mask))
    return idx


def ffill_poses(keypoints3d: np.ndarray, has_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame skeletons (T, 13, 3) and their upper-body yaw (T,) with every frame without a pose
    taking the previous pose's (the first pose's before it); no pose at all: unchanged and θ = 0."""
    if not has_pose.any():
        return keypoints3d, np.zeros(len(keypoints3d))
    idx = ffill_index(has_pose)
    return keypoints3d[idx], camera_frame_orientation(keypoints3d)[idx]


def fill_from_previous(detected: np.ndarray, keypoints2d: np.ndarray, confidence: np.ndarray,
                       bbox_xywh: np.ndarray, keypoints3d: np.ndarray, orientation: np.ndarray):
    """Fill missed frames and missing keypoints from the previous frame (see module doc).

    detected (T,), keypoints2d (T, 13, 2), confidence (T, 13), bbox_xywh (T, 4), keypoints3d (T, 13, 3),
    orientation (T,). Returns filled copies (keypoints2d, confidence, bbox, keypoints3d, orientation);
    confidence is 0 on every filled value."""
    det = np.asarray(detected, bool)
    kp2, kp3 = np.array(keypoints2d, np.float32), np.array(keypoints3d, np.float32)
    conf = np.where(det[:, None], confidence, 0.0).astype(np.float32)
    box, ori = np.array(bbox_xywh, np.float32), np.array(orientation, np.float32)
    T = len(det)
    if T == 0 or not det.any():
        return kp2, conf, box, kp3, ori
    # frame level: copy the last detected frame forward, the first detected frame backward
    idx = ffill_index(det)
    kp2, kp3, box, ori = kp2[idx], kp3[idx], box[idx], ori[idx]
    # keypoint level, inside detected frames: same rule per keypoint on the confidence
    have = conf > 0  # (T, 13)
    for j in range(kp2.shape[1]):
        if not have[:, j].any():
            continue
        kp2[:, j] = kp2[ffill_index(have[:, j]), j]
    return kp2, conf, box, kp3, ori


def _clip_boxes(box: np.ndarray, W: int, H: int) -> np.ndarray:
    """Clip (..., 4) xywh boxes to the frame."""
    x0 = np.clip(box[..., 0], 0, W)
    y0 = np.clip(box[..., 1], 0, H)
    x1 = np.clip(box[..., 0] + box[..., 2], 0, W)
    y1 = np.clip(box[..., 1] + box[..., 3], 0, H)
    return np.stack([x0, y0, x1 - x0, y1 - y0], -1)


def clip_rng(seed: int, clip_id: str) -> np.random.Generator:
    """Per-clip generator: the same clip gets the same draws whatever else is in the build."""
    return np.random.default_rng([int(seed), zlib.crc32(clip_id.encode())])


# ------------------------------------------------------------------------------------------ gt backend

#: keypoints (confidence > 0) a 2D lift needs for a pose (yolo backend; the gt backend's `lifted` orientation)
MIN_POSE_KEYPOINTS = 5
ORIENTATIONS = ("gt", "lifted")


def lifted_orientation(keypoints2d: np.ndarray, confidence: np.ndarray,
                       min_keypoints: int = MIN_POSE_KEYPOINTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 2D lift's camera-frame skeletons (T, 13, 3), has_pose (T,) and upper-body yaw (T,) of keypoints
    (T, 13, 2) with confidences (T, 13): frames with fewer than `min_keypoints` found keypoints take the
    previous pose (the first pose's before it); no pose at all: zeros and θ = 0."""
    from mimicam.datasets.person_tracking import lift_keypoints

    T = len(keypoints2d)
    kp3 = np.zeros((T, NUM_KEYPOINTS, 3))
    has_pose = (np.asarray(confidence) > 0).sum(1) >= int(min_keypoints)
    for t in np.nonzero(has_pose)[0]:
        kp3[t] = lift_keypoints(keypoints2d[t], confidence[t])
    kp3, ori = ffill_poses(kp3, has_pose)
    return kp3, has_pose, ori


def perceive_gt(clip: ClipRef, ingest: dict[str, np.ndarray], *, noise_px: float = 0.0,
                noise_rel: float = 0.0, dropout: float = 0.0, miss_prob: float = 0.0,
                use_visibility: bool = True, orientation: str = "gt", seed: int = 0) -> dict[str, np.ndarray]:
    """Raw (unfilled) perception of a synthetic clip from its ground truth."""
    if orientation not in ORIENTATIONS:
        raise ValueError(f"perception gt orientation: {orientation!r}; expected one of {ORIENTATIONS}")
    if not clip.gt_path or not Path(clip.gt_path).is_file():
        raise ClipRejected(clip.clip_id, "perception", f"gt backend needs gt.npz, not found: {clip.gt_path}")
    gt = load_npz(Path(clip.gt_path))
    gi = ingest["gt_index"]
    if (gi < 0).any():
        raise ClipRejected(clip.clip_id, "perception", "gt backend on a clip without ground truth "
                                                       "(gt_index = -1); use the mediapipe backend")
    W, H = (int(v) for v in ingest["image_size"])
    # source (render) pixels → stored pixels, from K_stored = M @ K_gt
    M = ingest["K"] @ np.linalg.inv(gt["K"])
    A = M[:2]  # (2, 3)
    T = len(gi)
    kp2 = gt["keypoints2d"][gi] @ A[:, :2].T + A[:, 2]  # (T, 13, 2)
    box = gt["bbox_xywh"][gi].astype(np.float64).copy()  # (T, 4)
    box[:, :2] = box[:, :2] @ A[:, :2].T + A[:, 2]
    box[:, 2:] = box[:, 2:] * np.diag(A[:, :2])
    box = _clip_boxes(box, W, H)
    if float(ingest.get("lens_k1", 0.0)):  # the frames were undistorted at ingest: so are the GT pixels
        kp2 = lens_to_ingest_pixels(ingest, kp2)
        box = map_boxes(box, lambda uv: lens_to_ingest_pixels(ingest, uv), (W, H))
    kp3 = gt["keypoints3d"][gi]  # (T, 13, 3) world
    ori = upper_body_orientation(kp3, gt["R_c2w"][gi])  # (T,)

    rng = clip_rng(seed, clip.clip_id)
    # draw every stream whatever the options, so changing one option leaves the others' draws alone
    noise = rng.normal(0.0, 1.0, size=(T, NUM_KEYPOINTS, 2))
    drop = rng.random((T, NUM_KEYPOINTS)) < dropout
    miss = rng.random(T) < miss_prob

    present = np.ones((T, NUM_KEYPOINTS), bool)
    if use_visibility:
        inside = (kp2[..., 0] >= 0) & (kp2[..., 0] < W) & (kp2[..., 1] >= 0) & (kp2[..., 1] < H)
        present = gt["visible"][gi].astype(bool) & inside
    kp2 = kp2 + (noise_px + noise_rel * box[:, 3])[:, None, None] * noise
    present &= ~drop
    detected = ~miss & present.any(axis=1) & (box[:, 2] > 0) & (box[:, 3] > 0)
    if orientation == "lifted":
        ori = lifted_orientation(kp2, present.astype(np.float64))[2]
    return {
        "detected": detected,
        "keypoints2d": kp2.astype(np.float32),
        "confidence": present.astype(np.float32),
        "bbox_xywh": box.astype(np.float32),
        "keypoints3d": kp3.astype(np.float32),
        "orientation": ori.astype(np.float32),
        "keypoints3d_frame": "world",
    }


# ----------------------------------------------------------------------------------- mediapipe backend

# mediapipe pose landmark indices (subject's own left/right)
_MP = {"nose": 0, "l_ear": 7, "r_ear": 8, "l_shoulder": 11, "r_shoulder": 12, "l_elbow": 13, "r_elbow": 14, "l_wrist": 15,
           "r_wrist": 16, "l_hip": 23, "r_hip": 24, "l_knee": 25, "r_knee": 26, "l_ankle": 27, "r_ankle": 28}
# our keypoints 3..12 (shoulders .. feet) straight from one landmark each
_DIRECT = [_MP[n] for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
                            "l_knee", "r_knee", "l_ankle", "r_ankle")]


def landmarks_to_keypoints(lm: np.ndarray) -> np.ndarray:
    """33 mediapipe landmarks (33, D) → our 13 keypoints (13, D) (D = 2, 3 or more columns).

    head (top of head): the mid-ear point moved up along the neck (shoulders → ears) by half the neck
    length, a yaw-independent estimate; hip: mid-hip; hands: wrists; feet: ankles."""
    lm = np.asarray(lm, float)
    ear = 0.5 * (lm[_MP["l_ear"]] + lm[_MP["r_ear"]])
    sho = 0.5 * (lm[_MP["l_shoulder"]] + lm[_MP["r_shoulder"]])
    head = ear + 0.5 * (ear - sho)
    hip = 0.5 * (lm[_MP["l_hip"]] + lm[_MP["r_hip"]])
    return np.vstack([head, lm[_MP["nose"]], hip, lm[_DIRECT]])


def landmark_confidence(vis: np.ndarray) -> np.ndarray:
    """Per-keypoint confidence (13,) from the 33 landmark visibilities (33,)."""
    v = np.asarray(vis, float)
    head = min(max(v[_MP["l_ear"]], v[_MP["r_ear"]]), 0.5 * (v[_MP["l_shoulder"]] + v[_MP["r_shoulder"]]))
    hip = min(v[_MP["l_hip"]], v[_MP["r_hip"]])
    return np.concatenate([[head, v[_MP["nose"]], hip], v[_DIRECT]])


# how a frame's subject box was found (`found_by` in the perception cache)
FOUND_NONE, FOUND_HOG, FOUND_POSE, FOUND_TRACK = 0, 1, 2, 3


class PersonPoseDetector:
    """HOG person detector + template tracker + crop + mediapipe pose for one clip (stateful).

    Per frame: HOG near the previous box (a full-frame HOG search when there is none); without a HOG
    box, the previous box's patch is followed by normalised cross-correlation (a prediction only);
    pose runs on a square crop around the HOG or predicted box. The box counts as found when HOG or
    pose finds the subject, or when the tracker matches well (NCC ≥ `track_min_ncc`) for at most
    `max_track_frames` frames in a row. Without a box and without a previous box, pose on the whole
    frame is tried (close shots, where HOG's full-body window does not fit)."""

    def __init__(self, static_image_mode: bool = True, model_complexity: int = 1,
                 min_detection_confidence: float = 0.3, min_visibility: float = 0.5,
                 hog_upscale: float = 2.0, hog_hit_threshold: float = 0.0, hog_track_threshold: float = -0.5,
                 hog_scale: float = 1.05, track_radius: float = 2.5, track_min_ncc: float = 0.6,
                 max_track_frames: int = 4, lost_after: int = 8, crop_margin: float = 1.2,
                 crop_size: int = 256, full_frame_pose: bool = True):
        import mediapipe as mp  # lazy: only this backend needs it

        self.pose = mp.solutions.pose.Pose(static_image_mode=static_image_mode,
                                           model_complexity=model_complexity,
                                           min_detection_confidence=min_detection_confidence)
        self.hog = cv2.HOGDescriptor()
        self.hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        self.min_visibility, self.hog_upscale = float(min_visibility), float(hog_upscale)
        self.hog_hit_threshold, self.hog_track_threshold = float(hog_hit_threshold), float(hog_track_threshold)
        self.hog_scale, self.track_radius = float(hog_scale), float(track_radius)
        self.track_min_ncc, self.max_track_frames, self.lost_after = float(track_min_ncc), int(max_track_frames), int(lost_after)
        self.crop_margin, self.crop_size = float(crop_margin), int(crop_size)
        self.full_frame_pose = full_frame_pose
        self.prev_box: np.ndarray | None = None
        self.prev_gray: np.ndarray | None = None
        self.n_tracked = 0  # consecutive frames found by the tracker only
        self.n_lost = 0     # consecutive frames without a found box

    def close(self) -> None:
        self.pose.close()

    # -- detector
    def hog_boxes(self, gray: np.ndarray, roi: tuple[int, int, int, int] | None = None,
                  hit_threshold: float | None = None):
        """HOG people boxes (N, 4) xywh in frame pixels and scores (N,), searched in roi (x0, y0, x1, y1)."""
        x0, y0 = 0, 0
        if roi is not None:
            x0, y0, x1, y1 = roi
            gray = gray[y0:y1, x0:x1]
        s = self.hog_upscale
        img = cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR) if s != 1 else gray
        if img.shape[0] < 128 or img.shape[1] < 64:
            return np.zeros((0, 4)), np.zeros(0)
        thr = self.hog_hit_threshold if hit_threshold is None else hit_threshold
        rects, weights = self.hog.detectMultiScale(img, hitThreshold=thr, winStride=(8, 8), padding=(8, 8),
                                                   scale=self.hog_scale)
        if len(rects) == 0:
            return np.zeros((0, 4)), np.zeros(0)
        rects = np.asarray(rects, float) / s
        rects[:, 0] += x0
        rects[:, 1] += y0
        return rects, np.asarray(weights, float).reshape(-1)

    def _pick(self, rects: np.ndarray, weights: np.ndarray) -> np.ndarray | None:
        """The box nearest the previous one (within one box height), else the best scored."""
        if len(rects) == 0:
            return None
        if self.prev_box is None:
            return rects[int(np.argmax(weights))]
        d = np.linalg.norm(_centre(rects) - _centre(self.prev_box), axis=1)
        i = int(np.argmin(d))
        return rects[i] if d[i] <= max(self.prev_box[3], 20.0) else None

    def _search_roi(self, box: np.ndarray, W: int, H: int) -> tuple[int, int, int, int]:
        x, y, w, h = box
        r = self.track_radius * max(w, h, 40.0) / 2
        cx, cy = x + w / 2, y + h / 2
        return (int(max(0, cx - r)), int(max(0, cy - r)), int(min(W, cx + r)), int(min(H, cy + r)))

    def track(self, gray: np.ndarray) -> tuple[np.ndarray | None, float]:
        """Follow the previous box's patch into this frame (NCC template match): (box, score)."""
        if self.prev_box is None or self.prev_gray is None:
            return None, 0.0
        H, W = gray.shape
        x, y, w, h = (round(v) for v in self.prev_box)
        x, y = max(0, x), max(0, y)
        w, h = min(w, W - x), min(h, H - y)
        if w < 4 or h < 4:
            return None, 0.0
        tpl = self.prev_gray[y:y + h, x:x + w]
        rx0, ry0 = max(0, x - h), max(0, y - h)
        win = gray[ry0:min(H, y + 2 * h), rx0:min(W, x + w + h)]
        if win.shape[0] < h or win.shape[1] < w:
            return None, 0.0
        res = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
        _, score, _, loc = cv2.minMaxLoc(res)
        return np.array([rx0 + loc[0], ry0 + loc[1], w, h], float), float(score)

    # -- pose
    def pose_in_box(self, rgb: np.ndarray, box: np.ndarray | None):
        """Mediapipe pose on a square crop around `box` (None: the whole frame).

        Returns (landmarks (33, 2) frame pixels, visibility (33,), world landmarks (33, 3)) or None."""
        H, W = rgb.shape[:2]
        if box is None:
            side = float(max(W, H))
            x0, y0 = (W - side) / 2, (H - side) / 2
        else:
            x, y, w, h = box
            side = max(w, h) * (1 + 2 * self.crop_margin)
            x0, y0 = x + w / 2 - side / 2, y + h / 2 - side / 2
        ix0, iy0, iside = int(np.floor(x0)), int(np.floor(y0)), int(np.ceil(side))
        pad = max(0, -ix0, -iy0, ix0 + iside - W, iy0 + iside - H)
        src = cv2.copyMakeBorder(rgb, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=(0, 0, 0)) if pad else rgb
        crop = src[iy0 + pad:iy0 + pad + iside, ix0 + pad:ix0 + pad + iside]
        size = self.crop_size if box is not None else max(self.crop_size, iside)
        crop = cv2.resize(crop, (size, size), interpolation=cv2.INTER_CUBIC if iside < size else cv2.INTER_AREA)
        res = self.pose.process(np.ascontiguousarray(crop))
        if res.pose_landmarks is None:
            return None
        lm = np.array([[p.x, p.y, p.visibility] for p in res.pose_landmarks.landmark])  # (33, 3)
        uv = lm[:, :2] * iside + np.array([ix0, iy0])  # (33, 2) frame pixels
        world = np.array([[p.x, p.y, p.z] for p in res.pose_world_landmarks.landmark])  # (33, 3)
        return uv, lm[:, 2], world

    def __call__(self, rgb: np.ndarray) -> dict[str, Any]:
        """Find the subject in one RGB frame (H, W, 3) of the clip (frames in order)."""
        H, W = rgb.shape[:2]
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        box, found_by = None, FOUND_NONE
        predicted, ncc = None, 0.0
        if self.prev_box is not None:
            box = self._pick(*self.hog_boxes(gray, self._search_roi(self.prev_box, W, H), self.hog_track_threshold))
            if box is None:
                predicted, ncc = self.track(gray)
        else:
            box = self._pick(*self.hog_boxes(gray))
        if box is not None:
            found_by = FOUND_HOG
        crop_box = box if box is not None else (predicted if predicted is not None else self.prev_box)
        pose = None
        if crop_box is not None:
            pose = self._near(self.pose_in_box(rgb, crop_box), crop_box)
        elif self.full_frame_pose:
            pose = self._accept(self.pose_in_box(rgb, None))
        out = {"detected": False, "box": np.zeros(4), "keypoints2d": np.zeros((NUM_KEYPOINTS, 2)),
               "confidence": np.zeros(NUM_KEYPOINTS), "keypoints3d": np.zeros((NUM_KEYPOINTS, 3)),
               "has_pose": pose is not None, "found_by": FOUND_NONE}
        if pose is not None:
            uv, vis, world = pose
            conf = landmark_confidence(vis)
            out["keypoints2d"] = landmarks_to_keypoints(uv)
            out["confidence"] = np.where(conf >= self.min_visibility, conf, 0.0)
            out["keypoints3d"] = landmarks_to_keypoints(world)  # camera axes, origin mid-hip, metres
            if box is None:
                box, found_by = self._landmark_box(uv, vis, W, H, like=crop_box), FOUND_POSE
        if box is None and predicted is not None and ncc >= self.track_min_ncc \
                and self.n_tracked < self.max_track_frames:
            box, found_by = predicted, FOUND_TRACK
        self.prev_gray = gray
        if box is not None:
            out["detected"], out["box"], out["found_by"] = True, np.asarray(box, float), found_by
            self.prev_box = np.asarray(box, float)
            self.n_tracked = self.n_tracked + 1 if found_by == FOUND_TRACK else 0
            self.n_lost = 0
        else:
            self.n_lost += 1
            if predicted is not None:
                self.prev_box = predicted  # keep following the best guess for the next search
            if self.n_lost >= self.lost_after:
                self.prev_box = None  # lost: search the whole frame again
        return out

    def _accept(self, pose):
        """A pose found on the whole frame counts only if both shoulders are clearly visible (hips
        may be out of the picture in close shots)."""
        if pose is None:
            return None
        vis = pose[1]
        return pose if float(min(vis[_MP["l_shoulder"]], vis[_MP["r_shoulder"]])) >= self.min_visibility else None

    def _near(self, pose, box):
        """A pose on a crop counts only if its torso centre lies within one box height of the box centre."""
        if pose is None:
            return None
        torso = pose[0][[_MP["l_shoulder"], _MP["r_shoulder"], _MP["l_hip"], _MP["r_hip"]]].mean(0)
        return pose if np.linalg.norm(torso - _centre(box)) <= max(box[3], 10.0) else None

    def _landmark_box(self, uv, vis, W, H, like=None) -> np.ndarray:
        """Subject box from the landmarks (padded for the top of the head and the feet)."""
        pts = uv[vis >= self.min_visibility] if (vis >= self.min_visibility).sum() >= 4 else uv
        x0, y0 = pts.min(0)
        x1, y1 = pts.max(0)
        h = y1 - y0
        y0 -= 0.12 * h
        y1 += 0.05 * h
        return _clip_boxes(np.array([x0, y0, x1 - x0, y1 - y0]), W, H)


def _centre(box: np.ndarray) -> np.ndarray:
    box = np.asarray(box, float)
    return box[..., :2] + box[..., 2:] / 2


def perceive_mediapipe(clip: ClipRef, ingest: dict[str, np.ndarray], frames: list[Path],
                       progress: bool = False, **options: Any) -> dict[str, np.ndarray]:
    """Raw (unfilled) perception of a real clip with HOG + crop + mediapipe pose."""
    det = PersonPoseDetector(**options)
    T = len(frames)
    detected = np.zeros(T, bool)
    kp2, conf = np.zeros((T, NUM_KEYPOINTS, 2)), np.zeros((T, NUM_KEYPOINTS))
    kp3, box = np.zeros((T, NUM_KEYPOINTS, 3)), np.zeros((T, 4))
    has_pose = np.zeros(T, bool)
    found_by = np.zeros(T, np.int8)
    try:
        for t, f in enumerate(tqdm(frames, desc=f"perception {clip.clip_id}", disable=not progress,
                                   leave=False)):
            r = det(read_ingest_frame(f, clip.clip_id))
            detected[t], box[t], kp2[t], conf[t], kp3[t] = (r["detected"], r["box"], r["keypoints2d"],
                                                            r["confidence"], r["keypoints3d"])
            has_pose[t], found_by[t] = r["has_pose"], r["found_by"]
    finally:
        det.close()
    # orientation from the 3D shoulder line; frames with a box but no pose take the previous pose's 3D
    # (the first pose's before it); a clip without any pose gets θ = 0
    kp3, ori = ffill_poses(kp3, has_pose)
    # keypoints without a pose sit at the box centre (confidence 0) unless a previous one fills them
    no_pose = detected & ~has_pose
    kp2[no_pose] = (box[no_pose, :2] + box[no_pose, 2:] / 2)[:, None, :]
    return {"detected": detected, "keypoints2d": kp2.astype(np.float32), "confidence": conf.astype(np.float32),
            "bbox_xywh": box.astype(np.float32), "keypoints3d": kp3.astype(np.float32),
            "orientation": ori.astype(np.float32), "keypoints3d_frame": "camera", "has_pose": has_pose,
            "found_by": found_by}


# ---------------------------------------------------------------------------------------- yolo backend

def source_to_ingest_detection(ingest: dict[str, np.ndarray], box: np.ndarray, keypoints2d: np.ndarray):
    """A source-pixel box (..., 4) xywh and keypoints (..., 13, 2) → stored-frame pixels (the ingest fit
    and lens, `sources.source_to_ingest_pixels`); boxes are clipped to the stored frame."""
    W, H = (int(v) for v in ingest["image_size"])
    box_i = map_boxes(box, lambda uv: source_to_ingest_pixels(ingest, uv), (W, H))
    return box_i, source_to_ingest_pixels(ingest, keypoints2d)


def perceive_yolo(clip: ClipRef, ingest: dict[str, np.ndarray], progress: bool = False,
                  pose3d: str = "lift", hint_from_annotation: bool = True,
                  min_pose_keypoints: int = MIN_POSE_KEYPOINTS,
                  detector: dict[str, Any] | None = None, tracker: dict[str, Any] | None = None,
                  mediapipe: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Raw (unfilled) perception of a real clip: YOLO11n-pose on crops of the source frames, the filmed
    person tracked (`person_tracking.SubjectTracker`), 2D keypoints from the same detection, 3D from
    mediapipe on the source crop (`pose3d: mediapipe`, where it finds the person) or the 2D lift.

    `hint_from_annotation`: where the clip has an annotation file, its first annotated box only says
    which detected person is the subject (the tracking benchmark's protocol); nothing else is read."""
    from mimicam.datasets.person_tracking import SubjectTracker, YoloPoseDetector, lift_keypoints

    if pose3d not in ("lift", "mediapipe"):
        raise ValueError(f"perception yolo.pose3d: {pose3d!r}; expected 'lift' or 'mediapipe'")
    tr = SubjectTracker(YoloPoseDetector(**(detector or {})), **(tracker or {}))
    mp_det = PersonPoseDetector(**(mediapipe or {})) if pose3d == "mediapipe" else None
    src_index = np.asarray(ingest["source_index"], np.int64)
    hint_k, hint_box = -1, None
    ann = load_annotation(clip) if hint_from_annotation else None
    if ann is not None:
        ok = [k for k, si in enumerate(src_index) if si < len(ann[1]) and np.isfinite(ann[1][si]).all()]
        if ok:
            hint_k, hint_box = ok[0], ann[1][src_index[ok[0]]]
    T = len(src_index)
    detected, has_pose = np.zeros(T, bool), np.zeros(T, bool)
    kp2, conf = np.zeros((T, NUM_KEYPOINTS, 2)), np.zeros((T, NUM_KEYPOINTS))
    kp3, box = np.zeros((T, NUM_KEYPOINTS, 3)), np.zeros((T, 4))
    found_by, score = np.zeros(T, np.int8), np.zeros(T, np.float32)
    try:
        frames = read_source_frames(clip, src_index)
        for t, rgb in enumerate(tqdm(frames, total=T, desc=f"perception {clip.clip_id}", disable=not progress,
                                     leave=False)):
            r = tr(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), hint=hint_box if t == hint_k else None)
            found_by[t], box[t], score[t] = r["found_by"], r["box"], r["score"]
            if not r["found"]:
                continue
            detected[t], kp2[t], conf[t] = True, r["keypoints2d"], r["confidence"]
            pose = mp_det._near(mp_det.pose_in_box(rgb, r["box"]), r["box"]) if mp_det is not None else None
            if pose is not None:
                kp3[t], has_pose[t] = landmarks_to_keypoints(pose[2]), True
            elif (conf[t] > 0).sum() >= min_pose_keypoints:
                kp3[t], has_pose[t] = lift_keypoints(kp2[t], conf[t]), True
    finally:
        if mp_det is not None:
            mp_det.close()
    box_source = box.copy()
    box, kp2 = source_to_ingest_detection(ingest, box, kp2)
    kp3, ori = ffill_poses(kp3, has_pose)
    no_pose = detected & ~(conf > 0).any(1)
    kp2[no_pose] = (box[no_pose, :2] + box[no_pose, 2:] / 2)[:, None, :]
    return {"detected": detected, "keypoints2d": kp2.astype(np.float32), "confidence": conf.astype(np.float32),
            "bbox_xywh": box.astype(np.float32), "keypoints3d": kp3.astype(np.float32),
            "orientation": ori.astype(np.float32), "keypoints3d_frame": "camera", "has_pose": has_pose,
            "found_by": found_by, "bbox_xywh_source": box_source.astype(np.float32), "score": score}


# ---------------------------------------------------------------------------------- detection accuracy

ANNOTATION_FILES = ("person_boxes_xywh.txt", "groundtruth_rect.txt")


def annotation_path(clip: ClipRef) -> Path | None:
    """The clip's annotated subject boxes, if any: `person_boxes_xywh.txt` or `groundtruth_rect.txt`
    in the frames folder or the clip folder (frames clips), `<video stem>.person_boxes_xywh.txt` /
    `<stem>.groundtruth_rect.txt` beside a video file."""
    path = Path(clip.path)
    if clip.kind == "video":
        dirs, names = [path.parent], [f"{path.stem}.{n}" for n in ANNOTATION_FILES]
    elif clip.kind == "frames":
        dirs, names = list(dict.fromkeys([path, Path(clip.source or path)])), list(ANNOTATION_FILES)
    else:
        return None
    for d in dirs:
        for n in names:
            if (d / n).is_file():
                return d / n
    return None


def load_annotation(clip: ClipRef) -> tuple[Path, np.ndarray] | None:
    """(file, boxes (N, 4) xywh in source pixels, NaN where the subject is not visible) or None.
    One box per line, source frame i on line i + 1, numbers split by commas, tabs or spaces."""
    path = annotation_path(clip)
    if path is None:
        return None
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        parts = [p for p in re.split(r"[,\s]+", line.strip()) if p]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"{path}:{n}: expected 4 numbers x,y,w,h (or nan), got {line!r}") from None
        if len(vals) != 4:
            raise ValueError(f"{path}:{n}: expected 4 numbers x,y,w,h (or nan), got {len(vals)}")
        rows.append(vals if vals[2] > 0 and vals[3] > 0 else [np.nan] * 4)
    return path, np.asarray(rows, float).reshape(-1, 4)


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of xywh boxes (..., 4)."""
    x0, y0 = np.maximum(a[..., 0], b[..., 0]), np.maximum(a[..., 1], b[..., 1])
    x1 = np.minimum(a[..., 0] + a[..., 2], b[..., 0] + b[..., 2])
    y1 = np.minimum(a[..., 1] + a[..., 3], b[..., 1] + b[..., 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def frame_ranges(frames: list[int]) -> str:
    """1, 2, 3, 7 → '1-3, 7'."""
    out, start, prev = [], None, None
    for f in list(frames) + [None]:
        if start is not None and (f is None or f != prev + 1 and f != prev):
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = None
        if f is not None and start is None:
            start = f
        prev = f
    return ", ".join(out)


def detection_accuracy(detected: np.ndarray, boxes: np.ndarray, annotated: np.ndarray,
                       frame_numbers: np.ndarray) -> dict[str, Any]:
    """Found-and-correct accuracy of per-frame subject boxes against annotated boxes (same pixels).

    detected (T,), boxes (T, 4), annotated (T, 4) (NaN: not annotated / not visible), frame_numbers (T,)
    the source frame numbers (1-based) to name. Correct: detected, box centre within half the
    annotated height of the annotated centre. IoU median over annotated frames (0 where not found).
    Identity switches: detected annotated frames going from on the subject (centre within one annotated
    height) to off it."""
    det = np.asarray(detected, bool)
    ann = np.isfinite(annotated).all(1)
    c = boxes[:, :2] + boxes[:, 2:] / 2
    g = annotated[:, :2] + annotated[:, 2:] / 2
    dist = np.where(ann, np.linalg.norm(c - np.nan_to_num(g), axis=1), np.inf)
    h = np.where(ann, annotated[:, 3], np.nan)
    correct = det & ann & (dist <= h / 2)
    iou = np.where(det & ann, _iou(boxes, np.nan_to_num(annotated)), 0.0)[ann]
    on = (dist <= h)[det & ann]
    switches = int(np.sum(on[:-1] & ~on[1:])) if len(on) > 1 else 0
    n = int(ann.sum())
    failed = [int(f) for f in np.asarray(frame_numbers)[ann & ~correct]]
    return {"annotated": n, "found_correct": round(float(correct.sum() / n), 4) if n else None,
            "iou_median": round(float(np.median(iou)), 4) if n else None, "id_switches": switches,
            "found_unannotated": int((det & ~ann).sum()), "failed_frames": failed}


def clip_detection_accuracy(clip: ClipRef, ingest: dict[str, np.ndarray], raw: dict[str, np.ndarray]) -> dict[str, Any] | None:
    """`detection_accuracy` of one clip's perception against its annotation file (None without one):
    in source pixels where the backend gives source boxes (yolo), else in stored-frame pixels."""
    loaded = load_annotation(clip)
    if loaded is None:
        return None
    path, ann_src = loaded
    si = np.asarray(ingest["source_index"], np.int64)
    ann = np.full((len(si), 4), np.nan)
    inside = si < len(ann_src)
    ann[inside] = ann_src[si[inside]]
    if "bbox_xywh_source" in raw:
        boxes = raw["bbox_xywh_source"].astype(float)
    else:  # map the annotation into the stored frames, unclipped, with the same function
        fin = np.isfinite(ann).all(1)
        lo = source_to_ingest_pixels(ingest, np.nan_to_num(ann[:, :2]))
        hi = source_to_ingest_pixels(ingest, np.nan_to_num(ann[:, :2] + ann[:, 2:]))
        ann = np.where(fin[:, None], np.concatenate([lo, hi - lo], 1), np.nan)
        boxes = raw["bbox_xywh"].astype(float)
    out = detection_accuracy(raw["detected"], boxes, ann, si + 1)
    return {"annotation": str(path), **out}


def detection_sidecar(build_root: Path, clip_id: str) -> Path:
    """`stages/perception/<clip_id>.detection.json`: the clip's detection accuracy (also when rejected)."""
    return Path(build_root) / "stages" / PerceptionStage.name / f"{clip_id}.detection.json"


def detection_rows(build_root: Path, clips: list[ClipRef]) -> list[dict[str, Any]]:
    """Detection accuracy of the clips that have one (read from their sidecars), for the build summary."""
    rows = []
    for c in clips:
        p = detection_sidecar(build_root, c.clip_id)
        if p.is_file():
            rows.append({"clip_id": c.clip_id, **json.loads(p.read_text())})
    return rows


def detection_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """Markdown lines of the detection accuracy table (empty without rows)."""
    if not rows:
        return []
    lines = ["", "Detection accuracy against annotated boxes (sampled frames):", "",
             "| clip | backend | annotated | found & correct | IoU median | id switches | ms/frame | failed frames |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        fc = "" if r.get("found_correct") is None else f"{r['found_correct']:.3f}"
        iou = "" if r.get("iou_median") is None else f"{r['iou_median']:.3f}"
        lines.append(f"| {r['clip_id']} | {r.get('backend', '')} | {r['annotated']} | {fc} | {iou} | "
                     f"{r['id_switches']} | {r.get('ms_per_frame', '')} | {frame_ranges(r['failed_frames'])} |")
    n = sum(r["annotated"] for r in rows)
    ok = sum(round((r["found_correct"] or 0) * r["annotated"]) for r in rows)
    if n:
        lines.append(f"| all | | {n} | {ok / n:.3f} | | {sum(r['id_switches'] for r in rows)} | | |")
    return lines


# ----------------------------------------------------------------------------------------------- stage

BACKENDS = ("gt", "mediapipe", "yolo")


class PerceptionStage(Stage):
    """Stage 2: subject box, 13 keypoints, 3D pose and orientation per sampled frame."""

    name = "perception"

    def __init__(self, backend: str = "gt", min_detect_ratio: float = 0.8, seed: int = 0,
                 noise_px: float = 0.0, noise_rel: float = 0.0, dropout: float = 0.0, miss_prob: float = 0.0,
                 use_visibility: bool = True, orientation: str = "gt", mediapipe: dict[str, Any] | None = None,
                 yolo: dict[str, Any] | None = None, progress: bool = False):
        if backend not in BACKENDS:
            raise ValueError(f"PerceptionStage: unknown backend {backend!r}; expected one of {BACKENDS}")
        if orientation not in ORIENTATIONS:
            raise ValueError(f"PerceptionStage: unknown orientation {orientation!r}; expected one of {ORIENTATIONS}")
        self.backend, self.min_detect_ratio, self.seed = backend, float(min_detect_ratio), int(seed)
        self.gt_options = {"noise_px": float(noise_px), "noise_rel": float(noise_rel), "dropout": float(dropout),
                           "miss_prob": float(miss_prob), "use_visibility": bool(use_visibility),
                           "orientation": str(orientation)}
        self.mediapipe_options = dict(mediapipe or {})
        self.yolo_options = dict(yolo or {})
        self.progress = progress

    def run(self, clip: ClipRef, build_root: Path) -> dict[str, Any]:
        build_root = Path(build_root)
        ing_path = IngestStage().output_path(build_root, clip.clip_id)
        if not ing_path.is_file():
            raise ClipRejected(clip.clip_id, self.name, f"ingest cache {ing_path} missing: run ingest first")
        ingest = load_npz(ing_path)
        t0 = time.perf_counter()
        if self.backend == "gt":
            raw = perceive_gt(clip, ingest, seed=self.seed, **self.gt_options)
        elif self.backend == "yolo":
            raw = perceive_yolo(clip, ingest, progress=self.progress, **self.yolo_options)
        else:
            frames = ingest_frame_paths(build_root, clip.clip_id, len(ingest["timestamps"]))
            raw = perceive_mediapipe(clip, ingest, frames, progress=self.progress, **self.mediapipe_options)
        det = raw["detected"]
        ms = round(1000 * (time.perf_counter() - t0) / max(len(det), 1), 1)
        ratio = float(det.mean()) if len(det) else 0.0
        acc = clip_detection_accuracy(clip, ingest, raw) if self.backend != "gt" else None
        side = detection_sidecar(build_root, clip.clip_id)
        if acc is not None:
            acc.update(backend=self.backend, ms_per_frame=ms, detect_ratio=round(ratio, 4))
            atomic_write_json(side, acc)
        else:
            side.unlink(missing_ok=True)
        if ratio < self.min_detect_ratio:
            missed = [int(v) + 1 for v in np.asarray(ingest["source_index"])[~det]]
            scored = "" if acc is None else (f"; against {acc['annotation']}: found and correct in "
                                             f"{acc['found_correct']:.3f} of {acc['annotated']} annotated frames")
            raise ClipRejected(clip.clip_id, self.name,
                               f"subject found in {int(det.sum())}/{len(det)} frames of {Path(clip.path)} "
                               f"(detect ratio {ratio:.3f} < min_detect_ratio {self.min_detect_ratio:g}, "
                               f"{self.backend} backend); not found in source frames {frame_ranges(missed)}{scored}")
        kp2, conf, box, kp3, ori = fill_from_previous(det, raw["keypoints2d"], raw["confidence"],
                                                      raw["bbox_xywh"], raw["keypoints3d"], raw["orientation"])
        extra = {k: raw[k] for k in ("has_pose", "found_by", "bbox_xywh_source", "score") if k in raw}
        atomic_save_npz(
            self.output_path(build_root, clip.clip_id),
            keypoints2d=kp2,                                   # (T, 13, 2) float32 pixels
            confidence=conf,                                   # (T, 13) float32, 0 where filled
            detected=det.astype(bool),                         # (T,)
            bbox_xywh=box,                                     # (T, 4) float32 pixels
            keypoints3d=kp3,                                   # (T, 13, 3) float32
            keypoints3d_frame=np.array(raw["keypoints3d_frame"]),
            orientation=ori,                                   # (T,) float32 radians
            detect_ratio=np.float64(ratio),
            **extra,
        )
        info = {"frames": len(det), "detect_ratio": round(ratio, 3), "ms_per_frame": ms}
        if acc is not None:
            info.update(found_correct=acc["found_correct"], iou_median=acc["iou_median"], id_switches=acc["id_switches"])
        return info
