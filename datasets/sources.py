"""Clip discovery and the ingest stage (stage 1 of `mimicam-build`, docs/interface.md §3).

Ingest turns any input clip (a synthetic clip folder, a video file, a folder of frames) into the same
thing: frames resampled to the dataset fps and fitted to the dataset size, written as
`stages/ingest/<clip_id>/NNNNNN.jpg`, plus `stages/ingest/<clip_id>.npz` with the source timestamps,
indices and the intrinsics of the fitted frames. The npz is written last and marks the clip done.

Aspect-ratio fitting (`fit`):
- "cover" (default): scale uniformly so the frame covers the target size, then centre-crop. No
  black bars and no distortion; the parts of the frame beyond the target aspect are lost.
- "letterbox": scale uniformly so the frame fits inside, pad with black, centred.
Both keep square pixels: K is scaled by the same factor and its principal point shifted by the crop
(or pad) offset. Pixel coordinates use the corner convention (pixel i covers [i, i+1)), the same as
`geometry.intrinsics` (principal point at W/2), so a source pixel u maps to `s * u + offset`.

Lens (`lens`, issue #14): with `model: simple_radial` the fitted frames are undistorted (k1 of colmap's
SIMPLE_RADIAL, `datasets/lens.py`; given, or estimated by pycolmap SfM with the camera's k1 refined in
bundle adjustment, `sfm.estimate_radial`) before they are stored, so every later stage sees pinhole
frames with the same K; `source_to_ingest_pixels` maps source pixels the same way.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from mimicam.datasets.geometry import intrinsics
from mimicam.datasets.lens import LENS_MODELS, undistort_image, undistort_pixels
from mimicam.datasets.pipeline import ClipRef, ClipRejected, Stage, atomic_save_npz, load_npz

VIDEO_EXTS = {".mp4", ".avi", ".mov", ".mkv"}
IMAGE_EXTS = {".jpg", ".jpeg", ".png"}


# ----------------------------------------------------------------------------------------- discovery

def safe_clip_id(name: str) -> str:
    """A filesystem-safe clip id from a file or folder name."""
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._")
    return s or "clip"


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _image_files(folder: Path) -> list[Path]:
    """Image files of a folder in natural order (2.jpg before 10.jpg)."""
    return sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS),
                  key=_natural_key)


def _frames_dir(folder: Path) -> Path | None:
    """The folder of frames of a frames clip: `folder` itself or its `frames/` sub-folder."""
    if not folder.is_dir():
        return None
    if _image_files(folder):
        return folder
    sub = folder / "frames"
    if sub.is_dir() and _image_files(sub):
        return sub
    return None


def _read_source_fps(frames_dir: Path, clip_dir: Path) -> float | None:
    """Source fps of a frames folder from an optional fps.txt or meta.json (frames folder or clip folder)."""
    for d in dict.fromkeys([frames_dir, clip_dir]):
        txt = d / "fps.txt"
        if txt.is_file():
            try:
                return float(txt.read_text().strip())
            except ValueError:
                raise ValueError(f"{txt}: expected a single number (frames per second)") from None
        meta = d / "meta.json"
        if meta.is_file():
            try:
                fps = json.loads(meta.read_text()).get("fps")
            except json.JSONDecodeError as e:
                raise ValueError(f"{meta}: not valid JSON ({e})") from None
            if fps is not None:
                return float(fps)
    return None


def _frames_ref(clip_dir: Path, frames_dir: Path) -> ClipRef:
    meta: dict[str, Any] = {}
    fps = _read_source_fps(frames_dir, clip_dir)
    if fps is not None:
        meta["source_fps"] = fps
    return ClipRef(clip_id=safe_clip_id(clip_dir.name), path=str(frames_dir), kind="frames",
                   source=str(clip_dir), meta=meta)


def _synthetic_refs(root: Path) -> list[ClipRef]:
    manifest = root / "manifest.json"
    try:
        clips = json.loads(manifest.read_text())["clips"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{manifest}: not a synthetic manifest with a 'clips' list ({e!r})") from None
    refs = []
    for c in clips:
        cid = str(c["clip_id"])
        cdir = root / "clips" / cid
        meta: dict[str, Any] = {}
        if (cdir / "meta.json").is_file():
            meta = json.loads((cdir / "meta.json").read_text())
        meta.setdefault("styles", c.get("styles"))
        meta.setdefault("fps", c.get("fps"))
        refs.append(ClipRef(clip_id=safe_clip_id(cid), path=str(cdir), kind="synthetic",
                            source=f"synthetic:{cdir}", gt_path=str(cdir / "gt.npz"), meta=meta))
    return refs


def discover_clips(root: str | Path) -> list[ClipRef]:
    """Input clips under `root`: a synthetic dataset folder (manifest.json), a single video file, a
    single frames folder (images directly inside or in `frames/`), or a folder holding videos
    (*.mp4 *.avi *.mov *.mkv, any case) and/or frames sub-folders. Clip ids are unique."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"clip source {root} does not exist")
    if root.is_file():
        if root.suffix.lower() not in VIDEO_EXTS:
            raise ValueError(f"{root}: not a video file (expected one of {sorted(VIDEO_EXTS)})")
        refs = [ClipRef(safe_clip_id(root.stem), str(root), "video", source=str(root))]
    elif (root / "manifest.json").is_file():
        refs = _synthetic_refs(root)
    elif (fd := _frames_dir(root)) is not None:
        refs = [_frames_ref(root, fd)]
    else:
        refs = []
        for p in sorted(root.iterdir()):
            if p.is_file() and p.suffix.lower() in VIDEO_EXTS:
                refs.append(ClipRef(safe_clip_id(p.stem), str(p), "video", source=str(p)))
            elif p.is_dir() and (fd := _frames_dir(p)) is not None:
                refs.append(_frames_ref(p, fd))
    seen: dict[str, int] = {}
    for r in refs:  # make ids unique: a.mp4 and a.avi → a, a_2
        n = seen.get(r.clip_id, 0) + 1
        seen[r.clip_id] = n
        if n > 1:
            r.clip_id = f"{r.clip_id}_{n}"
    return refs


