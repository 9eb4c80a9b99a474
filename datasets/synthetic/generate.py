"""Synthetic clips on disk (docs/interface.md §2): one clip → video.mp4 + gt.npz + meta.json, and a
dataset of N clips generated in parallel with resume.

Each clip is fully determined by (dataset seed, clip index, config): same inputs, same bytes in
gt.npz and the same video frames. A clip is written into a temporary folder and renamed into place,
so a folder `clips/<clip_id>/` is always complete; a rerun skips those clips.
"""

from __future__ import annotations

import io
import json
import logging
import os
import shutil
import warnings
import zipfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mimicam.core.jsonio import json_default
from mimicam.datasets.geometry import (
    STYLE_IDS,
    STYLE_NAMES,
    intrinsics,
    project,
    rotation_exp,
    upper_body_orientation,
)
from mimicam.datasets.synthetic.bvh import bvh_body, load_bvh
from mimicam.datasets.synthetic.errors import SynthConfigError, SynthError, TrajectoryError
from mimicam.datasets.synthetic.lens import render_frame_lens
from mimicam.datasets.synthetic.motion import (
    EXTRA_MOTIONS,
    PROCEDURAL_MOTIONS,
    WANDER,
    bvh_motion,
    procedural_motion,
    procedural_on_path,
    smooth,
)
from mimicam.datasets.synthetic.render import (
    apply_gain,
    exposure_gains,
    h264_roundtrip,
    jpeg_roundtrip,
    postprocess,
    random_look,
)
from mimicam.datasets.synthetic.styles import (
    HOVER_STYLE,
    NO_FRAMING,
    NOMINAL_DISTANCE,
    NON_STYLES,
    RANDOM_STYLE,
    STYLE_FUNCTIONS,
    Framing,
    Limits,
    make_trajectory,
    subject_ref,
)
from mimicam.datasets.synthetic.world import ALL_MATERIALS, make_world

log = logging.getLogger(__name__)
VERSION = 1
GT_FILES = ("gt.npz", "meta.json", "video.mp4")
MOVING_STYLES = ("follow", "super-dolly")
MOVING_MOTIONS = ("walk", "run", "ride")
CODECS = ("none", "jpeg", "h264")
CAMERAS = ("styles", "random", "other")
MIN_MIXED_SECONDS = 4.0


def default_bvh_dir() -> Path:
    """`<repo>/../shared/data/mocap` (the shared CMU files beside the repository)."""
    return Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mocap"


def bvh_files(motions: dict) -> list[str]:
    """The BVH files of a `motions` config: `bvh_files`, else the *.bvh in `bvh_dir` (default
    `default_bvh_dir()`), sorted; [] when there are none."""
    files = motions.get("bvh_files")
    if files:
        return [str(f) for f in files]
    d = motions.get("bvh_dir")
    d = Path(d) if d else default_bvh_dir()
    return sorted(str(p.resolve()) for p in d.glob("*.bvh")) if d.is_dir() else []


