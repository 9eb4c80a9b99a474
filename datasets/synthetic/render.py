"""Fast numpy + OpenCV rasteriser of a synthetic aerial frame, with the frame's ground truth.

Public entry point: `render_frame(world, body, look, K, R_c2w, t_c2w, size)` → (BGR image, `FrameGT`).
It is what the dataset generator calls per frame and what a closed-loop flight simulator can call
for any camera pose. Drawing order (painter's algorithm):
  1. ground plane, warped from a tiling texture through the plane→image homography, faded into the
     sky colour with distance; sky gradient above the horizon (both computed per pixel, vectorised);
  2. scene objects that do not occlude the subject, far to near, each visible face textured through
     its own homography inside its bounding rectangle;
  3. the subject: shaded capsules and spheres per limb, far to near (other people, drawn the same way,
     before it when farther from the camera, after it when nearer, erasing its silhouette);
  4. scene objects that occlude the subject (a face plane separates the camera from the subject).
Keypoint visibility is a ray test against the objects' convex hulls; the subject box comes from
the drawn silhouette (occluders erase it).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np

from mimicam.datasets.geometry import project
from mimicam.datasets.synthetic.bvh import L_HIPJ, NECK, R_HIPJ
from mimicam.datasets.synthetic.motion import smooth
from mimicam.datasets.synthetic.world import SceneObject, World

NEAR = 0.05          # metres: near clipping plane
_SHIFT = 4           # sub-pixel bits for polygon filling
_CIRCLE = np.stack([np.cos(np.linspace(0, 2 * np.pi, 14, endpoint=False)),
                    np.sin(np.linspace(0, 2 * np.pi, 14, endpoint=False))], -1)   # (14, 2)


@dataclass
class SubjectLook:
    """Appearance of the subject: height and clothing colours (BGR)."""

    height: float
    skin: tuple
    hair: tuple
    shirt: tuple
    pants: tuple
    left: tuple      # accent of the subject's left arm and leg
    right: tuple     # accent of the right arm and leg
    shoes: tuple


def random_look(rng: np.random.Generator, height: float) -> SubjectLook:
    """Random clothing colours; left and right accents differ clearly (opposite hues)."""
    def hsv(h, s, v):
        c = cv2.cvtColor(np.uint8([[[h % 180, s, v]]]), cv2.COLOR_HSV2BGR)[0, 0]
        return tuple(int(x) for x in c)
    h = int(rng.integers(0, 180))
    skin_v = int(rng.integers(90, 230))
    return SubjectLook(
        height=float(height), skin=hsv(12, 120, skin_v), hair=hsv(15, 150, int(rng.integers(20, 90))),
        shirt=hsv(h, int(rng.integers(120, 255)), int(rng.integers(120, 255))),
        pants=hsv(int(rng.integers(0, 180)), int(rng.integers(40, 200)), int(rng.integers(40, 160))),
        left=hsv(h + 60, 230, 230), right=hsv(h + 150, 230, 200), shoes=hsv(0, 0, int(rng.integers(10, 60))))


@dataclass
class FrameGT:
    """Ground truth of one rendered frame."""

    keypoints2d: np.ndarray   # (13, 2) pixels
    depth: np.ndarray         # (13,) camera z
    in_frame: np.ndarray      # (13,) bool
    visible: np.ndarray       # (13,) bool: in front, in frame, not occluded by objects
    bbox_xywh: np.ndarray     # (4,) from the silhouette; zeros when the subject is not visible
    silhouette_pixels: int


_LOW = 4             # sky colour and fog are smooth: computed at 1/_LOW resolution, then upsampled


class _Canvas:
    """Per-size constants (normalised pixel rays at low resolution) reused across frames."""

    _cache: ClassVar[dict] = {}

    @classmethod
    def get(cls, K: np.ndarray, size: tuple[int, int]):
        key = (size, tuple(np.round(K.ravel(), 9)))
        if key not in cls._cache:
            W, H = size
            w, h = -(-W // _LOW), -(-H // _LOW)
            # low-res pixel centres in full-res pixel coordinates
            u, v = np.meshgrid((np.arange(w) + 0.5) * W / w - 0.5, (np.arange(h) + 0.5) * H / h - 0.5)
            xn = (u - K[0, 2]) / K[0, 0]
            yn = (v - K[1, 2]) / K[1, 1]
            inv = 1.0 / np.sqrt(xn * xn + yn * yn + 1)
            cls._cache = {key: (xn * inv, yn * inv, inv)}
        return cls._cache[key]


def _background(world: World, K, R, t, size) -> np.ndarray:
    """Ground plane + sky + distance fog (H, W, 3) uint8. Sky colour and fog depend only on the
    elevation of the pixel ray, are smooth, and are computed on a coarse grid. Rows that are all sky
    skip the ground warp; rows that are all near ground (no fog) skip the blend."""
    W, H = size
    xa, ya, inv = _Canvas.get(K, size)
    r3 = R[2]                                                       # world z of the camera axes
    s = r3[0] * xa + r3[1] * ya + r3[2] * inv                       # (h, w) sine of ray elevation
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        dist = np.where(s < -1e-9, t[2] / np.maximum(-s, 1e-12), np.inf)
        fog = np.maximum(dist - world.fog_start, 0.0) / world.fog_distance
        alpha = np.exp(-fog).astype(np.float32)                     # 1 near, 0 far / sky
    h = alpha.shape[0]
    any_ground = np.nonzero(alpha.max(1) > 0)[0]
    if len(any_ground) == 0:                                        # looking at the sky only
        y_g = H
    else:
        y_g = max(0, (int(any_ground[0]) - 1) * H // h)
    not_clear = np.nonzero(alpha.min(1) < 1.0)[0]                   # rows with sky or fog somewhere
    y_c = min(H, (int(not_clear[-1]) + 2) * H // h) if len(not_clear) else 0
    y_c = max(y_c, y_g)
    out = np.empty((H, W, 3), np.uint8)
    if y_g < H:
        S = world.ground.shape[0]
        tex = world.ground_texel
        # texture origin near the camera (the texture tiles), so warp coordinates stay small
        ox = np.floor(t[0] / (tex * S)) * tex * S
        oy = np.floor(t[1] / (tex * S)) * tex * S
        A = np.array([[tex, 0.0, ox - t[0]], [0.0, tex, oy - t[1]], [0.0, 0.0, -t[2]]])
        Hm = K @ R.T @ A                                            # texture (col, row, 1) → pixel
        # mip level per coarse row: texel footprint of a pixel, dist / (f sqrt(grazing sine))
        with np.errstate(divide="ignore", invalid="ignore"):
            foot = dist / (K[0, 0] * np.sqrt(np.maximum(-s, 1e-6)) * tex)
        level = np.where(np.isfinite(foot), np.log2(np.maximum(foot, 1.0)), np.inf)
        lv_row = np.minimum(np.floor(np.nanmin(level, axis=1) + 0.25), len(world.ground_mips) - 1)  # (h,)
        lv_row[~np.isfinite(lv_row)] = len(world.ground_mips) - 1
        lv_row = np.minimum.accumulate(lv_row[::-1])[::-1]          # never sharper further up
        # bands of full-res rows that share a level
        y = y_g
        while y < H:
            ly = int(lv_row[min(h - 1, y * h // H)])
            y1 = y
            while y1 < H and int(lv_row[min(h - 1, y1 * h // H)]) == ly:
                y1 += 1
            y1 = min(H, y1)
            Hl = Hm @ np.diag([2.0 ** ly, 2.0 ** ly, 1.0])          # level-ly texel → pixel
            Hl[1] -= y * Hl[2]
            cv2.warpPerspective(world.ground_mips[ly], Hl, (W, y1 - y), dst=out[y:y1], flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_WRAP)
            y = y1
    if y_c > 0:
        el = np.clip(s, 0.0, 1.0) ** 0.6
        hor, zen = world.sky_horizon.astype(np.float32), world.sky_zenith.astype(np.float32)
        sky = np.clip(hor + (zen - hor) * el[..., None], 0, 255).astype(np.uint8)   # (h, w, 3)
        sky = cv2.resize(sky, (W, H), interpolation=cv2.INTER_LINEAR)[:y_c]
        if y_g > 0:
            out[:y_g] = sky[:y_g]
        if y_c > y_g:
            al = cv2.resize(alpha, (W, H), interpolation=cv2.INTER_LINEAR)[y_g:y_c]
            out[y_g:y_c] = cv2.blendLinear(out[y_g:y_c], sky[y_g:y_c], al, 1.0 - al)
    return out


def _clip_near(pc: np.ndarray) -> np.ndarray:
    """Clip a convex polygon (n, 3) in camera coordinates against z >= NEAR."""
    inside = pc[:, 2] >= NEAR
    if inside.all():
        return pc
    if not inside.any():
        return pc[:0]
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        ia, ib = a[2] >= NEAR, b[2] >= NEAR
        if ia:
            out.append(a)
        if ia != ib:
            s = (NEAR - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out)


def _face_basis(n: np.ndarray):
    e1 = np.cross(np.array([0.0, 0.0, 1.0]), n)
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _object_cache(obj: SceneObject):
    """Per-object constants: face texture bases and the texture's mean colour."""
    c = getattr(obj, "_cache", None)
    if c is None:
        bases = [_face_basis(n) for n in obj.normals]
        c = obj._cache = (bases, obj.texture.reshape(-1, 3).mean(0))
    return c