# -------------------------------------------------------------------------------------------- fitting

def fit_transform(src_w: int, src_h: int, dst_w: int, dst_h: int, fit: str = "cover"):
    """Uniform scale and offset fitting a src frame to dst: dst pixel = scale * src pixel + offset.

    Returns (scale, (off_x, off_y), (scaled_w, scaled_h))."""
    if fit == "cover":
        s = max(dst_w / src_w, dst_h / src_h)
    elif fit == "letterbox":
        s = min(dst_w / src_w, dst_h / src_h)
    else:
        raise ValueError(f"unknown fit {fit!r}; expected 'cover' or 'letterbox'")
    sw, sh = max(1, round(src_w * s)), max(1, round(src_h * s))
    off = ((dst_w - sw) / 2.0, (dst_h - sh) / 2.0)  # negative for a crop, positive for padding
    return s, off, (sw, sh)


def fit_frame(img: np.ndarray, dst_w: int, dst_h: int, fit: str = "cover") -> np.ndarray:
    """Resize + centre-crop (cover) or pad (letterbox) an RGB frame (h, w, 3) to (dst_h, dst_w, 3)."""
    h, w = img.shape[:2]
    if (w, h) == (dst_w, dst_h):
        return img
    s, (ox, oy), (sw, sh) = fit_transform(w, h, dst_w, dst_h, fit)
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    r = cv2.resize(img, (sw, sh), interpolation=interp)
    if fit == "cover":
        x0, y0 = round(-ox), round(-oy)
        return np.ascontiguousarray(r[y0:y0 + dst_h, x0:x0 + dst_w])
    out = np.zeros((dst_h, dst_w, 3), np.uint8)
    x0, y0 = round(ox), round(oy)
    out[y0:y0 + sh, x0:x0 + sw] = r
    return out


