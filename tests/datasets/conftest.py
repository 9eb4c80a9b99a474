"""Fixtures of the dataset-builder tests: tiny clips made by the real synthetic renderer
(`mimicam.datasets.synthetic`, one subject skeleton and one renderer for the whole project), rendered
once per session, plus the two inputs the renderer cannot make: a textured canvas (flow of a known
image translation, a scene without a person) and an mp4 writer for arbitrary frames.

Session datasets are shared between tests: treat them as read-only (copy before writing into them).
Clips use procedural motions only (an empty BVH folder), so they are the same on every machine with
or without the shared mocap files.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from omegaconf import OmegaConf

from mimicam.datasets.geometry import STYLE_IDS, intrinsics, upper_body_orientation
from mimicam.datasets.maps import MapsStage
from mimicam.datasets.perception import PerceptionStage
from mimicam.datasets.pipeline import ClipRef
from mimicam.datasets.sources import IngestStage, discover_clips
from mimicam.datasets.synthetic.generate import SyntheticDataset, save_npz_deterministic
from mimicam.datasets.synthetic.generate import write_video as write_bgr_video
from mimicam.datasets.synthetic.motion import procedural_local, procedural_motion
from mimicam.datasets.synthetic.render import postprocess, random_look, render_frame
from mimicam.datasets.synthetic.world import make_world

CONFIG = OmegaConf.load(Path(__file__).resolve().parents[2] / "configs" / "dataset" / "synthetic.yaml")
SIZE = (320, 240)   # render size of the tiny clips (W, H)
RENDER_FPS = 12.0   # render rate; the build samples 4 fps
BUILD_STYLES = ("follow", "fly-by", "super-dolly")  # clips of the stage-cache fixture, in order


# --------------------------------------------------------------------------------- the real renderer

def _render(out_dir: Path, styles: list[str], seconds: float, size=SIZE, n_objects: int = 14,
            texture_size: int = 1024, seed: int = 0) -> list[ClipRef]:
    """Render one clip per entry of `styles` (repeats allowed) into the synthetic dataset `out_dir`
    with `SyntheticDataset` (field of view, limits and effects of configs/dataset/synthetic.yaml);
    returns their ClipRefs (discover_clips) in the order of `styles`."""
    bvh_dir = out_dir.parent / f".{out_dir.name}-no-bvh"
    bvh_dir.mkdir(parents=True, exist_ok=True)
    spec = SyntheticDataset(n_clips=len(styles), clip_seconds=seconds, fps=RENDER_FPS, width=size[0],
                            height=size[1], hfov_deg=float(CONFIG.hfov_deg), styles=list(styles),
                            mixed_fraction=0.0, motions={"bvh_dir": str(bvh_dir), "bvh_fraction": 0.0},
                            world={"texture_size": texture_size, "n_objects": n_objects},
                            limits=OmegaConf.to_container(CONFIG.limits),
                            effects=OmegaConf.to_container(CONFIG.effects))
    spec.generate(out_dir, seed=seed, progress=False)
    pool = discover_clips(out_dir)
    ordered = []
    for s in styles:  # the plan shuffles the clips: pick them back in the asked order
        i = next(k for k, r in enumerate(pool) if r.meta["styles"] == [s])
        ordered.append(pool.pop(i))
    return ordered


def _run_stages(clips: list[ClipRef], build_root: Path, size=SIZE, maps: bool = True,
                max_source_frames: int | None = None) -> None:
    """The real stages 1-3 (ingest at 4 fps, gt perception, maps) of `clips` into `build_root`."""
    for c in clips:
        IngestStage(fps=4, width=size[0], height=size[1], min_frames=6,
                    max_source_frames=max_source_frames).run(c, build_root)
        PerceptionStage(backend="gt", min_detect_ratio=0.0).run(c, build_root)
        if maps:
            MapsStage().run(c, build_root)


@pytest.fixture(scope="session")
def run_stages():
    """`run_stages(clips, build_root, size=(320, 240), maps=True, max_source_frames=None)`: the real
    ingest (4 fps), perception (gt backend) and maps stages of the clips."""
    return _run_stages


@pytest.fixture(scope="session")
def person_clips(tmp_path_factory) -> list[ClipRef]:
    """Two follow clips (4 s at 12 fps, 320x240: 16 frames at 4 fps) in a world without objects:
    nothing occludes the subject, so every keypoint is visible in every frame."""
    return _render(tmp_path_factory.mktemp("person") / "synthetic", ["follow", "follow"], 4.0, n_objects=0)


@pytest.fixture(scope="session")
def orbit_clip(tmp_path_factory) -> ClipRef:
    """One orbiting clip, 4 s at 12 fps, 640x480 (16 frames at 4 fps), for SfM."""
    return _render(tmp_path_factory.mktemp("orbit") / "synthetic", ["orbiting"], 4.0, size=(640, 480))[0]


@dataclass
class StageCaches:
    """A build root holding a rendered synthetic dataset (`synthetic/`) and the stage 1-3 caches of
    its clips, renamed clip0, clip1, ... (styles `BUILD_STYLES`, 8 frames each at 4 fps, 320x240)."""

    root: Path
    styles: tuple[str, ...]
    folders: tuple[str, ...]  # the rendered clips' folders under synthetic/clips, in clip order

    def clips(self, root: Path | None = None) -> list[ClipRef]:
        """ClipRefs of the clips, pointing into `root` (a copy of `self.root`; default: the original)."""
        root = Path(root or self.root)
        out = []
        for i, folder in enumerate(self.folders):
            d = root / "synthetic" / "clips" / folder
            out.append(ClipRef(f"clip{i}", str(d), "synthetic", source=f"synthetic:clip{i}",
                               gt_path=str(d / "gt.npz"), meta=json.loads((d / "meta.json").read_text())))
        return out

    def copy_to(self, root: Path) -> list[ClipRef]:
        """Copy the dataset and caches into `root`; the ClipRefs there."""
        shutil.copytree(self.root, root, dirs_exist_ok=True)
        return self.clips(root)


@pytest.fixture(scope="session")
def stage_caches(tmp_path_factory) -> StageCaches:
    """Stage 1-3 caches of three rendered clips (2 s at 12 fps → 8 frames at 4 fps, 320x240), made once."""
    base = tmp_path_factory.mktemp("caches")
    refs = _render(base / "synthetic", list(BUILD_STYLES), 2.0)
    caches = StageCaches(base, BUILD_STYLES, tuple(Path(r.path).name for r in refs))
    _run_stages(caches.clips(), base)
    return caches


# ------------------------------------------------------------ a known image translation, rendered

@dataclass
class NadirClip:
    """A synthetic clip whose ground moves on screen by exactly `shift_px` per rendered frame."""

    root: Path                    # synthetic dataset folder (manifest.json, clips/nadir)
    clip: ClipRef
    shift_px: tuple[float, float]  # (du, dv) of the ground per rendered frame, pixels of `size`
    size: tuple[int, int]
    fps: float


def _render_nadir(root: Path, n_frames: int = 36, fps: float = RENDER_FPS, size=SIZE,
                  shift_px=(-3.0, -1.5), altitude: float = 10.0, height: float = 1.75, seed: int = 0) -> NadirClip:
    """Render with `render_frame` a camera looking straight down from `altitude` over flat ground
    (a world without objects), flying at constant velocity above a subject walking with it. A pure
    translation parallel to a plane moves the whole plane by the same pixels: f * step / altitude.
    Written in the synthetic clip format (docs/interface.md §2) like `generate_clip`."""
    W, H = size
    K = intrinsics(W, H, float(CONFIG.hfov_deg))
    rng = np.random.default_rng(seed)
    times = np.arange(n_frames) / fps
    # camera axes in the world: x = +x, y = -y, z = down; moving by (dx, dy) shifts the ground on
    # screen by (-f dx, +f dy) / altitude
    R = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    step = np.array([-shift_px[0], shift_px[1]]) * altitude / K[0, 0]  # metres per frame
    track = np.arange(n_frames)[:, None] * step[None]                  # (T, 2) camera ground track
    root2 = track + [1.3, -0.9]  # the subject walks beside it, off the image centre and cell edges
    heading = float(np.arctan2(step[1], step[0]))
    local, _ = procedural_local("walk", times, height, float(np.linalg.norm(step) * fps), rng)  # (T, 16, 3)
    c, s = np.cos(heading), np.sin(heading)
    body = local @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    body[..., :2] += root2[:, None]
    t_c2w = np.concatenate([track, np.full((n_frames, 1), altitude)], 1)
    world = make_world(rng, n_objects=0, texture_size=1024, material="gravel", centre=track.mean(0))
    look = random_look(rng, height)
    frames = np.zeros((n_frames, H, W, 3), np.uint8)
    kp2, vis, inf, box = np.zeros((n_frames, 13, 2)), np.zeros((n_frames, 13), bool), np.zeros((n_frames, 13), bool), \
        np.zeros((n_frames, 4))
    for i in range(n_frames):
        img, g = render_frame(world, body[i], K, R, t_c2w[i], look, size)
        frames[i] = postprocess(img, rng, float(CONFIG.effects.noise_sigma))
        kp2[i], vis[i], inf[i], box[i] = g.keypoints2d, g.visible, g.in_frame, g.bbox_xywh
    Rs = np.repeat(R[None], n_frames, 0)
    kp3 = body[:, :13]
    gt = {"K": K, "image_size": np.array([W, H], np.int64), "fps": np.float64(fps), "timestamps": times,
          "R_c2w": Rs, "t_c2w": t_c2w, "keypoints3d": kp3, "root3d": body[:, 2].copy(), "keypoints2d": kp2,
          "visible": vis, "in_frame": inf, "bbox_xywh": box, "orientation": upper_body_orientation(kp3, Rs),
          "style": np.full(n_frames, STYLE_IDS["follow"], np.int64), "subject_height": np.float64(height),
          "lens_k1": np.float64(0.0)}  # a pinhole camera
    d = root / "clips" / "nadir"
    d.mkdir(parents=True)
    save_npz_deterministic(d / "gt.npz", gt)
    write_bgr_video(d / "video.mp4", frames, fps)
    meta = {"clip_id": "nadir", "seed": seed, "index": 0, "styles": ["follow"], "fps": fps, "size": [W, H],
            "n_frames": n_frames, "segments": [{"style": "follow", "style_id": STYLE_IDS["follow"], "start": 0,
                                                "end": n_frames}]}
    (d / "meta.json").write_text(json.dumps(meta))
    (root / "manifest.json").write_text(json.dumps({"clips": [{"clip_id": "nadir", "styles": ["follow"],
                                                               "n_frames": n_frames, "fps": fps, "seed": seed}]}))
    return NadirClip(root, discover_clips(root)[0], tuple(float(v) for v in shift_px), size, fps)


@pytest.fixture(scope="session")
def nadir_clip(tmp_path_factory) -> NadirClip:
    """36 frames at 12 fps, 320x240; the ground moves (-3, -1.5) px per frame (see `_render_nadir`)."""
    return _render_nadir(tmp_path_factory.mktemp("nadir") / "synthetic")


# ----------------------------------------------------------------------------- the renderer's body

def _skeleton(root_xy, heading, height: float = 1.8) -> np.ndarray:
    """World keypoints (T, 13, 3) of the renderer's standing subject (`procedural_local`, 1 frame) of
    `height` m, feet on the ground at root_xy (T, 2), facing `heading` (T,) rad from world +x."""
    local, _ = procedural_local("stand_turn", np.zeros(1), float(height), 0.0, np.random.default_rng(0))
    kp = local[0, :13]  # body frame: x forward, y left, z up
    root_xy, heading = np.atleast_2d(np.asarray(root_xy, float)), np.atleast_1d(np.asarray(heading, float))
    c, s = np.cos(heading), np.sin(heading)
    R = np.zeros((len(heading), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    out = np.einsum("tij,kj->tki", R, kp)
    out[..., :2] += root_xy[:, None]
    return out


@pytest.fixture(scope="session")
def skeleton():
    """`skeleton(root_xy (T, 2), heading (T,), height=1.8)` → (T, 13, 3): the renderer's subject."""
    return _skeleton