def _bounding_sphere(obj: SceneObject) -> tuple[np.ndarray, float]:
    """(centre (3,), radius) of the object's vertices, cached on the object."""
    c = getattr(obj, "_sphere", None)
    if c is None:
        centre = obj.vertices.mean(0)
        c = obj._sphere = (centre, float(np.linalg.norm(obj.vertices - centre, axis=1).max()))
    return c


def _in_view(obj: SceneObject, K, R, t, W, H) -> bool:
    """Bounding-sphere test against the view frustum."""
    c = _bounding_sphere(obj)
    pc = (c[0] - t) @ R
    r = c[1]
    if pc[2] + r < NEAR:
        return False
    # side planes through the camera centre: |x| <= z * (W/2)/fx (normalised normals)
    for half, f, coord in ((W / 2, K[0, 0], pc[0]), (H / 2, K[1, 1], pc[1])):
        k = half / f
        if abs(coord) - k * pc[2] > r * np.sqrt(1 + k * k):
            return False
    return True


def _may_reach(obj: SceneObject, K, R, t, box) -> bool:
    """False when the object's bounding sphere, wholly in front of the camera, projects outside the
    pixel box (x, y, w, h) (a conservative test: x/z over the sphere's bounding box)."""
    centre, r = _bounding_sphere(obj)
    x, y, z = (centre - t) @ R
    if z - r <= NEAR:
        return True
    for c, f, k, lo, n in ((x, K[0, 0], K[0, 2], box[0], box[2]), (y, K[1, 1], K[1, 2], box[1], box[3])):
        a = k + f * min((c - r) / (z - r), (c - r) / (z + r))
        b = k + f * max((c + r) / (z - r), (c + r) / (z + r))
        if b < lo - 2 or a > lo + n + 2:
            return False
    return True