@dataclass
class SyntheticDataset:
    """Configuration of a synthetic dataset (built by Hydra from configs/dataset/synthetic*.yaml)."""

    n_clips: int = 5
    clip_seconds: float = 12.0
    fps: float = 12.0
    width: int = 640
    height: int = 480
    hfov_deg: float | list = 70.0            # degrees, or [lo, hi]: uniform per clip
    workers: int = 1
    camera: str = "styles"                   # "styles" (the five + mixes), "random" (baseline) or "other"
                                             # (no style: hover or random cameras passing none of the five tests)
    styles: list = field(default_factory=lambda: list(STYLE_NAMES))
    style_weights: list | None = None        # relative frequency of each single style
    mixed_fraction: float = 0.2              # fraction of clips that mix 2-3 styles
    max_mixed_styles: int = 3
    transition_seconds: float = 1.5
    subject_height: list = field(default_factory=lambda: [1.6, 1.9])
    motions: dict = field(default_factory=dict)
    limits: dict = field(default_factory=dict)
    world: dict = field(default_factory=dict)
    effects: dict = field(default_factory=dict)
    framing: dict = field(default_factory=dict)   # subject screen height, distance, altitude (see `clip_framing`)
    people: dict = field(default_factory=dict)    # other people: count, companions, distance (see `other_people`)
    lens: dict = field(default_factory=dict)  # k1: radial distortion (datasets/synthetic/lens.py)

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------ config checks
    def validate(self) -> None:
        if self.camera not in CAMERAS:
            raise SynthConfigError(f"dataset.camera must be one of {', '.join(CAMERAS)}, got {self.camera!r}")
        for s in self.styles:
            if s not in STYLE_FUNCTIONS or s in NON_STYLES:
                raise SynthConfigError(f"unknown style {s!r} in dataset.styles; known: {', '.join(STYLE_NAMES)}")
        if not self.styles and self.camera == "styles":
            raise SynthConfigError("dataset.styles is empty")
        if self.style_weights is not None and (len(self.style_weights) != len(self.styles)
                                               or min(self.style_weights) < 0 or sum(self.style_weights) <= 0):
            raise SynthConfigError(f"dataset.style_weights {self.style_weights} must be {len(self.styles)} "
                                   "non-negative numbers with a positive sum")
        if not 0 <= self.mixed_fraction <= 1:
            raise SynthConfigError(f"dataset.mixed_fraction={self.mixed_fraction} must be in [0, 1]")
        if self.n_clips < 0 or self.clip_seconds <= 0 or self.fps <= 0 or self.width < 16 or self.height < 16:
            raise SynthConfigError(f"bad clip size: n_clips={self.n_clips} clip_seconds={self.clip_seconds} "
                                   f"fps={self.fps} size={self.width}x{self.height}")
        fov = self.hfov_deg if isinstance(self.hfov_deg, (list, tuple)) else [self.hfov_deg] * 2
        if len(fov) != 2 or not 10 <= fov[0] <= fov[1] <= 150:
            raise SynthConfigError(f"dataset.hfov_deg={self.hfov_deg} must be a number or [lo, hi] in [10, 150]")
        self._validate_variation()
        lo, hi = self.subject_height
        if not 0.5 <= lo <= hi <= 2.5:
            raise SynthConfigError(f"dataset.subject_height={self.subject_height} must be [lo, hi] within 0.5-2.5 m")
        Limits(**self.limits)
        if set(self.lens) - {"k1"} or not -0.5 <= float(self.lens.get("k1", 0.0)) <= 0.5:
            raise SynthConfigError(f"dataset.lens={self.lens}: expected {{k1: value in [-0.5, 0.5]}}")
        known = PROCEDURAL_MOTIONS + EXTRA_MOTIONS
        for k in list(self.motions.get("procedural", PROCEDURAL_MOTIONS)) + list(self.motions.get("on_water") or []):
            if k not in known:
                raise SynthConfigError(f"unknown procedural motion {k!r}; known: {', '.join(known)}")
            if k in EXTRA_MOTIONS and k not in (self.motions.get("speeds") or {}):
                raise SynthConfigError(f"motion {k!r} needs a speed range: dataset.motions.speeds.{k}: [lo, hi] m/s")
        mats = self.world.get("materials") or []
        for m in mats:
            if m not in ALL_MATERIALS:
                raise SynthConfigError(f"unknown ground material {m!r}; known: {', '.join(ALL_MATERIALS)}")
        if isinstance(mats, dict) and (min(mats.values()) < 0 or sum(mats.values()) <= 0):
            raise SynthConfigError(f"dataset.world.materials weights {mats} must be >= 0 with a positive sum")
        for f in self.bvh_files():
            if not Path(f).is_file():
                raise SynthConfigError(f"BVH file {f} does not exist")
            # parse, map and check plausibility now, so a bad file fails before any rendering (BvhError names it)
            bvh_body(load_bvh(f), 1.75, self.motions.get("aliases") or None, self.motions.get("up_axis", "auto"))

    def _validate_variation(self) -> None:
        def rng_(d, key, lo, hi):
            v = d.get(key)
            if v is not None and not (len(v) == 2 and lo <= v[0] <= v[1] <= hi):
                raise SynthConfigError(f"{key}={v} must be [lo, hi] within [{lo}, {hi}]")
        fr = self.framing
        unknown = set(fr) - {"screen_height", "max_distance", "altitude_gain", "max_altitude", "min_screen_height",
                             "aim_drift_deg"}
        if unknown:
            raise SynthConfigError(f"unknown dataset.framing keys {sorted(unknown)}")
        if fr and "screen_height" not in fr:
            raise SynthConfigError("dataset.framing needs screen_height: [lo, hi] (subject height / frame height)")
        rng_(fr, "screen_height", 0.005, 1.0)
        rng_(fr, "altitude_gain", 0.1, 20.0)
        pp = self.people
        if set(pp) - {"count", "companions", "distance"}:
            raise SynthConfigError(f"unknown dataset.people keys {sorted(set(pp) - {'count', 'companions', 'distance'})}")
        rng_(pp, "count", 0, 50)
        rng_(pp, "distance", 0.5, 500.0)
        ex = self.effects.get("exposure") or {}
        rng_(ex, "gain", 0.05, 20.0)
        comp = self.effects.get("compression") or {}
        for c in comp.get("codecs", []):
            if c not in CODECS:
                raise SynthConfigError(f"unknown codec {c!r} in dataset.effects.compression.codecs; known: {', '.join(CODECS)}")
        if "h264" in comp.get("codecs", []) and (self.width % 2 or self.height % 2):
            raise SynthConfigError(f"H.264 compression needs an even frame size, got {self.width}x{self.height}")
        rng_(comp, "jpeg_quality", 1, 100)
        rng_(comp, "h264_crf", 0, 51)

    def bvh_files(self) -> list[str]:
        return bvh_files(self.motions)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    # ------------------------------------------------------------ planning
    def plan(self, seed: int) -> list[dict[str, Any]]:
        """One entry per clip: clip_id, index, seed, styles. Deterministic in `seed`."""
        rng = np.random.default_rng([seed, 7919])
        n = self.n_clips
        if self.camera == "random":
            style_lists = [[RANDOM_STYLE] for _ in range(n)]
        elif self.camera == "other":  # half hovering, half random cameras, in a seeded order
            style_lists = [[NON_STYLES[i % len(NON_STYLES)]] for i in rng.permutation(n)]
        else:
            n_mix = int(round(self.mixed_fraction * n)) if len(self.styles) > 1 else 0
            if n_mix and self.clip_seconds < MIN_MIXED_SECONDS:
                warnings.warn(f"clips of {self.clip_seconds} s are too short to mix styles "
                              f"(need >= {MIN_MIXED_SECONDS} s): no mixed clips", stacklevel=2)
                n_mix = 0
            w = np.asarray(self.style_weights if self.style_weights is not None else [1.0] * len(self.styles), float)
            counts = np.floor(w / w.sum() * (n - n_mix)).astype(int)
            order = np.argsort(-(w / w.sum() * (n - n_mix) - counts), kind="stable")
            counts[order[: (n - n_mix) - counts.sum()]] += 1
            style_lists = [[s] for s, c in zip(self.styles, counts) for _ in range(c)]
            for _ in range(n_mix):
                # at least ~2 s per style: short clips mix fewer styles
                k_max = max(2, min(self.max_mixed_styles, len(self.styles), int(self.clip_seconds // 2.0)))
                k = int(rng.integers(2, k_max + 1))
                seq = [str(rng.choice(self.styles))]
                while len(seq) < k:
                    seq.append(str(rng.choice([s for s in self.styles if s != seq[-1]])))
                style_lists.append(seq)
            perm = rng.permutation(len(style_lists))
            style_lists = [style_lists[i] for i in perm]
        plan = []
        for i, st in enumerate(style_lists):
            clip_seed = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
            plan.append({"clip_id": f"clip_{i:04d}", "index": i, "seed": clip_seed, "styles": st})
        return plan

    def generate(self, out_dir: str | Path, seed: int = 0, workers: int | None = None,
                 progress: bool = True) -> Path:
        """Write the dataset to `out_dir` (see `generate_dataset`)."""
        return generate_dataset(self, out_dir, seed, workers, progress)


# ---------------------------------------------------------------- one clip
def save_npz_deterministic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez with fixed zip timestamps, so equal arrays give equal bytes."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for k in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(arrays[k]), allow_pickle=False)
            info = zipfile.ZipInfo(k + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            zf.writestr(info, buf.getvalue())


def _subject_motion(spec: SyntheticDataset, rng, times, height, styles, material=None):
    procedural = list(spec.motions.get("procedural", PROCEDURAL_MOTIONS))
    files = spec.bvh_files()
    speeds = spec.motions.get("speeds") or None
    if material == "water":  # a person on water is towed (no walking BVH)
        return procedural_motion(rng, times, height, str(rng.choice(spec.motions.get("on_water") or ["ride"])),
                                 speeds=speeds)
    if styles == [HOVER_STYLE] and rng.uniform() < 0.5:  # people at play in front of a hovering drone
        return procedural_motion(rng, times, height, str(rng.choice(["walk", "run"])), path=WANDER, speeds=speeds)
    need_moving = any(s in MOVING_STYLES for s in styles)
    bvh_fraction = float(spec.motions.get("bvh_fraction", 0.4))
    if files and rng.uniform() < bvh_fraction:
        f = str(rng.choice(files))
        return bvh_motion(rng, times, height, f, aliases=spec.motions.get("aliases") or None,
                          up_axis=spec.motions.get("up_axis", "auto"))
    pool = [k for k in procedural if k in MOVING_MOTIONS] if need_moving else procedural
    kind = str(rng.choice(pool or procedural))
    return procedural_motion(rng, times, height, kind, speeds=speeds)


# ---------------------------------------------------------------- per-clip variation (issue #16)
# Drawn from the clip's second random stream (`variation_rng`), so a config without these options
# renders the same bytes as before they existed.
def variation_rng(clip: dict[str, Any]) -> np.random.Generator:
    return np.random.default_rng([clip["seed"], 1])


def _log_uniform(rng, lo_hi) -> float:
    lo, hi = (float(v) for v in lo_hi)
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def clip_hfov(spec: SyntheticDataset, aux) -> float:
    """Horizontal field of view of a clip: `hfov_deg`, or uniform in it when a [lo, hi] pair."""
    if isinstance(spec.hfov_deg, (list, tuple)):
        return float(aux.uniform(*spec.hfov_deg))
    return float(spec.hfov_deg)


def clip_material(spec: SyntheticDataset, aux) -> str | None:
    """The ground of a clip from `world.materials` (a list, or {material: weight}); None: the world
    draws one of GROUND_MATERIALS itself."""
    mats = spec.world.get("materials")
    if not mats:
        return None
    names = list(mats)
    w = np.array([float(mats[m]) for m in names] if isinstance(mats, dict) else [1.0] * len(names))
    return str(names[int(aux.choice(len(names), p=w / w.sum()))])


def clip_framing(spec: SyntheticDataset, aux, K: np.ndarray, height: float,
                 styles: list[str]) -> tuple[Framing, float | None]:
    """The clip's `styles.Framing` and its target subject screen height (None without `framing`).

    `framing.screen_height` [lo, hi] (log-uniform): subject height / frame height at the style's
    median distance (`styles.NOMINAL_DISTANCE`, the farthest of a mix), which is scaled to
    f * height / (target * H), at most `max_distance`, never closer than the style's own;
    `altitude_gain` [lo, hi] (log-uniform) raises the camera further (steeper views), capped at
    `max_altitude`."""
    fr = spec.framing
    if not fr:
        return NO_FRAMING, None
    target = _log_uniform(aux, fr["screen_height"])
    dist = min(K[1, 1] * height / (target * spec.height), float(fr.get("max_distance", 60.0)))
    scale = max(1.0, dist / max(NOMINAL_DISTANCE[s] for s in styles))
    gain = _log_uniform(aux, fr.get("altitude_gain", [1.0, 1.0]))
    return Framing(float(scale), float(scale * gain), float(fr.get("max_altitude", float("inf")))), target


def screen_heights(keypoints3d: np.ndarray, traj, K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Keypoint-box height / frame height in the frames whose skeleton centre is in view (a
    lower bound of the silhouette's: feet and head top are keypoints, shoes and hair stick out)."""
    W, H = size
    out = []
    for i in range(len(keypoints3d)):
        uv, z = project(keypoints3d[i], K, traj.R_c2w[i], traj.positions[i])
        c, zc = project(keypoints3d[i].mean(0, keepdims=True), K, traj.R_c2w[i], traj.positions[i])
        if zc[0] > 0.05 and 0 <= c[0, 0] < W and 0 <= c[0, 1] < H and (z > 0.05).all():
            out.append(float(np.ptp(uv[:, 1])) / H)
    return np.array(out)


def aim_drift(aux, style: np.ndarray, deg: float, fps: float, seconds: float = 1.0) -> np.ndarray:
    """(T, 3) camera-frame rotation vectors: pitch and yaw off the scripted aim, a smooth random walk of
    std `deg` over about `seconds`; a tenth of it in fly-through frames (the style holds its orientation:
    its test allows a 10° yaw range)."""
    w = smooth(aux.normal(0, 1, (len(style), 3)), seconds * fps)
    w *= np.deg2rad(deg) / max(float(w[:, :2].std()), 1e-9)
    w[:, 2] = 0.0
    return w * np.where(style == STYLE_IDS["fly-through"], 0.1, 1.0)[:, None]


def _companion_kind(speed: float) -> str:
    return "walk" if speed < 2.2 else "run"


def other_people(spec: SyntheticDataset, aux, motion, traj, times) -> list:
    """Other people of a clip, [(body (T, 16, 3), look)]: `people.count` [lo, hi] of them; a share
    `companions` walks beside the subject (a group), 0.8-2.5 m to its side; the others stand, turn,
    wave, walk or run on their own paths, starting `distance` [lo, hi] m from it. None comes closer
    than 2 m to the camera or (bystanders) to the subject."""
    pp = spec.people
    if not pp:
        return []
    n = int(aux.integers(int(pp["count"][0]), int(pp["count"][1]) + 1))
    ref = subject_ref(motion)
    centre = motion.centre()
    speed = float(np.median(ref.speed))
    out = []
    for _ in range(n):
        h = float(aux.uniform(*spec.subject_height))
        look = random_look(aux, h)
        for _try in range(4):
            if aux.uniform() < float(pp.get("companions", 0.0)) and motion.kind.split("/")[0] != "ride":
                side = aux.choice([-1, 1]) * aux.uniform(0.8, 2.5)
                along = aux.uniform(-1.5, 1.5)
                kind = _companion_kind(speed) if speed > 0.3 else str(aux.choice(["stand_turn", "gesture"]))
                c, s = np.cos(ref.heading), np.sin(ref.heading)
                pos = ref.smooth[:, :2] + np.stack([along * c - side * s, along * s + side * c], 1)
                body = procedural_on_path(aux, times, h, kind, speed, pos, ref.heading).body
                near_subject = 0.7
            else:
                kind = str(aux.choice(["stand_turn", "gesture", "walk", "walk", "run"]))
                m = procedural_motion(aux, times, h, kind)
                a = aux.uniform(-np.pi, np.pi)
                off = centre[0, :2] + aux.uniform(*pp.get("distance", [3.0, 15.0])) * np.array([np.cos(a), np.sin(a)])
                body = m.body.copy()
                body[..., :2] += off - body[0, 2, :2]
                near_subject = 2.0
            bc = body[:, :13].mean(1)
            if (np.linalg.norm(bc - traj.positions, axis=1).min() > 2.0
                    and np.linalg.norm((bc - centre)[:, :2], axis=1).min() > near_subject):
                out.append((body, look))
                break
    return out


def clip_effects(spec: SyntheticDataset, aux, T: int) -> dict[str, Any]:
    """Per-clip exposure gains (T,) and compression {"codec", "quality" | "crf"}."""
    ex = spec.effects.get("exposure") or {}
    gains = (exposure_gains(aux, T, spec.fps, ex.get("gain", [1.0, 1.0]), float(ex.get("drift", 0.0)))
             if ex else np.ones(T))
    comp = spec.effects.get("compression") or {}
    codec = str(aux.choice(comp["codecs"])) if comp.get("codecs") else "none"
    c = {"codec": codec}
    if codec == "jpeg":
        c["quality"] = int(aux.integers(comp["jpeg_quality"][0], comp["jpeg_quality"][1] + 1))
    elif codec == "h264":
        c["crf"] = int(aux.integers(comp["h264_crf"][0], comp["h264_crf"][1] + 1))
    return {"gains": gains, "compression": c}


@dataclass
class ClipScene:
    """Everything a clip is made of, before rendering: also the entry point of a flight simulator
    (take `world`, `motion` and `look`, and call `render.render_frame` with any camera pose)."""

    clip: dict
    times: np.ndarray          # (T,)
    motion: Any                # motion.SubjectMotion
    look: Any                  # render.SubjectLook
    trajectory: Any            # styles.CameraTrajectory (R_c2w with the shake applied)
    world: Any                 # world.World
    K: np.ndarray
    size: tuple
    rng: np.random.Generator   # continues the clip's random stream (pixel noise)
    others: list = field(default_factory=list)      # other people [(body (T, 16, 3), look)]
    variation: dict = field(default_factory=dict)   # what was drawn per clip (meta.json "variation")
    effects: dict = field(default_factory=dict)     # clip_effects: exposure gains, compression


def build_scene(spec: SyntheticDataset, clip: dict[str, Any], with_world: bool = True) -> ClipScene:
    """Subject motion, camera trajectory (within the limits) and world of one planned clip."""
    rng = np.random.default_rng(clip["seed"])
    aux = variation_rng(clip)
    T = max(2, int(round(spec.clip_seconds * spec.fps)))
    times = np.arange(T) / spec.fps
    height = float(rng.uniform(*spec.subject_height))
    look = random_look(rng, height)
    limits = Limits(**spec.limits)
    hfov = clip_hfov(spec, aux)
    K = intrinsics(spec.width, spec.height, hfov)
    material = clip_material(spec, aux)
    framing, target = clip_framing(spec, aux, K, height, clip["styles"])
    min_screen = float(spec.framing.get("min_screen_height", 0.0))
    err = None
    for _ in range(8):  # a subject motion that admits no trajectory is redrawn
        motion = _subject_motion(spec, rng, times, height, clip["styles"], material)
        ref = subject_ref(motion)
        try:
            traj = make_trajectory(rng, ref, clip["styles"], limits, spec.transition_seconds, tries=6,
                                   framing=framing, no_style=spec.camera == "other")
            # 9 frames in 10 show the subject at least min_screen of the frame height (at the closest framing
            # too: a subject seen steeply from above at 1 m, or crouching to jump, can fall below it)
            if min_screen or spec.camera == "other":
                heights = screen_heights(motion.keypoints3d, traj, K, (spec.width, spec.height))  # frames in view
                if min_screen and np.quantile(np.append(heights, 0.0), 0.1) < min_screen:
                    raise TrajectoryError(f"subject below {min_screen:.0%} of the frame height")
                if spec.camera == "other" and len(heights) < 0.8 * T:
                    raise TrajectoryError("subject out of view in more than 1 frame in 5")  # a hover's lagging pan
            break
        except TrajectoryError as e:
            err = e
            if framing.distance > 1.0:  # come closer: the far framing may be what fails
                s = max(1.0, 0.8 * framing.distance)
                framing = Framing(s, framing.altitude * s / framing.distance, framing.max_altitude)
    else:
        raise TrajectoryError(f"clip {clip['clip_id']}: {err}")
    shake = float(spec.effects.get("shake_deg", 0.0))
    if shake > 0:  # smooth hand-held jitter, part of the GT pose
        w = smooth(rng.normal(0, 1, (T, 3)), 0.15 * spec.fps)
        w *= np.deg2rad(shake) / max(w.std(), 1e-9)
        traj.R_c2w = traj.R_c2w @ rotation_exp(w)
    drift = float(spec.framing.get("aim_drift_deg", 0.0))
    if drift > 0:  # a pilot's framing wanders: the subject drifts about the frame (part of the GT pose)
        traj.R_c2w = traj.R_c2w @ rotation_exp(aim_drift(aux, traj.style, drift, spec.fps))
    others = other_people(spec, aux, motion, traj, times) if material != "water" else []
    world = None
    if with_world:
        wcfg = dict(spec.world)
        wcfg.pop("materials", None)
        extent = np.ptp(motion.root[:, :2], axis=0).max()
        area = max(float(wcfg.pop("area", 40.0)), extent + 25.0)
        keep_out = [(motion.root[:, :2], 1.0), (traj.positions[:, :2], 1.8)] + [(b[:, 2, :2], 1.0) for b, _ in others]
        world = make_world(rng, keep_out=keep_out, area=area, centre=motion.root[:, :2].mean(0), material=material,
                           near=traj.positions[:, :2], **wcfg)
        far = max(framing.distance, framing.altitude)
        if far > 1.0:  # the haze starts further out when the whole scene is farther
            world.fog_start *= far
            world.fog_distance *= far
    fx = clip_effects(spec, aux, T)
    variation = {"hfov_deg": hfov, "framing": {"distance": framing.distance, "altitude": framing.altitude},
                 "screen_height_target": target, "n_people": len(others), "compression": fx["compression"],
                 "exposure_gain": [float(fx["gains"].min()), float(fx["gains"].max())]}
    return ClipScene(clip, times, motion, look, traj, world, K, (spec.width, spec.height), rng, others, variation, fx)


def render_clip(spec: SyntheticDataset, clip: dict[str, Any]) -> dict[str, Any]:
    """Render one planned clip in memory: frames (T, H, W, 3) uint8 BGR, gt arrays, meta dict."""
    sc = build_scene(spec, clip)
    motion, traj, world, K, size, rng = sc.motion, sc.trajectory, sc.world, sc.K, sc.size, sc.rng
    R, t, times, T = traj.R_c2w, traj.positions, sc.times, len(sc.times)
    frames = np.zeros((T, spec.height, spec.width, 3), np.uint8)
    kp2d, vis, inf, bbox = np.zeros((T, 13, 2)), np.zeros((T, 13), bool), np.zeros((T, 13), bool), np.zeros((T, 4))
    noise = float(spec.effects.get("noise_sigma", 0.0))
    blur = float(spec.effects.get("motion_blur", 0.0))
    k1 = float(spec.lens.get("k1", 0.0))
    prev = None
    gains, comp = sc.effects["gains"], sc.effects["compression"]
    looks = [sc.look] + [lk for _, lk in sc.others]
    for i in range(T):
        body = np.stack([motion.body[i]] + [b[i] for b, _ in sc.others]) if sc.others else motion.body[i]
        img, gt = render_frame_lens(world, body, K, R[i], t[i], looks if sc.others else sc.look, size, k1)
        img = postprocess(apply_gain(img, gains[i]), rng, noise, prev, blur)
        prev = img
        frames[i] = jpeg_roundtrip(img, comp["quality"]) if comp["codec"] == "jpeg" else img
        kp2d[i], vis[i], inf[i], bbox[i] = gt.keypoints2d, gt.visible, gt.in_frame, gt.bbox_xywh
    if comp["codec"] == "h264":
        frames = h264_roundtrip(frames, comp["crf"], spec.fps)
    kp3d = motion.keypoints3d
    gt_arrays = {
        "K": K, "image_size": np.array([spec.width, spec.height], np.int64), "fps": np.float64(spec.fps),
        "timestamps": times.astype(np.float64), "R_c2w": R.astype(np.float64), "t_c2w": t.astype(np.float64),
        "keypoints3d": kp3d.astype(np.float64), "root3d": motion.root.astype(np.float64), "keypoints2d": kp2d,
        "visible": vis, "in_frame": inf, "bbox_xywh": bbox,
        "orientation": upper_body_orientation(kp3d, R).astype(np.float64),
        "style": traj.style.astype(np.int64), "subject_height": np.float64(motion.height),
        "lens_k1": np.float64(k1),
    }
    meta = {
        "clip_id": clip["clip_id"], "seed": clip["seed"], "index": clip["index"], "version": VERSION,
        "styles": traj.styles, "segments": traj.segments, "fps": spec.fps, "size": [spec.width, spec.height],
        "n_frames": T, "motion": motion.kind, "ground": world.material, "n_objects": len(world.objects),
        "variation": sc.variation, "config": spec.to_dict(),
    }
    return {"frames": frames, "gt": gt_arrays, "meta": meta}


def write_video(path: Path, frames: np.ndarray, fps: float) -> None:
    H, W = frames.shape[1:3]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (W, H))
    if not vw.isOpened():
        raise SynthError(f"{path}: OpenCV cannot open an mp4v video writer")
    for f in frames:
        vw.write(f)
    vw.release()


def read_video(path: str | Path) -> np.ndarray:
    """All frames (T, H, W, 3) uint8 BGR of a clip's video."""
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    if not out:
        raise SynthError(f"{path}: no frames could be decoded")
    return np.stack(out)


def clip_complete(clip_dir: Path, seed: int | None = None) -> bool:
    """A finished clip folder (all files present and, if given, made with `seed`)."""
    if not all((clip_dir / f).is_file() for f in GT_FILES):
        return False
    if seed is None:
        return True
    try:
        return json.loads((clip_dir / "meta.json").read_text()).get("seed") == seed
    except (OSError, ValueError):
        return False


def generate_clip(spec: SyntheticDataset, clip: dict[str, Any], out_dir: str | Path) -> Path:
    """Render one clip and write `<out_dir>/clips/<clip_id>/` atomically (temp folder + rename)."""
    cv2.setNumThreads(1)
    clips = Path(out_dir) / "clips"
    clips.mkdir(parents=True, exist_ok=True)
    final = clips / clip["clip_id"]
    if clip_complete(final, clip["seed"]):
        return final
    for stale in clips.glob(f".tmp-{clip['clip_id']}-*"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = clips / f".tmp-{clip['clip_id']}-{os.getpid()}"
    tmp.mkdir()
    try:
        out = render_clip(spec, clip)
        save_npz_deterministic(tmp / "gt.npz", out["gt"])
        write_video(tmp / "video.mp4", out["frames"], spec.fps)
        (tmp / "meta.json").write_text(json.dumps(out["meta"], indent=1, default=json_default))
        if final.exists():
            shutil.rmtree(final)
        os.rename(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def _worker(spec_dict, clip, out_dir):
    spec = SyntheticDataset(**spec_dict)
    generate_clip(spec, clip, out_dir)
    return clip["clip_id"]


def subject_motions(spec: SyntheticDataset, kinds: list[str | None]) -> dict[str, Any]:
    """Where the clips' subject motions came from: the BVH files found (`motions.bvh_dir`, by default
    `../shared/data/mocap` beside the repository) and how many clips drew one. The same seed gives other
    clips with and without those files (the draw of a BVH motion comes first), so a dataset's numbers
    compare only with another's of the same source."""
    listed = spec.motions.get("bvh_files")
    folder = None if listed else str(Path(spec.motions.get("bvh_dir") or default_bvh_dir()).resolve())
    n_bvh = sum(str(k).startswith("bvh:") for k in kinds)
    return {"bvh_dir": folder, "bvh_files": [Path(f).name for f in spec.bvh_files()],
            "bvh_clips": n_bvh, "procedural_clips": len(kinds) - n_bvh}


def generate_dataset(spec: SyntheticDataset, out_dir: str | Path, seed: int = 0, workers: int | None = None,
                     progress: bool = True) -> Path:
    """Generate all planned clips (skipping finished ones) with `workers` processes and a tqdm bar,
    then write `manifest.json`. A clip whose camera path cannot be drawn (`TrajectoryError`, e.g. no try
    keeps the subject at the preset's smallest screen height) is reported, left out and listed under
    `failed`; every clip failing is an error. Returns the dataset folder."""
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not spec.bvh_files() and float(spec.motions.get("bvh_fraction", 0.4)) > 0:
        warnings.warn(f"no BVH files found (looked in {spec.motions.get('bvh_dir') or default_bvh_dir()}); "
                      "using procedural motions only", stacklevel=2)
    plan = spec.plan(seed)
    todo = [c for c in plan if not clip_complete(out / "clips" / c["clip_id"], c["seed"])]
    workers = spec.workers if workers is None else workers
    bar = tqdm(total=len(plan), initial=len(plan) - len(todo), desc="synthetic clips", disable=not progress)
    failed: dict[str, str] = {}
    if workers <= 1 or len(todo) <= 1:
        for c in todo:
            try:
                generate_clip(spec, c, out)
            except TrajectoryError as e:
                failed[c["clip_id"]] = str(e)
            bar.update(1)
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            futs = {ex.submit(_worker, spec.to_dict(), c, str(out)): c["clip_id"] for c in todo}
            for f in as_completed(futs):
                try:
                    f.result()
                except TrajectoryError as e:
                    failed[futs[f]] = str(e)
                bar.update(1)
    bar.close()
    if failed and len(failed) == len(plan):
        raise TrajectoryError(f"no clip of {out} could be drawn (first: {next(iter(failed.values()))})")
    for clip_id, why in sorted(failed.items()):
        warnings.warn(f"clip {clip_id} left out of {out}: {why}", stacklevel=2)
    manifest = {"clips": [], "config": {**spec.to_dict(), "seed": seed}, "version": VERSION,
                "failed": [{"clip_id": k, "error": v} for k, v in sorted(failed.items())]}
    for c in [c for c in plan if c["clip_id"] not in failed]:
        meta = json.loads((out / "clips" / c["clip_id"] / "meta.json").read_text())
        manifest["clips"].append({"clip_id": c["clip_id"], "styles": meta["styles"], "n_frames": meta["n_frames"],
                                  "fps": meta["fps"], "seed": c["seed"], "motion": meta.get("motion")})
    manifest["subject_motions"] = subject_motions(spec, [c["motion"] for c in manifest["clips"]])
    tmp = out / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, out / "manifest.json")
    return out