# --------------------------------------------------------------- what the renderer cannot make

def _textured_canvas(height: int, width: int, seed: int = 0) -> np.ndarray:
    """Strongly textured RGB image (height, width, 3) uint8: multi-scale blurred noise + blobs."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.float32)
    for k, amp in ((3, 90.0), (9, 70.0), (25, 50.0)):
        n = rng.normal(0, 1, (height, width, 3)).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), k / 3.0)
        img += amp * n / (n.std() + 1e-6)
    img = img + 128
    for _ in range(width * height // 4000):
        col = tuple(int(v) for v in rng.integers(0, 255, 3))
        cv2.circle(img, (int(rng.integers(0, width)), int(rng.integers(0, height))), int(rng.integers(3, 12)), col, -1)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.fixture(scope="session")
def textured_canvas():
    """`textured_canvas(height, width, seed=0)` → (H, W, 3) uint8 RGB: an image to translate by a
    known number of pixels (flow known answers) or a scene without a person."""
    return _textured_canvas


def _write_video(path: Path, frames_rgb, fps: float) -> Path:
    """Write RGB frames (N, H, W, 3) as an mp4v video with OpenCV."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bgr_video(path, np.stack([cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2BGR) for f in frames_rgb]), fps)
    return path


@pytest.fixture(scope="session")
def write_video():
    """`write_video(path, frames_rgb, fps)`: RGB frames as an mp4v video (parent folders made)."""
    return _write_video