_FLAT_PX = 10        # faces smaller than this (pixels) are filled with the texture's mean colour


def _draw_object(img, obj: SceneObject, world: World, K, R, t, mask=None, within=None):
    """Draw `obj` into `img` and cut it from `mask`; `img` None: the cut only (a GT-only frame), of the
    faces that reach the box `within` (x, y, w, h: where the mask is set)."""
    H, W = (img if img is not None else mask).shape[:2]
    if not _in_view(obj, K, R, t, W, H):
        return
    if img is None and within is not None and not _may_reach(obj, K, R, t, within):
        return
    bases, mean_col = _object_cache(obj)
    cam_side = obj.normals @ t - obj.offsets                        # > 0: face looks at the camera
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    KRt = K @ R.T
    vc = (obj.vertices - t) @ R                                     # (V, 3) camera frame
    front = vc[:, 2] >= NEAR
    with np.errstate(divide="ignore", invalid="ignore"):
        vuv = vc[:, :2] / vc[:, 2:3] * (fx, fy) + (cx, cy)          # (V, 2), used where all of a face is in front
    for fi in np.nonzero(cam_side > 1e-9)[0]:
        f = obj.faces[fi]
        P = obj.vertices[f]                                         # (n, 3)
        if front[f].all():
            uv = vuv[f]
        else:
            pc = _clip_near(vc[f])
            if len(pc) < 3:
                continue
            uv = pc[:, :2] / pc[:, 2:3] * (fx, fy) + (cx, cy)
        lo, hi = uv.min(0), uv.max(0)
        x0, y0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        x1, y1 = min(int(hi[0]) + 2, W), min(int(hi[1]) + 2, H)
        if x1 <= x0 or y1 <= y0:
            continue
        if img is None:
            if within is not None and (x1 <= within[0] or y1 <= within[1] or x0 >= within[0] + within[2]
                                       or y0 >= within[1] + within[3]):
                continue
            cv2.fillConvexPoly(mask[y0:y1, x0:x1], np.round((uv - (x0, y0)) * (1 << _SHIFT)).astype(np.int32), 0,
                               cv2.LINE_8, _SHIFT)
            continue
        n = obj.normals[fi]
        shade = world.ambient + (1 - world.ambient) * max(0.0, float(n @ world.light_dir))
        bw, bh = x1 - x0, y1 - y0
        poly = np.round((uv - (x0, y0)) * (1 << _SHIFT)).astype(np.int32)
        roi = img[y0:y1, x0:x1]
        if max(hi - lo) < _FLAT_PX:
            cv2.fillConvexPoly(roi, poly, (mean_col * shade).tolist(), cv2.LINE_8, _SHIFT)
        else:
            e1, e2 = bases[fi]
            tex = obj.texel
            A = np.stack([tex * e1, tex * e2, P[0] - t], axis=1)
            Hm = KRt @ A
            Hm[0] -= x0 * Hm[2]
            Hm[1] -= y0 * Hm[2]
            patch = cv2.warpPerspective(obj.texture, Hm, (bw, bh), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REFLECT)
            m = np.zeros((bh, bw), np.uint8)
            cv2.fillConvexPoly(m, poly, 255, cv2.LINE_8, _SHIFT)
            cv2.scaleAdd(patch, shade - 1.0, patch, dst=patch) if shade != 1.0 else None
            np.copyto(roi, patch, where=(m > 0)[..., None])
        if mask is not None:
            cv2.fillConvexPoly(mask[y0:y1, x0:x1], poly, 0, cv2.LINE_8, _SHIFT)


