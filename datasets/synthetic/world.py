"""The scene: a procedural textured ground (several materials), textured convex objects (trees,
rocks, boxes/buildings, poles), sky colours and lighting. Everything is drawn from one seed.

Objects are convex polyhedra (vertices + planar faces) so that the renderer can texture each face
through a homography and test rays against them for keypoint occlusion.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

GROUND_MATERIALS = ("grass", "gravel", "tiles", "sand", "asphalt")   # what a world draws from by default
#: grounds a config may add (`world.materials`): open water (few stable features, only boats and buoys on
#: it) and a plain mown lawn (little texture: soft stripes, sparse clover)
EXTRA_MATERIALS = ("water", "lawn")
ALL_MATERIALS = GROUND_MATERIALS + EXTRA_MATERIALS
SPOTS_PER_M2 = 12.0          # multi-scale spots on every ground material (features for SfM) ...
SPARSE_SPOTS = {"water": 0.3, "lawn": 2.0}   # ... but few on the plain grounds
OBJECT_KINDS = ("tree", "rock", "box", "pole")


def noise(rng: np.random.Generator, size: int, octaves=(4, 16, 64, 256, 1024), gains=None) -> np.ndarray:
    """Multi-scale value noise (size, size) float32 in about [-1, 1]; octave = cells per side."""
    gains = gains or [1.0 / (1 + i) ** 0.6 for i in range(len(octaves))]
    out = np.zeros((size, size), np.float32)
    for o, g in zip(octaves, gains):
        o = min(o, size)
        small = rng.standard_normal((o, o)).astype(np.float32)
        # wrap-around so the tile repeats seamlessly
        small = np.pad(small, 2, mode="wrap")
        big = cv2.resize(small, (size + 4 * size // o, size + 4 * size // o), interpolation=cv2.INTER_CUBIC)
        p = 2 * size // o
        out += g * big[p:p + size, p:p + size]
    return out / max(np.abs(out).max(), 1e-6)


def _colour_map(n: np.ndarray, c0, c1) -> np.ndarray:
    t = np.clip(0.5 + 0.5 * n, 0, 1)[..., None]
    return (np.asarray(c0, np.float32) * (1 - t) + np.asarray(c1, np.float32) * t)


def _jitter(rng, c, amount=18):
    return np.clip(np.asarray(c, float) + rng.uniform(-amount, amount, 3), 0, 255)


#: where ground textures are kept between processes (`MIMICAM_CACHE`, empty: no disk cache)
CACHE_ENV = "MIMICAM_CACHE"


@lru_cache(maxsize=1)
def _source_hash() -> str:
    """Of this file: any edit here makes new textures."""
    return hashlib.sha1(Path(__file__).read_bytes()).hexdigest()[:12]


def material_cache_dir() -> Path | None:
    """The disk cache of ground textures: $MIMICAM_CACHE/materials (default ~/.cache/mimicam); None when
    the variable is set empty."""
    root = os.environ.get(CACHE_ENV)
    if root == "":
        return None
    return (Path(root) if root else Path.home() / ".cache" / "mimicam") / "materials"


@lru_cache(maxsize=16)
def cached_material(material: str, variant: int, size: int, texel: float) -> np.ndarray:
    """Ground texture of (material, variant): a pure function of its arguments and of this file, cached
    per process and on disk (`material_cache_dir`): making a 2048² texture takes ~1 s, and every scene
    of every worker process draws two of a few variants."""
    folder = material_cache_dir()
    path = None if folder is None else folder / f"{material}_{variant}_{size}_{texel:g}_{_source_hash()}.npy"
    img = None
    if path is not None and path.is_file():
        try:
            img = np.load(path, allow_pickle=False)
        except (OSError, ValueError):  # a damaged file: made again below
            img = None
        if img is not None and (img.shape != (size, size, 3) or img.dtype != np.uint8):
            img = None
    if img is None:
        img = material_texture(np.random.default_rng([variant, ALL_MATERIALS.index(material)]), material, size, texel)
        if path is not None:
            try:  # atomic: a reader never sees half a file; a cache that cannot be written is only slower
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
                with open(tmp, "wb") as f:
                    np.save(f, img, allow_pickle=False)
                os.replace(tmp, path)
                for old in folder.glob(f"{material}_{variant}_{size}_{texel:g}_*.npy"):
                    if old != path:  # made by an earlier version of this file
                        old.unlink(missing_ok=True)
            except OSError:
                pass
    img.setflags(write=False)
    return img


def material_texture(rng: np.random.Generator, material: str, size: int, texel: float) -> np.ndarray:
    """(size, size, 3) uint8 BGR texture of a ground material; `texel` metres per texel."""
    n = noise(rng, size)
    fine = rng.standard_normal((size, size)).astype(np.float32)
    if material == "grass":
        img = _colour_map(n, _jitter(rng, (30, 80, 45)), _jitter(rng, (70, 160, 110)))
        img += 14 * fine[..., None] * np.array([0.6, 1.0, 0.8], np.float32)
    elif material == "gravel":
        img = _colour_map(n, _jitter(rng, (90, 95, 100)), _jitter(rng, (175, 180, 185)))
        img += 30 * fine[..., None]
        _stones(rng, img, size, texel, count=int(0.9 * (size * texel) ** 2), r=(0.02, 0.09))
    elif material == "tiles":
        img = _colour_map(n, _jitter(rng, (120, 125, 140)), _jitter(rng, (190, 195, 205)))
        tile = rng.uniform(0.4, 0.8) / texel
        ar = np.arange(size, dtype=np.float32)
        ix = (ar // tile).astype(np.int64)
        shade = ((ix[None, :] * 7919 + ix[:, None] * 104729 + int(rng.integers(1 << 20))) % 97) / 97.0 - 0.5
        img += (60 * shade).astype(np.float32)[..., None]
        g = (ar % tile) < 1.5
        grout = g[None, :] | g[:, None]
        img[grout] = _jitter(rng, (60, 60, 65))
        img += 20 * fine[..., None]
    elif material == "sand":
        img = _colour_map(n, _jitter(rng, (120, 170, 195)), _jitter(rng, (170, 210, 230)))
        ar = np.arange(size, dtype=np.float32) * (texel * 2 * np.pi / 0.35)
        img += (14 * np.sin(0.8 * ar[None, :] + 0.3 * ar[:, None] + 3 * n))[..., None]
        img += 22 * fine[..., None]
        _stones(rng, img, size, texel, count=int(0.15 * (size * texel) ** 2), r=(0.02, 0.06))
    elif material == "asphalt":
        img = _colour_map(n, _jitter(rng, (45, 45, 50)), _jitter(rng, (110, 110, 115)))
        img += 35 * fine[..., None]
        _stones(rng, img, size, texel, count=int(0.5 * (size * texel) ** 2), r=(0.01, 0.04))
    elif material == "water":  # blue-green swell, fine ripples, few glints
        img = _colour_map(n, _jitter(rng, (105, 95, 60), 15), _jitter(rng, (175, 160, 115), 15))
        ar = np.arange(size, dtype=np.float32) * (texel * 2 * np.pi / rng.uniform(0.6, 1.5))
        img += (10 * np.sin(ar[None, :] + 0.4 * ar[:, None] + 6 * n))[..., None]
        img += 6 * fine[..., None]
    elif material == "lawn":  # mown stripes 1-2 m wide, nearly uniform green
        img = _colour_map(0.35 * n, _jitter(rng, (40, 115, 70), 12), _jitter(rng, (60, 150, 95), 12))
        stripe = rng.uniform(1.0, 2.0) / texel
        ar = np.arange(size, dtype=np.float32)
        img += (8 * np.sign(np.sin(np.pi * ar / stripe)))[None, :, None] * np.array([0.5, 1.0, 0.7], np.float32)
        img += 8 * fine[..., None]
    else:
        raise ValueError(f"unknown ground material {material!r}; known: {', '.join(ALL_MATERIALS)}")
    # multi-scale spots in the material's own colours (clover, pebbles, stains)
    mean = img.reshape(-1, 3).mean(0)
    density = SPARSE_SPOTS.get(material, SPOTS_PER_M2)
    _stones(rng, img, size, texel, count=density * (size * texel) ** 2, r=(0.02, 0.25), log=True, tint=mean)
    return np.clip(img, 0, 255).astype(np.uint8)


def _stones(rng, img, size, texel, count, r, log=False, tint=None):
    """Scatter filled discs (pebbles, leaves, spots) of radius r = (lo, hi) metres; log-uniform radii
    give blobs at every scale, which keeps features matchable when the camera approaches."""
    count = min(int(count), 60000)
    xs, ys = rng.uniform(0, size, count), rng.uniform(0, size, count)
    rs = (np.exp(rng.uniform(np.log(r[0]), np.log(r[1]), count)) if log else rng.uniform(r[0], r[1], count)) / texel
    if tint is None:
        cols = rng.uniform(40, 230, (count, 1)) * np.ones((1, 3)) + rng.uniform(-15, 15, (count, 3))
    else:
        cols = np.clip(np.asarray(tint, float) * rng.uniform(0.35, 1.6, (count, 1)) + rng.uniform(-25, 25, (count, 3)), 0, 255)
    for x, y, rad, c in zip(xs, ys, rs, cols):
        cv2.circle(img, (int(x), int(y)), max(1, int(rad)), c.tolist(), -1, cv2.LINE_AA)


@dataclass
class SceneObject:
    """A convex polyhedron with one texture; faces are index arrays into `vertices`, outward."""

    kind: str
    vertices: np.ndarray                 # (V, 3) world
    faces: list[np.ndarray]              # each (n,) vertex indices, counter-clockwise seen from outside
    texture: np.ndarray                  # (h, w, 3) uint8, wraps
    texel: float                         # metres per texel
    normals: np.ndarray = field(default=None)   # (F, 3)
    offsets: np.ndarray = field(default=None)   # (F,) plane n·x = d

    def __post_init__(self):
        if self.normals is None:
            ns, ds = [], []
            c = self.vertices.mean(0)
            for f in self.faces:
                p = self.vertices[f]
                n = np.cross(p[1] - p[0], p[2] - p[0])
                n = n / max(np.linalg.norm(n), 1e-12)
                if np.dot(n, p[0] - c) < 0:
                    n = -n
                ns.append(n)
                ds.append(float(np.dot(n, p[0])))
            self.normals, self.offsets = np.array(ns), np.array(ds)

    @property
    def centre(self) -> np.ndarray:
        return self.vertices.mean(0)


def box_object(kind, centre_xy, size, yaw, texture, texel, z0=0.0) -> SceneObject:
    """Axis box (sx, sy, sz) rotated by yaw about z, standing on z0."""
    sx, sy, sz = size
    corners = np.array([[x, y, z] for z in (0, sz) for y in (-sy / 2, sy / 2) for x in (-sx / 2, sx / 2)])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    v = corners @ R.T + np.array([centre_xy[0], centre_xy[1], z0])
    faces = [np.array(f) for f in ([0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5])]
    return SceneObject(kind, v, faces, texture, texel)


def lathe_object(kind, centre, radii, n_lon, n_lat, texture, texel) -> SceneObject:
    """Ellipsoid-like convex polyhedron (planar trapezoid faces) centred at `centre`."""
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    verts = [[0, 0, -1]]
    for a in lat:
        for b in lon:
            verts.append([np.cos(a) * np.cos(b), np.cos(a) * np.sin(b), np.sin(a)])
    verts.append([0, 0, 1])
    v = np.array(verts) * np.asarray(radii) + np.asarray(centre)
    faces = []
    ring = lambda i, j: 1 + i * n_lon + (j % n_lon)
    for j in range(n_lon):
        faces.append(np.array([0, ring(0, j + 1), ring(0, j)]))
        faces.append(np.array([len(v) - 1, ring(n_lat - 2, j), ring(n_lat - 2, j + 1)]))
    for i in range(n_lat - 2):
        for j in range(n_lon):
            faces.append(np.array([ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)]))
    return SceneObject(kind, v, faces, texture, texel)


def hull_object(kind, points, texture, texel) -> SceneObject:
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    return SceneObject(kind, points, [np.array(s) for s in hull.simplices], texture, texel)


@dataclass
class World:
    """Everything static in a clip."""

    ground: np.ndarray                   # (S, S, 3) uint8 BGR ground texture, tiles the plane
    ground_texel: float                  # metres per texel
    objects: list[SceneObject]
    sky_horizon: np.ndarray              # (3,) BGR
    sky_zenith: np.ndarray               # (3,) BGR
    light_dir: np.ndarray                # (3,) unit, towards the light (sun)
    ambient: float
    fog_distance: float                  # metres: ground fades to the horizon colour ...
    fog_start: float                     # ... beyond this distance
    material: str
    ground_mips: list = field(default_factory=list)   # ground, then halved copies (anti-aliasing)

    def __post_init__(self):
        if not self.ground_mips:
            mips = [self.ground]
            while mips[-1].shape[0] > 64 and len(mips) < 7:
                mips.append(_down(mips[-1]))
            self.ground_mips = mips


def _down(img: np.ndarray) -> np.ndarray:
    """Half-size copy of a tiling texture (2x2 box filter keeps the tiling seamless)."""
    return cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)


def _object_texture(rng, kind, size=256) -> np.ndarray:
    n = noise(rng, size, octaves=(4, 16, 64, 256))
    fine = rng.standard_normal((size, size)).astype(np.float32)
    if kind == "tree":    # foliage
        img = _colour_map(n, _jitter(rng, (20, 70, 30)), _jitter(rng, (60, 150, 80))) + 35 * fine[..., None]
    elif kind == "trunk":
        img = _colour_map(n, (25, 45, 70), (60, 90, 120)) + 25 * fine[..., None]
    elif kind == "rock":
        img = _colour_map(n, _jitter(rng, (80, 85, 90)), _jitter(rng, (170, 170, 175))) + 30 * fine[..., None]
    elif kind == "pole":
        img = _colour_map(n, _jitter(rng, (60, 60, 160)), _jitter(rng, (200, 200, 220))) + 20 * fine[..., None]
    else:  # box / building: bricks or panels
        img = _colour_map(n, _jitter(rng, (60, 80, 130), 40), _jitter(rng, (150, 170, 210), 40))
        yy, xx = np.mgrid[0:size, 0:size]
        bh = int(rng.integers(8, 20))
        row = yy // bh
        brick = ((xx + (row % 2) * bh) % (2 * bh) < 1) | (yy % bh < 1)
        img[brick] *= 0.5
        img += 25 * fine[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def make_world(rng: np.random.Generator, keep_out: list[tuple[np.ndarray, float]] | None = None,
               n_objects: int = 40, area: float = 40.0, texture_size: int = 2048, texel: float = 0.03,
               material: str | None = None, centre: np.ndarray | None = None,
               texture_variants: int = 3, near: np.ndarray | None = None, near_fraction: float = 0.5,
               near_range: tuple[float, float] = (3.0, 12.0)) -> World:
    """Random world. `keep_out` lists (points (N, 2), radius) that objects must not come closer to
    (the subject path, the camera path); `centre` (2,) is where objects are scattered around.
    A share `near_fraction` of the objects is placed `near_range` metres from the points `near`
    (N, 2) (the camera path): close objects give structure from motion parallax off the ground plane."""
    material = material or str(rng.choice(GROUND_MATERIALS))
    if material not in ALL_MATERIALS:
        raise ValueError(f"unknown ground material {material!r}; known: {', '.join(ALL_MATERIALS)}")
    ground = cached_material(material, int(rng.integers(0, texture_variants)), texture_size, texel)
    # patches of another ground: on water only sand (shallows, a shore)
    other = str(rng.choice(["sand"] if material == "water" else [m for m in GROUND_MATERIALS if m != material]))
    patch = cached_material(other, int(rng.integers(0, texture_variants)), texture_size, texel)
    # patches of a second material, through a low-frequency mask (computed small, then upsampled)
    mask = noise(rng, 256, octaves=(3, 8), gains=[1.0, 0.5])
    w = cv2.resize(np.clip((mask - 0.35) * 4, 0, 1), (texture_size, texture_size), interpolation=cv2.INTER_LINEAR)
    ground = cv2.blendLinear(ground, patch, 1.0 - w, w)
    centre = np.zeros(2) if centre is None else np.asarray(centre, float)
    keep_out = keep_out or []
    textures = {k: _object_texture(rng, k) for k in ("tree", "trunk", "rock", "pole", "box")}
    objects: list[SceneObject] = []
    tries = 0
    kind_p = [0.35, 0.25, 0.25, 0.15]
    if material == "water":  # boats (boxes) and buoys (poles), fewer
        n_objects, kind_p = max(1, n_objects // 4), [0.0, 0.0, 0.5, 0.5]
    while len(objects) < n_objects and tries < 20 * n_objects:
        tries += 1
        kind = str(rng.choice(OBJECT_KINDS, p=kind_p))
        if near is not None and len(near) and rng.uniform() < near_fraction:
            a = rng.uniform(0, 2 * np.pi)
            xy = near[rng.integers(len(near))] + rng.uniform(*near_range) * np.array([np.cos(a), np.sin(a)])
        else:
            xy = centre + rng.uniform(-area / 2, area / 2, 2)
        radius = {"tree": 1.6, "rock": 1.0, "box": 2.5, "pole": 0.3}[kind]
        if any(np.min(np.linalg.norm(pts - xy, axis=1)) < r + radius for pts, r in keep_out if len(pts)):
            continue
        if any(np.linalg.norm(o.centre[:2] - xy) < radius + 1.0 for o in objects):
            continue
        if kind == "tree":
            h = rng.uniform(2.0, 3.5)
            objects.append(box_object("trunk", xy, (0.25, 0.25, h), rng.uniform(0, np.pi), textures["trunk"], 0.01))
            r = rng.uniform(0.9, 1.6)
            objects.append(lathe_object("tree", [xy[0], xy[1], h + 0.6 * r], [r, r, 1.2 * r], 7, 4,
                                        textures["tree"], 0.01))
        elif kind == "rock":
            s = rng.uniform(0.4, 1.0)
            pts = rng.standard_normal((14, 3)) * np.array([s, s * rng.uniform(0.6, 1.2), 0.6 * s])
            pts[:, 2] = np.abs(pts[:, 2])
            pts += np.array([xy[0], xy[1], 0.0])
            objects.append(hull_object("rock", pts, textures["rock"], 0.008))
        elif kind == "box":
            size = ((rng.uniform(2, 6), rng.uniform(1, 2.5), rng.uniform(0.5, 1.5)) if material == "water"   # a boat
                    else (rng.uniform(1, 4), rng.uniform(1, 4), rng.uniform(0.8, 5.0)))
            objects.append(box_object("box", xy, size, rng.uniform(0, np.pi), textures["box"], 0.01))
        else:
            objects.append(box_object("pole", xy, (0.15, 0.15, rng.uniform(3, 6)), rng.uniform(0, np.pi),
                                      textures["pole"], 0.005))
    sun_az, sun_el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(25, 70))
    light = np.array([np.cos(sun_el) * np.cos(sun_az), np.cos(sun_el) * np.sin(sun_az), np.sin(sun_el)])
    return World(ground=ground, ground_texel=texel, objects=objects,
                 sky_horizon=_jitter(rng, (235, 225, 210), 15), sky_zenith=_jitter(rng, (200, 140, 80), 25),
                 light_dir=light, ambient=float(rng.uniform(0.35, 0.55)), fog_distance=float(rng.uniform(40, 90)),
                 fog_start=float(rng.uniform(20, 35)),
                 material=material)
