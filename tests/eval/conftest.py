"""Tiny LeRobot datasets written directly (no renderer, no builder) for the evaluation tests.

Features follow docs/interface.md §3 with random-but-style-dependent values: each style has its own
background motion, subject screen path, camera motion and shot, plus noise, so that a few training
steps already separate some styles and every metric has something to measure.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from mimicam.datasets.geometry import STYLE_NAMES

FPS = 4
REPO_ID = "mimicam/evaltest"


def _gauss_maps(centres: np.ndarray, h: int = 20, w: int = 40) -> np.ndarray:
    """(13, 2) cell centres (x, y) -> (13, h, w) Gaussian maps, σ = 1 cell."""
    yy, xx = np.mgrid[0:h, 0:w]
    d2 = (xx[None] - centres[:, 0, None, None]) ** 2 + (yy[None] - centres[:, 1, None, None]) ** 2
    return np.exp(-d2 / 2.0).astype(np.float32)


def make_clip(styles: np.ndarray, rng: np.random.Generator, random_camera: bool = False,
              with_maps: bool = False) -> dict[str, np.ndarray]:
    """Per-frame features (T, ...) of one clip whose frame t has style styles[t]."""
    T = len(styles)
    t = np.arange(T) / FPS
    s = styles.astype(np.float64)
    phase = rng.uniform(0, 2 * np.pi)
    noise = lambda *shape, k=0.01: rng.normal(0, k, shape)
    fg = np.stack([0.5 + 0.1 * np.sin((0.4 + 0.3 * s) * t + phase), 0.45 + 0.04 * s,
                   0.08 + 0.02 * s, 0.15 + 0.05 * s + 0.01 * t * (s == 1),
                   np.cos(0.6 * s + 0.2 * t * (s == 3)), np.sin(0.6 * s + 0.2 * t * (s == 3))], 1) + noise(T, 6)
    bg = np.zeros((T, 2, 8, 8))
    bg[:, 0] = (0.03 * (s - 2))[:, None, None] + noise(T, 8, 8, k=0.005)
    bg[:, 1] = (0.02 * np.cos(s))[:, None, None] + noise(T, 8, 8, k=0.005)
    bg[s == 3, 0] += np.linspace(-0.02, 0.02, 8)[None, None, :]            # orbiting: parallax
    omega = np.stack([0.02 * np.sin(t), 0.1 * (s - 2) + 0.02 * np.cos(t), 0.03 * s], 1) + noise(T, 3)
    ang = 1.2 * s + 0.1 * t
    direction = np.stack([np.cos(ang), 0.1 + 0 * t, np.sin(ang)], 1) + noise(T, 3, k=0.05)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    motion = np.concatenate([omega, direction, fg[:, 3:4]], 1)
    alpha = 0.5 * s + 0.05 * (s + 1) * t
    r = 5.0 + s
    shot = np.stack([0.2 * np.sin(0.5 * t + s), 0.05 * (s - 2), r * np.cos(alpha), r * np.sin(alpha),
                     2.0 + 0 * t], 1) + noise(T, 5, k=0.02)
    if random_camera:  # camera positions and screen positions that follow no style: random walks
        shot = np.cumsum(rng.normal(0, 0.4, (T, 5)), 0) * np.array([0.05, 0.05, 1, 1, 0.3]) + shot[:1]
    out = {"observation.fg": fg, "observation.bg_motion": bg, "action.camera_motion": motion,
           "action.camera_motion_gt": motion, "observation.shot": shot, "style": styles.reshape(T, 1),
           "frame_valid": np.ones((T, 1), bool)}
    if with_maps:
        flow_uv = np.stack([0.5 * (s - 2), 0.3 * np.cos(s)], 1)                # (T, 2) cells / frame
        start = rng.uniform([10, 5], [30, 15], size=(13, 2))
        centres = start[None] + np.cumsum(np.vstack([[0, 0], -flow_uv[1:]]), 0)[:, None, :]  # (T, 13, 2)
        out["observation.keypoint_maps"] = np.stack([_gauss_maps(c) for c in centres])
        out["observation.flow"] = np.broadcast_to(flow_uv[:, :, None, None], (T, 2, 20, 40)) + noise(T, 2, 20, 40, k=0.02)
        base = rng.integers(0, 255, (160, 320 + 4 * T, 3), dtype=np.uint8)
        out["observation.image"] = np.stack([base[:, 4 * i:4 * i + 320] for i in range(T)])
    return {k: (v.astype(np.float32) if v.dtype == np.float64 else v) for k, v in out.items()}


def write_dataset(root: Path, clips: list[dict], with_maps: bool = False) -> Path:
    """Write clips [{"clip_id", "split", "styles" (T,) ids, "random"}] as a LeRobot dataset + episodes_extra."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    F = lambda shape: {"dtype": "float32", "shape": shape, "names": None}
    feats = {"observation.fg": F((6,)), "observation.bg_motion": F((2, 8, 8)),
             "action.camera_motion": F((7,)), "action.camera_motion_gt": F((7,)), "observation.shot": F((5,)),
             "style": {"dtype": "int64", "shape": (1,), "names": None},
             "frame_valid": {"dtype": "bool", "shape": (1,), "names": None}}
    if with_maps:
        feats |= {"observation.keypoint_maps": F((13, 20, 40)), "observation.flow": F((2, 20, 40)),
                  "observation.image": {"dtype": "image", "shape": (160, 320, 3),
                                        "names": ["height", "width", "channels"]}}
    ds = LeRobotDataset.create(REPO_ID, fps=FPS, root=root, features=feats, use_videos=False)
    rng = np.random.default_rng(0)
    extra = []
    for i, c in enumerate(clips):
        styles = np.asarray(c["styles"], np.int64)
        data = make_clip(styles, rng, random_camera=c.get("random", False), with_maps=with_maps)
        names = [STYLE_NAMES[k] for k in dict.fromkeys(styles.tolist())]
        for f in range(len(styles)):
            ds.add_frame({k: v[f] for k, v in data.items()} | {"task": "+".join(names)})
        ds.save_episode()
        segs = [{"style": STYLE_NAMES[lab], "style_id": lab, "start": a, "end": b}
                for a, b, lab in _runs(styles)]
        extra.append({"episode_index": i, "clip_id": c["clip_id"], "source": "test", "split": c["split"],
                      "styles": names, "segments": segs, "fps": FPS})
    if hasattr(ds, "finalize"):
        ds.finalize()
    (root / "meta" / "episodes_extra.jsonl").write_text("".join(json.dumps(e) + "\n" for e in extra))
    return root