# ------------------------------------------------- a given camera path (rotation-only labels, #14)

@dataclass
class PathClip:
    """A synthetic clip rendered from a given camera path (`_render_camera_path`)."""

    root: Path        # synthetic dataset folder (manifest.json, clips/<clip_id>)
    clip: ClipRef
    fps: float
    size: tuple[int, int]


def _render_camera_path(root: Path, clip_id: str, camera, seconds: float = 4.0, fps: float = 4.0, size=SIZE,
                        walk_speed: float = 1.2, n_objects: int = 14, height: float = 1.75, seed: int = 0,
                        style: str = "follow") -> PathClip:
    """Render with `render_frame` a subject walking a straight line at `walk_speed` m/s, filmed by
    the camera path `camera(times (T,), subject_centre (T, 3)) -> (R_c2w (T, 3, 3), t_c2w (T, 3))`,
    in a world whose objects keep clear of both paths; written in the synthetic clip format
    (docs/interface.md §2) like `_render_nadir`. Rendered at the build's sampling rate (4 fps) so
    that ingest keeps every frame."""
    W, H = size
    K = intrinsics(W, H, float(CONFIG.hfov_deg))
    rng = np.random.default_rng(seed)
    n = int(round(seconds * fps))
    times = np.arange(n) / fps
    motion = procedural_motion(rng, times, height, "walk", path="straight", speed=walk_speed)
    R, t_c2w = camera(times, motion.centre())
    R, t_c2w = np.asarray(R, float), np.asarray(t_c2w, float)
    world = make_world(rng, keep_out=[(motion.root[:, :2], 1.0), (t_c2w[:, :2], 2.0)], n_objects=n_objects,
                       texture_size=1024, centre=0.5 * (motion.root[:, :2].mean(0) + t_c2w[:, :2].mean(0)),
                       area=60.0, material="grass")
    look = random_look(rng, height)
    frames = np.zeros((n, H, W, 3), np.uint8)
    kp2, vis, inf, box = np.zeros((n, 13, 2)), np.zeros((n, 13), bool), np.zeros((n, 13), bool), np.zeros((n, 4))
    for i in range(n):
        img, g = render_frame(world, motion.body[i], K, R[i], t_c2w[i], look, size)
        frames[i] = postprocess(img, rng, float(CONFIG.effects.noise_sigma))
        kp2[i], vis[i], inf[i], box[i] = g.keypoints2d, g.visible, g.in_frame, g.bbox_xywh
    kp3 = motion.keypoints3d
    gt = {"K": K, "image_size": np.array([W, H], np.int64), "fps": np.float64(fps), "timestamps": times,
          "R_c2w": R, "t_c2w": t_c2w, "keypoints3d": kp3, "root3d": motion.root, "keypoints2d": kp2,
          "visible": vis, "in_frame": inf, "bbox_xywh": box, "orientation": upper_body_orientation(kp3, R),
          "style": np.full(n, STYLE_IDS[style], np.int64), "subject_height": np.float64(height)}
    d = root / "clips" / clip_id
    d.mkdir(parents=True)
    save_npz_deterministic(d / "gt.npz", gt)
    write_bgr_video(d / "video.mp4", frames, fps)
    meta = {"clip_id": clip_id, "seed": seed, "index": 0, "styles": [style], "fps": fps, "size": [W, H],
            "n_frames": n, "segments": [{"style": style, "style_id": STYLE_IDS[style], "start": 0, "end": n}]}
    (d / "meta.json").write_text(json.dumps(meta))
    (root / "manifest.json").write_text(json.dumps({"clips": [{"clip_id": clip_id, "styles": [style],
                                                               "n_frames": n, "fps": fps, "seed": seed}]}))
    return PathClip(root, discover_clips(root)[0], fps, size)