class _Faces:
    """Every face plane of a list of objects stacked (F, 3) / (F,), `starts` the first face of each
    object, and the objects' centres (n, 3): the per-frame tests run once over all objects."""

    _cache: tuple | None = None  # (object ids, stack) of the last list; the stack holds the objects, so ids stay theirs

    def __init__(self, objects: list[SceneObject]):
        self.objects = list(objects)
        self.normals = np.concatenate([o.normals for o in objects]) if objects else np.zeros((0, 3))
        self.offsets = np.concatenate([o.offsets for o in objects]) if objects else np.zeros(0)
        self.starts = np.cumsum([0] + [len(o.offsets) for o in objects[:-1]]).astype(np.intp)
        self.centres = np.stack([o.centre for o in objects]) if objects else np.zeros((0, 3))

    @staticmethod
    def of(objects: list[SceneObject]) -> "_Faces":
        """The stack of `objects`, cached while the list holds the same objects."""
        key = tuple(id(o) for o in objects)
        cache = _Faces._cache
        if cache is None or cache[0] != key:
            cache = _Faces._cache = (key, _Faces(objects))
        return cache[1]


def _separating(faces: _Faces, t: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(n,) bool per object: a face plane has the camera outside and `point` inside: the object lies
    between them (drawn after the subject)."""
    if not faces.objects:
        return np.zeros(0, bool)
    cam = faces.normals @ t - faces.offsets
    pt = faces.normals @ point - faces.offsets
    return np.logical_or.reduceat((cam > 0) & (pt < 0), faces.starts)


def occluded(objects: list[SceneObject], t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N,) bool: the segment camera → point crosses one of the convex objects (Cyrus-Beck)."""
    points = np.atleast_2d(points)
    if not objects:
        return np.zeros(len(points), bool)
    faces = _Faces.of(objects)
    d = points - t                                                  # (N, 3)
    num = faces.offsets[None, :] - (faces.normals @ t)[None, :]     # (1, F)
    den = d @ faces.normals.T                                       # (N, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = num / den
    enter = np.maximum.reduceat(np.where(den < 0, s, -np.inf), faces.starts, axis=1)  # (N, n)
    exit_ = np.minimum.reduceat(np.where(den > 0, s, np.inf), faces.starts, axis=1)
    parallel_out = np.logical_or.reduceat((np.abs(den) < 1e-12) & (num < 0), faces.starts, axis=1)
    hit = (enter <= exit_) & (enter < 1 - 1e-6) & (exit_ > 1e-6) & ~parallel_out
    return hit.any(1)


def _subject_primitives(body: np.ndarray, look: SubjectLook):
    """List of (kind, a, b, radius, colour): capsules a→b and spheres at a."""
    Hh = look.height
    up = np.array([0.0, 0.0, 1.0])
    sh = body[3] - body[4]
    fwd = np.cross(sh, up)
    fwd /= max(np.linalg.norm(fwd), 1e-9)
    head_c = body[0] - 0.065 * Hh * up
    hip_c = 0.5 * (body[L_HIPJ] + body[R_HIPJ])

    def mix(a, b, w=0.5):
        return tuple(int((1 - w) * x + w * y) for x, y in zip(a, b))
    prims = [
        ("cap", body[NECK] - 0.02 * Hh * up, hip_c + 0.04 * Hh * up, 0.075 * Hh, look.shirt),
        ("cap", body[3], body[4], 0.035 * Hh, look.shirt),
        ("cap", body[L_HIPJ], body[R_HIPJ], 0.055 * Hh, look.pants),
        ("cap", body[NECK], head_c, 0.028 * Hh, look.skin),
        ("sph", head_c - 0.012 * Hh * fwd, None, 0.066 * Hh, look.hair),
        ("sph", head_c + 0.006 * Hh * fwd - 0.008 * Hh * up, None, 0.06 * Hh, look.skin),
        ("sph", body[1], None, 0.014 * Hh, mix(look.skin, (40, 40, 160), 0.6)),
    ]
    for s, (sh_i, el, ha, hj, kn, ft) in (("l", (3, 5, 7, L_HIPJ, 9, 11)), ("r", (4, 6, 8, R_HIPJ, 10, 12))):
        acc = look.left if s == "l" else look.right
        prims += [
            ("cap", body[sh_i], body[el], 0.03 * Hh, mix(look.shirt, acc, 0.7)),
            ("cap", body[el], body[ha], 0.025 * Hh, acc),
            ("sph", body[ha], None, 0.03 * Hh, look.skin),
            ("cap", body[hj], body[kn], 0.045 * Hh, mix(look.pants, acc, 0.35)),
            ("cap", body[kn], body[ft], 0.036 * Hh, mix(look.pants, acc, 0.35)),
            ("cap", body[ft], body[ft] + 0.11 * Hh * fwd - 0.02 * Hh * up, 0.028 * Hh, mix(look.shoes, acc, 0.3)),
        ]
    return prims


def _draw_subject(img, mask, body, look: SubjectLook, world: World, K, R, t):
    f = K[0, 0]
    light_c = R.T @ world.light_dir                                 # light direction, camera frame
    ld = light_c[:2] / max(np.linalg.norm(light_c[:2]), 1e-9)
    items = []
    for kind, a, b, r, col in _subject_primitives(body, look):
        pts = [a] if b is None else [a, b]
        pc = (np.array(pts) - t) @ R                                # (n, 3)
        if (pc[:, 2] < NEAR).any():
            continue
        items.append((float(pc[:, 2].mean()), pc, r, col))
    items.sort(key=lambda it: -it[0])                              # far to near
    amb = world.ambient
    for _, pc, r, col in items:
        uv = pc[:, :2] / pc[:, 2:3] * f + [K[0, 2], K[1, 2]]
        rad = f * r / pc[:, 2]
        base = tuple(float(c) * (0.45 + 0.45 * amb) for c in col)
        hi = tuple(min(255.0, float(c) * (0.8 + 0.4 * amb)) for c in col)
        outline = np.concatenate([uv[i] + rad[i] * _CIRCLE for i in range(len(uv))])
        hull = cv2.convexHull(np.round(outline * (1 << _SHIFT)).astype(np.int32))
        if mask is not None:
            cv2.fillConvexPoly(mask, hull, 255, cv2.LINE_8, _SHIFT)
        if img is None:  # the silhouette only
            continue
        cv2.fillConvexPoly(img, hull, base, cv2.LINE_AA, _SHIFT)
        # highlight on the lit side: a thinner copy shifted towards the light
        inner = np.concatenate([uv[i] + 0.3 * rad[i] * ld + 0.55 * rad[i] * _CIRCLE for i in range(len(uv))])
        hull2 = cv2.convexHull(np.round(inner * (1 << _SHIFT)).astype(np.int32))
        cv2.fillConvexPoly(img, hull2, hi, cv2.LINE_AA, _SHIFT)


def render_frame(world: World, body: np.ndarray, K: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray,
                 look: SubjectLook | None = None, size: tuple[int, int] | None = None,
                 gt_only: bool = False) -> tuple[np.ndarray | None, FrameGT]:
    """Render one frame (H, W, 3) uint8 BGR of `world` with the subject at `body` (16, 3) (world
    coordinates, order `bvh.BODY_NAMES`: the 13 keypoints, hip joints, neck) seen by a pinhole camera
    K (3, 3) with camera-to-world pose R_c2w (3, 3), t_c2w (3,) (docs/interface.md §1).
    `look`: the subject's appearance (default: grey clothes, height from the body); `size` (W, H):
    default from the principal point. Other people: `body` (1 + n, 16, 3) and `look` a list of 1 + n
    looks, the subject first; they are drawn (hiding the subject where nearer) but have no GT.
    Returns the image and the frame's `FrameGT`; `gt_only`: (None, the same FrameGT), drawing only
    what shapes the subject's silhouette (the subject, the people and objects in front of it)."""
    others = []
    if np.ndim(body) == 3:
        others = list(zip(body[1:], look[1:]))
        body, look = body[0], look[0]
    if size is None:
        size = (int(round(2 * K[0, 2])), int(round(2 * K[1, 2])))
    if look is None:
        h = float(body[0, 2] - min(body[11, 2], body[12, 2])) / 0.955
        look = SubjectLook(h, (120, 150, 200), (40, 40, 60), (150, 150, 150), (90, 90, 90), (60, 60, 220),
                           (220, 90, 60), (30, 30, 30))
    W, H = size
    R, t = np.asarray(R_c2w, float), np.asarray(t_c2w, float)
    img = np.zeros((H, W, 3), np.uint8) if gt_only else _background(world, K, R, t, size)
    mask = np.zeros((H, W), np.uint8)
    centre = body[:13].mean(0)
    faces = _Faces.of(world.objects)
    far_first = np.argsort(-np.linalg.norm(faces.centres - t, axis=1), kind="stable")
    between = _separating(faces, t, centre)
    front = [world.objects[i] for i in far_first if between[i]]
    if not gt_only:
        for i in far_first:
            if not between[i]:
                _draw_object(img, world.objects[i], world, K, R, t)
    d_subject = float(np.linalg.norm(centre - t))
    near = [(b, lk) for b, lk in others if np.linalg.norm(b[:13].mean(0) - t) < d_subject]
    for b, lk in sorted(others, key=lambda o: -float(np.linalg.norm(o[0][:13].mean(0) - t))):
        if not gt_only and not any(b is n for n, _ in near):
            _draw_subject(img, None, b, lk, world, K, R, t)
    _draw_subject(None if gt_only else img, mask, body, look, world, K, R, t)
    people = None
    if near:  # nearer people hide the subject: off its silhouette, and its keypoints behind them
        people = np.zeros_like(mask)
        for b, lk in sorted(near, key=lambda o: -float(np.linalg.norm(o[0][:13].mean(0) - t))):
            _draw_subject(None if gt_only else img, people, b, lk, world, K, R, t)
        mask[people > 0] = 0
    within = cv2.boundingRect(mask) if gt_only else None
    for o in front:
        if within is not None and within[2] == 0:
            break  # nothing left to cut
        _draw_object(None if gt_only else img, o, world, K, R, t, mask, within)
    kp = body[:13]
    uv, z = project(kp, K, R, t)                                    # (13, 2), (13,)
    in_front = z > NEAR
    in_frame = in_front & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    occ = occluded(world.objects, t, kp)
    if people is not None:
        px = np.clip(np.nan_to_num(uv).astype(int), 0, [W - 1, H - 1])
        occ |= in_frame & (people[px[:, 1], px[:, 0]] > 0)
    visible = in_frame & ~occ
    x, y, w, h = cv2.boundingRect(mask)
    n_sil = int(cv2.countNonZero(mask))
    bbox = np.array([x, y, w, h], float) if n_sil else np.zeros(4)
    return (None if gt_only else img), FrameGT(uv, z, in_frame, visible, bbox, n_sil)


def postprocess(img: np.ndarray, rng: np.random.Generator, noise_sigma: float = 0.0,
                prev: np.ndarray | None = None, motion_blur: float = 0.0) -> np.ndarray:
    """Optional sensor effects: Gaussian pixel noise (sigma in grey levels) and a temporal blur
    (blend with the previous frame, weight `motion_blur`). The noise comes from OpenCV's RNG,
    seeded from `rng`, so it is reproducible and fast."""
    if motion_blur > 0 and prev is not None:
        img = cv2.addWeighted(img, 1.0 - motion_blur, prev, motion_blur, 0.0)
    if noise_sigma > 0:
        cv2.setRNGSeed(int(rng.integers(0, 2 ** 31 - 1)))
        n = np.empty(img.shape, np.int16)
        cv2.randn(n, 0.0, float(noise_sigma))
        img = cv2.add(img, n, dtype=cv2.CV_8U)
    return img


def exposure_gains(rng: np.random.Generator, n: int, fps: float, gain=(1.0, 1.0), drift: float = 0.0,
                   seconds: float = 2.0) -> np.ndarray:
    """(n,) per-frame exposure gains: one per clip (log-uniform in `gain`) times a smooth drift (log
    std `drift`, over about `seconds`), as auto-exposure hunting when the view swings."""
    g = np.exp(rng.uniform(np.log(gain[0]), np.log(gain[1])))
    w = smooth(rng.normal(0, 1, n), seconds * fps) if drift > 0 and n > 1 else np.zeros(n)
    return g * np.exp(w * drift / max(float(w.std()), 1e-9))


def apply_gain(img: np.ndarray, gain: float) -> np.ndarray:
    return img if gain == 1.0 else cv2.convertScaleAbs(img, alpha=float(gain))


def jpeg_roundtrip(img: np.ndarray, quality: int) -> np.ndarray:
    """The frame as a JPEG of `quality` decodes (block and ringing artefacts)."""
    _, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def h264_roundtrip(frames: np.ndarray, crf: int, fps: float) -> np.ndarray:
    """The frames (T, H, W, 3) BGR as an H.264 stream (libx264, constant rate factor `crf`, one
    thread: deterministic) decodes: blocking, smearing of fine texture, keyframe pumping."""
    import av

    H, W = frames.shape[1:3]
    if W % 2 or H % 2:
        raise ValueError(f"H.264 (yuv420p) needs an even frame size, got {W}x{H}")
    buf = io.BytesIO()
    with av.open(buf, "w", format="mp4") as c:
        st = c.add_stream("libx264", rate=max(1, int(round(fps))))
        st.width, st.height, st.pix_fmt = W, H, "yuv420p"
        st.options = {"crf": str(int(crf)), "preset": "veryfast", "threads": "1"}
        for f in frames:
            c.mux(st.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="bgr24")))
        c.mux(st.encode())
    buf.seek(0)
    with av.open(buf) as c:
        out = np.stack([fr.to_ndarray(format="bgr24") for fr in c.decode(video=0)])
    if out.shape != frames.shape:
        raise ValueError(f"H.264 round trip gave {out.shape}, expected {frames.shape}")
    return out