def _runs(labels):
    cut = [0] + [i for i in range(1, len(labels)) if labels[i] != labels[i - 1]] + [len(labels)]
    return [(int(a), int(b), int(labels[a])) for a, b in zip(cut[:-1], cut[1:])]


def clip_list(T: int = 24, per_split=(("train", 2), ("val", 2), ("test", 2)), mixed: int = 2,
              random: bool = False) -> list[dict]:
    clips = []
    for split, n in per_split:
        for s in range(5):
            for k in range(n):
                clips.append({"clip_id": f"{split}_{STYLE_NAMES[s]}_{k}", "split": split,
                              "styles": [s] * T, "random": random})
    for k in range(mixed):  # mixed test clips: two styles, 24 + 24 frames
        a, b = [(3, 4), (2, 0)][k % 2]
        clips.append({"clip_id": f"test_mixed_{k}", "split": "test", "styles": [a] * T + [b] * T})
    return clips


@pytest.fixture(scope="session", autouse=True)
def _one_thread():
    # tiny LSTMs: one thread is ~100x faster than two on a busy 2-core machine (measured)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture
def clip_maker():
    return make_clip


@pytest.fixture(scope="session")
def eval_datasets(tmp_path_factory):
    """{"main": root (single-style + mixed clips), "random": root (random camera), "maps": root (planner)}."""
    base = tmp_path_factory.mktemp("eval_data")
    return {
        "repo_id": REPO_ID,
        "main": str(write_dataset(base / "main", clip_list())),
        "random": str(write_dataset(base / "random", clip_list(mixed=0, random=True))),
        "maps": str(write_dataset(base / "maps", [
            {"clip_id": f"{sp}_{STYLE_NAMES[s]}", "split": sp, "styles": [s] * 16}
            for sp in ("train", "test") for s in (1, 3)], with_maps=True)),
    }


class StandInExtractor(nn.Module):
    """The style extractor's exported methods and shapes (docs/interface.md §4.1)."""

    def __init__(self):
        super().__init__()
        self.fg = nn.Linear(6, 64)
        self.bg = nn.Linear(128, 128)
        self.video = nn.Linear(192, 160)
        self.cls = nn.Linear(160, 5)

    @torch.jit.export
    def embed_snippets(self, fg_snippets: torch.Tensor, bg_snippets: torch.Tensor):
        return torch.tanh(self.fg(fg_snippets).mean(2)), torch.tanh(self.bg(bg_snippets).mean(2))

    @torch.jit.export
    def style_feature(self, fg_snippets: torch.Tensor, bg_snippets: torch.Tensor, snippet_mask: torch.Tensor):
        fg, bg = self.embed_snippets(fg_snippets, bg_snippets)  # (B, S, 64), (B, S, 128)
        m = snippet_mask.float().unsqueeze(-1)
        return self.video((torch.cat([fg, bg], -1) * m).sum(1) / m.sum(1).clamp(min=1.0))

    def forward(self, fg_snippets: torch.Tensor, bg_snippets: torch.Tensor, snippet_mask: torch.Tensor):
        return self.cls(self.style_feature(fg_snippets, bg_snippets, snippet_mask))


class FixedMotion(nn.Module):
    """Predictor signature; outputs a fixed (ω, v, s) (NaN for the hover test)."""

    def __init__(self, motion):
        super().__init__()
        self.register_buffer("target", torch.tensor(motion, dtype=torch.float32))

    def forward(self, style_feature, fg_embed, bg_embed, motion, motion_prev):
        dep = 0.0 * (style_feature.sum(1, keepdim=True) + fg_embed.sum(1, keepdim=True)
                     + bg_embed.sum(1, keepdim=True) + motion.sum(1, keepdim=True)
                     + motion_prev.sum(1, keepdim=True))  # (B, 1)
        return self.target.unsqueeze(0) + dep


@pytest.fixture(scope="session")
def flight_models(tmp_path_factory):
    """Exported stand-ins of the style extractor and motion predictor: {"style", "motion" (camera still,
    subject at 1/4 of the frame height), "nan" (NaN output)} .pt paths."""
    from mimicam.export.torchscript import export_model

    d = tmp_path_factory.mktemp("flight_models")
    torch.manual_seed(0)
    ex = export_model(StandInExtractor(), (torch.randn(1, 3, 8, 6), torch.randn(1, 3, 8, 128),
                                           torch.ones(1, 3, dtype=torch.bool)), d / "style.pt", {})
    args = (torch.randn(2, 160), torch.randn(2, 64), torch.randn(2, 128), torch.randn(2, 7), torch.randn(2, 7))
    # keep the camera still, the subject at 1/4 of the frame height
    mp = export_model(FixedMotion([0, 0, 0, 0, 0, 1, 0.25]), args, d / "motion.pt", {})
    nan = export_model(FixedMotion([float("nan")] * 7), args, d / "nan.pt", {})
    return {"style": str(ex), "motion": str(mp), "nan": str(nan)}