def _walk_axes(centre):
    """Unit walking direction (3,) of a subject's centre path (T, 3) and the horizontal normal (3,)."""
    d = centre[-1] - centre[0]
    d = np.array([d[0], d[1], 0.0]) / max(np.hypot(d[0], d[1]), 1e-9)
    return d, np.array([-d[1], d[0], 0.0])


def _pan_camera(times, centre, distance: float = 9.0, altitude: float = 3.0):
    """A camera fixed `distance` m beside the middle of the subject's path that pans after it, with
    a pan and tilt wobble: it only rotates."""
    from mimicam.datasets.geometry import look_at, rotation_exp

    _, side = _walk_axes(centre)
    eye = centre.mean(0) * [1.0, 1.0, 0.0] + distance * side + [0.0, 0.0, altitude]
    wobble = np.stack([0.12 * np.sin(1.6 * times), 0.1 * np.sin(1.1 * times), np.zeros_like(times)], 1)
    R = np.stack([look_at(eye, c) @ rotation_exp(w) for c, w in zip(centre, wobble)])
    return R, np.repeat(eye[None], len(times), 0)


def _far_follow_camera(times, centre, distance: float = 25.0, altitude: float = 7.0, speed: float = 0.35):
    """A camera `distance` m from the subject, drifting along its path at `speed` m/s while it pans
    after it: little translation against the scene depth (low parallax)."""
    from mimicam.datasets.geometry import look_at

    fwd, side = _walk_axes(centre)
    eye = centre[0] * [1.0, 1.0, 0.0] + distance * side + [0.0, 0.0, altitude] + speed * times[:, None] * fwd
    return np.stack([look_at(e, c) for e, c in zip(eye, centre)]), eye


