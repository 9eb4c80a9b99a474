"""Flight scenes (issue #7): a world, a subject moving on its own and the style's scripted camera in it.

A scene is made the way the synthetic dataset makes a clip, from the same config
(configs/dataset/synthetic.yaml, read by `scene_spec`): subject height range, the scripted camera's
drone limits (speed, acceleration, safety distance, minimum height), the style transition time, the
field of view, the world's objects and the share of subjects animated from BVH files (`motions`, so a
clone beside ../shared flies the CMU walkers it trains on). What stays the flight's own: a clip of
`seconds` at the render rate, the choice of procedural motion (a moving subject for follow /
super-dolly, another kind or file than the demo's, optionally slower), no camera shake or pixel effects,
no objects placed near the camera path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from mimicam.datasets.geometry import STYLE_NAMES, intrinsics
from mimicam.datasets.synthetic.errors import TrajectoryError
from mimicam.datasets.synthetic.generate import bvh_files
from mimicam.datasets.synthetic.motion import SubjectMotion, bvh_motion, procedural_motion
from mimicam.datasets.synthetic.render import random_look
from mimicam.datasets.synthetic.styles import CameraTrajectory, Limits, make_trajectory, subject_ref
from mimicam.datasets.synthetic.world import make_world
from mimicam.eval.flight.sim import FlightError

#: the synthetic dataset's config: the one place of the values flight scenes share with its clips
SYNTHETIC_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "dataset" / "synthetic.yaml"
#: styles whose scripted camera needs a moving subject
MOVING = ("follow", "super-dolly")


@dataclass(frozen=True)
class SceneSpec:
    """What a flight scene takes from the synthetic dataset config."""

    subject_height: tuple[float, float]  # m, uniform
    limits: Limits  # the scripted camera's drone limits; limits.safety_distance is the flight's safety sphere
    transition_seconds: float  # shortest style transition of a mixed demo
    hfov_deg: float
    world: dict = field(default_factory=dict)  # make_world keywords (n_objects, texture_size, texel), area, materials
    motions: dict = field(default_factory=dict)  # bvh_fraction, aliases, up_axis and the BVH files found (bvh_files)


def scene_spec(overrides: dict | None = None) -> SceneSpec:
    """The flight's share of configs/dataset/synthetic.yaml (`overrides`: a dict merged on top of it)."""
    cfg = OmegaConf.load(SYNTHETIC_CONFIG)
    if overrides:
        cfg = OmegaConf.merge(cfg, overrides)
    lo, hi = (float(x) for x in cfg.subject_height)
    motions = dict(OmegaConf.to_container(cfg.motions))
    motions = {"bvh_fraction": float(motions.get("bvh_fraction", 0.4)), "aliases": motions.get("aliases") or None,
               "up_axis": motions.get("up_axis", "auto"), "bvh_files": bvh_files(motions)}
    return SceneSpec((lo, hi), Limits(**OmegaConf.to_container(cfg.limits)), float(cfg.transition_seconds),
                     float(cfg.hfov_deg), dict(OmegaConf.to_container(cfg.world)), motions)


@dataclass
class Scene:
    """A world, a subject moving on its own, and the style's scripted camera in it."""

    name: str
    styles: list[str]
    seed: int
    world: Any
    motion: SubjectMotion
    look: Any
    K: np.ndarray
    size: tuple[int, int]
    fps: float
    expert: CameraTrajectory
    spec: SceneSpec

    @property
    def n_frames(self) -> int:
        return len(self.motion.times)


def make_scene(styles: Sequence[str], seed: int, seconds: float, width: int, height: int, fps: float = 12.0,
               hfov_deg: float | None = None, avoid_motion: str | None = None, speed_max: float | None = None,
               name: str = "", spec: SceneSpec | None = None) -> Scene:
    """A random scene for `styles` (a moving subject for follow / super-dolly); `avoid_motion` (a
    procedural kind or a `bvh:<file>`) is not used, so the flight's subject moves differently from the
    demo's; `speed_max` (m/s) caps the subject's speed (the onboard planner flies at most 1.5 m/s; a BVH
    motion faster than it is not drawn). `spec` (default: `scene_spec()`) and `hfov_deg` (default: the
    spec's) as the synthetic dataset. The BVH draw has its own random stream, so without BVH files a
    seed gives the scene it gave before flight scenes drew them."""
    spec = spec or scene_spec()
    for s in styles:
        if s not in STYLE_NAMES:
            raise FlightError(f"unknown style {s!r}; known: {', '.join(STYLE_NAMES)}")
    rng = np.random.default_rng([int(seed), 7])
    T = max(round(seconds * fps) + 1, 8)
    times = np.arange(T) / fps
    height_m = float(rng.uniform(*spec.subject_height))
    look = random_look(rng, height_m)
    pool = ["walk", "run"] if any(s in MOVING for s in styles) else ["walk", "stand_turn", "gesture", "jump"]
    pool = [k for k in pool if k != avoid_motion] or pool
    brng = np.random.default_rng([int(seed), 11])
    err = None
    for _ in range(16):  # a motion that admits no trajectory is redrawn (BVH or not too, as the dataset's)
        motion = _bvh_subject(brng, spec.motions, avoid_motion, times, height_m, speed_max)
        if motion is None:
            kind = str(rng.choice(pool))
            speed = None if speed_max is None or kind not in ("walk", "run") else float(rng.uniform(0.5, 1.0) * speed_max)
            motion = procedural_motion(rng, times, height_m, kind, speed=speed)
        try:
            traj = make_trajectory(rng, subject_ref(motion), list(styles), spec.limits, spec.transition_seconds,
                                   tries=6)
            break
        except TrajectoryError as e:
            err = e
    else:
        raise FlightError(f"scene {name or styles} seed {seed}: no camera trajectory ({err})")
    world = _world(rng, spec, motion, traj)
    K = intrinsics(width, height, spec.hfov_deg if hfov_deg is None else hfov_deg)
    return Scene(name or "+".join(styles), list(styles), int(seed), world, motion, look, K, (int(width), int(height)),
                 float(fps), traj, spec)