def pixel_affine(src_w: int, src_h: int, dst_w: int, dst_h: int, fit: str = "cover") -> np.ndarray:
    """(2, 3) affine A with dst (u, v) = A @ (u, v, 1) for source pixels, matching `fit_frame`."""
    _s, (ox, oy), (sw, sh) = fit_transform(src_w, src_h, dst_w, dst_h, fit)
    sx, sy = sw / src_w, sh / src_h  # after rounding the scaled size
    if fit == "cover":
        ox, oy = -float(round(-ox)), -float(round(-oy))
    else:
        ox, oy = float(round(ox)), float(round(oy))
    return np.array([[sx, 0.0, ox], [0.0, sy, oy]])


def fit_intrinsics(K: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Intrinsics of the fitted frame from the source K and the pixel affine A (2, 3)."""
    M = np.vstack([A, [0.0, 0.0, 1.0]])
    return M @ np.asarray(K, float)


# -------------------------------------------------------------------------------------------- reading

def _sample_times(timestamps: Iterator[tuple[int, float, Any]], fps: float):
    """Pick, for each target time k/fps, the source frame nearest in time (ties → the earlier one).

    `timestamps` yields (source_index, time, payload) in order; yields (k, source_index, time, payload)."""
    dt = 1.0 / fps
    k = 0
    prev = None
    for idx, t, payload in timestamps:
        while k * dt <= t + 1e-9:
            target = k * dt
            if prev is not None and target - prev[1] <= t - target + 1e-9 and target > prev[1] - 1e-9:
                yield (k, *prev)
            else:
                yield (k, idx, t, payload)
            k += 1
        prev = (idx, t, payload)


def _iter_video(path: Path, clip_id: str, max_source_frames: int | None):
    """(source_index, time from the first frame, av.VideoFrame) for a video file, via PyAV."""
    import av

    try:
        container = av.open(str(path))
    except Exception as e:  # noqa: BLE001 (InvalidDataError, FileNotFoundError, ...)
        raise ClipRejected(clip_id, "ingest", f"cannot open video {path}: {e}") from None
    try:
        if not container.streams.video:
            raise ClipRejected(clip_id, "ingest", f"{path} has no video stream")
        stream = container.streams.video[0]
        rate = float(stream.average_rate) if stream.average_rate else None
        t0 = None
        try:
            for i, frame in enumerate(container.decode(stream)):
                if max_source_frames is not None and i >= max_source_frames:
                    break
                t = frame.time
                if t is None:
                    if rate is None:
                        raise ClipRejected(clip_id, "ingest", f"{path}: frames carry no timestamps and "
                                                              "the stream no frame rate")
                    t = i / rate
                if t0 is None:
                    t0 = t
                yield i, float(t - t0), frame
        except ClipRejected:
            raise
        except Exception as e:  # noqa: BLE001 (truncated or corrupt stream)
            raise ClipRejected(clip_id, "ingest", f"decoding {path} failed ({type(e).__name__}: {e}); "
                                                  "truncated or corrupt video") from None
    finally:
        container.close()


def _to_rgb(frame: Any) -> np.ndarray:
    if isinstance(frame, np.ndarray):
        return frame
    return frame.to_ndarray(format="rgb24")  # grayscale / yuv → RGB (h, w, 3) uint8


def _read_image_rgb(path: Path, clip_id: str) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)  # grayscale → 3 channels, alpha dropped, 16 bit → 8 bit
    if img is None:
        raise ClipRejected(clip_id, "ingest", f"cannot read image {path} (corrupt or not an image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class _LazyImage:
    """A frame file decoded only when the sampler picks it."""

    def __init__(self, path: Path, clip_id: str):
        self.path, self.clip_id = path, clip_id

    def rgb(self) -> np.ndarray:
        return _read_image_rgb(self.path, self.clip_id)


# ------------------------------------------------------------------------------------------------ lens

LENS_DEFAULTS = {"model": "pinhole", "k1": None, "max_frames": 60, "min_registered": 8, "num_threads": 1}


def lens_options(lens: dict | None) -> dict[str, Any]:
    """The ingest `lens` options (configs/dataset/stages/ingest.yaml) checked, defaults filled in."""
    opts = {**LENS_DEFAULTS, **dict(lens or {})}
    where = "ingest lens (configs/dataset/stages/ingest.yaml)"
    if set(opts) - set(LENS_DEFAULTS):
        raise ValueError(f"{where}: unknown keys {sorted(set(opts) - set(LENS_DEFAULTS))}; known: {sorted(LENS_DEFAULTS)}")
    if opts["model"] not in LENS_MODELS:
        raise ValueError(f"{where}: unknown model {opts['model']!r}; expected one of {LENS_MODELS}")
    if opts["model"] == "pinhole" and opts["k1"] is not None:
        raise ValueError(f"{where}: model pinhole takes no k1 (got {opts['k1']}); use model simple_radial")
    return opts


def source_to_ingest_pixels(ingest: dict[str, np.ndarray], uv: np.ndarray) -> np.ndarray:
    """Source pixels (..., 2) → stored pixels: the fit (`pixel_affine`), then the clip's lens undistortion."""
    A = ingest["pixel_affine"]
    return lens_to_ingest_pixels(ingest, np.asarray(uv, float) @ A[:, :2].T + A[:, 2])


def lens_to_ingest_pixels(ingest: dict[str, np.ndarray], uv: np.ndarray) -> np.ndarray:
    """Pixels of the fitted frame as the lens made it (..., 2) → stored pixels (undistorted by the
    clip's `lens_k1`; unchanged for a pinhole clip or a cache without the key)."""
    k1 = float(ingest.get("lens_k1", 0.0))
    return undistort_pixels(uv, ingest["K"], k1) if k1 else np.asarray(uv, float)


# ----------------------------------------------------------------------------------------------- stage

class IngestStage(Stage):
    """Stage 1: decode, resample to `fps`, fit to `width` x `height`, keep the source timestamps."""

    name = "ingest"

    def __init__(self, fps: float = 4.0, width: int = 640, height: int = 480, fit: str = "cover",
                 frames_fps: float = 10.0, hfov_deg: float = 70.0, min_frames: int = 8,
                 jpeg_quality: int = 95, max_source_frames: int | None = None, lens: dict | None = None):
        if fit not in ("cover", "letterbox"):
            raise ValueError(f"IngestStage: unknown fit {fit!r}; expected 'cover' or 'letterbox'")
        self.fps, self.width, self.height, self.fit = float(fps), int(width), int(height), fit
        self.frames_fps, self.hfov_deg, self.min_frames = float(frames_fps), float(hfov_deg), int(min_frames)
        self.jpeg_quality = int(jpeg_quality)
        self.max_source_frames = max_source_frames
        self.lens = lens_options(lens)

    def frames_dir(self, build_root: Path, clip_id: str) -> Path:
        return Path(build_root) / "stages" / self.name / clip_id

    def _source_frames(self, clip: ClipRef):
        """(source_index, time, payload) for the clip, and the file to name in errors."""
        if clip.kind in ("video", "synthetic"):
            path = Path(clip.path) / "video.mp4" if clip.kind == "synthetic" else Path(clip.path)
            if not path.is_file():
                raise ClipRejected(clip.clip_id, self.name, f"video file {path} not found")
            return _iter_video(path, clip.clip_id, self.max_source_frames), path
        if clip.kind == "frames":
            folder = Path(clip.path)
            files = _image_files(folder) if folder.is_dir() else []
            if not files:
                raise ClipRejected(clip.clip_id, self.name, f"no jpg/png frames in {folder}")
            if self.max_source_frames is not None:
                files = files[: self.max_source_frames]
            fps = float(clip.meta.get("source_fps", self.frames_fps))
            if fps <= 0:
                raise ClipRejected(clip.clip_id, self.name, f"{folder}: source fps must be > 0, got {fps}")
            return ((i, i / fps, _LazyImage(f, clip.clip_id)) for i, f in enumerate(files)), folder
        raise ClipRejected(clip.clip_id, self.name, f"unknown clip kind {clip.kind!r} for {clip.path}")

    def run(self, clip: ClipRef, build_root: Path) -> dict[str, Any]:
        build_root = Path(build_root)
        gt = None
        if clip.kind == "synthetic":
            gt_path = Path(clip.gt_path or Path(clip.path) / "gt.npz")
            if not gt_path.is_file():
                raise ClipRejected(clip.clip_id, self.name, f"ground truth {gt_path} not found")
            gt = load_npz(gt_path)
        frames, named = self._source_frames(clip)

        out_dir = self.frames_dir(build_root, clip.clip_id)
        tmp_dir = out_dir.with_name(f".{clip.clip_id}.tmp")
        shutil.rmtree(tmp_dir, ignore_errors=True)
        tmp_dir.mkdir(parents=True)
        timestamps, source_index = [], []
        src_size = None
        try:
            for k, idx, t, payload in _sample_times(frames, self.fps):
                rgb = payload.rgb() if isinstance(payload, _LazyImage) else _to_rgb(payload)
                if rgb.ndim == 2:
                    rgb = np.repeat(rgb[..., None], 3, axis=2)
                h, w = rgb.shape[:2]
                if src_size is None:
                    src_size = (w, h)
                elif src_size != (w, h):
                    raise ClipRejected(clip.clip_id, self.name, f"{named}: frame {idx} is {w}x{h}, the first "
                                                                f"was {src_size[0]}x{src_size[1]}")
                img = fit_frame(rgb, self.width, self.height, self.fit)  # (H, W, 3)
                ok = cv2.imwrite(str(tmp_dir / f"{k:06d}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                                 [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
                if not ok:
                    raise OSError(f"could not write {tmp_dir / f'{k:06d}.jpg'}")
                timestamps.append(t)
                source_index.append(idx)
            n = len(timestamps)
            if n == 0:
                raise ClipRejected(clip.clip_id, self.name, f"{named} has no frames")
            if n < self.min_frames:
                raise ClipRejected(clip.clip_id, self.name, f"{named}: only {n} frames at {self.fps:g} fps, "
                                                            f"fewer than min_frames={self.min_frames}")
            A = pixel_affine(src_size[0], src_size[1], self.width, self.height, self.fit)
            source_index_a = np.asarray(source_index, np.int64)
            if gt is not None:
                n_gt = len(gt["timestamps"])
                if source_index_a.max() >= n_gt:
                    raise ClipRejected(clip.clip_id, self.name, f"{named} has frame {source_index_a.max()} "
                                                                f"but {clip.gt_path} only {n_gt} frames")
                gt_w, gt_h = (int(v) for v in gt["image_size"])
                # GT K is in pixels of the rendered size, which should be the video size
                A_gt = A if (gt_w, gt_h) == src_size else pixel_affine(gt_w, gt_h, self.width, self.height,
                                                                      self.fit)
                K = fit_intrinsics(gt["K"], A_gt)
                gt_index = source_index_a.copy()
            else:
                K = fit_intrinsics(intrinsics(src_size[0], src_size[1], self.hfov_deg), A)
                gt_index = np.full(n, -1, np.int64)
            k1, lens_status = self._lens(tmp_dir, n, K)
            shutil.rmtree(out_dir, ignore_errors=True)
            tmp_dir.rename(out_dir)
        except BaseException:
            shutil.rmtree(tmp_dir, ignore_errors=True)
            raise
        atomic_save_npz(
            self.output_path(build_root, clip.clip_id),
            timestamps=np.asarray(timestamps, np.float64),     # (T,)
            source_index=source_index_a,                       # (T,)
            image_size=np.array([self.width, self.height], np.int64),
            K=K.astype(np.float64),                            # (3, 3)
            gt_index=gt_index,                                 # (T,)
            source_size=np.array(src_size, np.int64),          # (2,) (w, h) of the source frames
            pixel_affine=A.astype(np.float64),                 # (2, 3) source pixel → stored pixel
            fps=np.float64(self.fps),
            lens_model=np.array(self.lens["model"]),
            lens_k1=np.float64(k1),                            # the stored frames were undistorted with it
            lens_status=np.array(lens_status),
        )
        info = {"frames": n, "source_size": f"{src_size[0]}x{src_size[1]}"}
        if self.lens["model"] != "pinhole":
            info.update(lens_k1=round(k1, 4), lens=lens_status)
        return info

    def _lens(self, frame_dir: Path, n: int, K: np.ndarray) -> tuple[float, str]:
        """k1 of the clip's lens (given or estimated), and the frames in `frame_dir` undistorted by it.
        An estimate that fails leaves the frames as they are (k1 0), and the status says why."""
        if self.lens["model"] == "pinhole":
            return 0.0, "pinhole"
        k1, status = self.lens["k1"], "given"
        names = [f"{k:06d}.jpg" for k in range(n)]
        if k1 is None:
            from mimicam.datasets.sfm import estimate_radial

            est = estimate_radial(frame_dir, names, K, (self.width, self.height), self.lens["max_frames"],
                                  self.lens["min_registered"], num_threads=self.lens["num_threads"])
            if est.k1 is None:
                return 0.0, f"k1 estimate failed, frames not undistorted: {est.reason}"
            k1 = est.k1
            status = (f"estimated ({est.n_registered}/{est.n_frames} frames registered, "
                      f"{est.reproj_error:.2f} px, {est.seconds:.1f} s)")
        for name in names:
            path = frame_dir / name
            img = undistort_image(cv2.imread(str(path), cv2.IMREAD_COLOR), K, float(k1))
            if not cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality]):
                raise OSError(f"could not write {path}")
        return float(k1), status


def ingest_frame_paths(build_root: Path, clip_id: str, n: int) -> list[Path]:
    """Paths of the n ingested frames of a clip."""
    d = Path(build_root) / "stages" / IngestStage.name / clip_id
    return [d / f"{k:06d}.jpg" for k in range(n)]


def read_ingest_frame(path: Path, clip_id: str = "?") -> np.ndarray:
    """One ingested frame as RGB (H, W, 3) uint8; a missing file is a ClipRejected naming it."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ClipRejected(clip_id, "ingest", f"ingested frame {path} is missing or unreadable; "
                                              "delete the clip's ingest cache and rebuild")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_source_frames(clip: ClipRef, source_index: np.ndarray) -> Iterator[np.ndarray]:
    """The clip's source frames (RGB, source resolution) at the ingest `source_index`, in order."""
    want = [int(i) for i in source_index]
    if any(b < a for a, b in zip(want, want[1:])):
        raise ValueError(f"{clip.path}: source_index must be non-decreasing")
    frames, named = IngestStage()._source_frames(clip)
    k, last = 0, None
    for idx, _t, payload in frames:
        while k < len(want) and want[k] == idx:
            if last is None or last[0] != idx:
                last = (idx, payload.rgb() if isinstance(payload, _LazyImage) else _to_rgb(payload))
            img = last[1]
            yield np.repeat(img[..., None], 3, axis=2) if img.ndim == 2 else img
            k += 1
        if k == len(want):
            return
    if k < len(want):
        raise ClipRejected(clip.clip_id, "perception", f"{named}: source frame {want[k]} not found "
                                                      "(the source changed since ingest?)")