@pytest.fixture(scope="session")
def pan_clip(tmp_path_factory) -> PathClip:
    """16 frames at 4 fps, 320x240: a camera that only rotates (pans after a subject walking past 9 m
    away, with a pan and tilt wobble) from a fixed point 3 m above the ground."""
    return _render_camera_path(tmp_path_factory.mktemp("pan") / "synthetic", "pan", _pan_camera)


@pytest.fixture(scope="session")
def far_follow_clip(tmp_path_factory) -> PathClip:
    """16 frames at 4 fps, 320x240: a low-parallax follow (camera 25 m away, 7 m up, drifting at
    0.1 m/s along the walking subject's path while it pans after it, like a hand-held camera)."""
    return _render_camera_path(tmp_path_factory.mktemp("farfollow") / "synthetic", "farfollow",
                               lambda times, centre: _far_follow_camera(times, centre, speed=0.1))


@pytest.fixture
def fail_writing(monkeypatch):
    """`fail_writing(clip_id, exc)`: the LeRobot write of that clip raises `exc` (its frames cannot be read)."""
    import mimicam.datasets.write as wmod

    real = wmod.clip_frames

    def arm(clip_id: str, exc: BaseException) -> None:
        def clip_frames(build_root, clip, default_styles=None):
            if clip.clip_id == clip_id:
                raise exc
            return real(build_root, clip, default_styles)

        monkeypatch.setattr(wmod, "clip_frames", clip_frames)

    return arm