def demo_and_flight(styles: Sequence[str], seed: int, seconds: float, mixed_seconds: float, width: int, height: int,
                    fps: float, spec: SceneSpec | None = None, speed_max: float | None = None, name: str = "",
                    demo_name: str = "") -> tuple[Scene, Scene]:
    """A demo's scene (seed `seed`) and the new scene it is imitated in (`seed` + 1), whose subject moves
    otherwise than the demo's (`make_scene` avoid_motion) at most `speed_max`; a mixed demo lasts at least
    `mixed_seconds` (two styles need >= 2 s each). The flight task's and the rollouts' pairs."""
    secs = seconds if len(styles) == 1 else max(seconds, mixed_seconds)
    demo = make_scene(list(styles), seed, secs, width, height, fps, name=demo_name, spec=spec)
    scene = make_scene(list(styles), seed + 1, secs, width, height, fps, avoid_motion=demo.motion.kind.split("/")[0],
                       speed_max=speed_max, name=name, spec=spec)
    return demo, scene


def _bvh_subject(brng: np.random.Generator, motions: dict, avoid_motion: str | None, times: np.ndarray,
                 height: float, speed_max: float | None) -> SubjectMotion | None:
    """With probability `bvh_fraction` (as the synthetic dataset's clips), one of `motions["bvh_files"]`
    other than `avoid_motion`'s on a new root path; None: a procedural subject (also when the BVH's walk
    is faster than `speed_max`)."""
    files = [f for f in motions.get("bvh_files") or [] if f"bvh:{Path(f).stem}" != avoid_motion]
    if not files or brng.uniform() >= float(motions.get("bvh_fraction", 0.0)):
        return None
    m = bvh_motion(brng, times, height, str(brng.choice(files)), aliases=motions.get("aliases"),
                   up_axis=motions.get("up_axis", "auto"))
    speed = float(np.linalg.norm(np.diff(m.root[:, :2], axis=0), axis=1).mean() / np.diff(times).mean())
    return None if speed_max is not None and speed > speed_max else m


def _world(rng: np.random.Generator, spec: SceneSpec, motion: SubjectMotion, traj: CameraTrajectory):
    """The dataset's world (datasets/synthetic/generate.py `build_scene`), without objects near the camera path."""
    wcfg = dict(spec.world)
    materials = wcfg.pop("materials", None)
    material = str(rng.choice(materials)) if materials else None
    extent = float(np.ptp(motion.root[:, :2], axis=0).max())
    area = max(float(wcfg.pop("area", 40.0)), extent + 25.0)
    return make_world(rng, keep_out=[(motion.root[:, :2], 1.0), (traj.positions[:, :2], 1.8)], area=area,
                      centre=motion.root[:, :2].mean(0), material=material, **wcfg)


def demo_segments_gt(scene: Scene, stride: int) -> list[tuple[int, int]]:
    """GT style segments of a demo in sampled frames [(start, end)]."""
    n = (scene.n_frames + stride - 1) // stride
    segs = []
    for s in scene.expert.segments:
        a, b = (s["start"] + stride - 1) // stride, min((s["end"] + stride - 1) // stride, n)
        if b > a:
            segs.append((a, b))
    return segs or [(0, n)]


def aligned_demo_path(demo: Scene, scene: Scene) -> np.ndarray:
    """Demo camera path moved onto the new subject: same offset from the subject's start, rotated by
    the difference of the subjects' initial headings. (M, 3)"""
    rd, rs = subject_ref(demo.motion), subject_ref(scene.motion)
    a = rs.heading[0] - rd.heading[0]
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    return (demo.expert.positions - rd.smooth[0]) @ Rz.T + rs.smooth[0]
