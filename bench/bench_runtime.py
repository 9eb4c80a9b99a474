"""Onboard runtime latency on 1 CPU thread: exported models (TorchScript vs eager), min-snap solve,
essential matrix from a flow map, and the full one-shot decision step excluding perception.

    .venv/bin/python bench/bench_runtime.py [--reps 200]

Models come from mimicam.models with their default sizes and random weights (latency does not depend
on the weights); a model that is not importable is skipped with a message.
"""

from __future__ import annotations

import argparse
import importlib
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mimicam.export.runtime.camera_motion import screen_height
from mimicam.export.runtime.essential import motion_from_flow
from mimicam.export.runtime.minsnap import MinSnapPlanner, solve_minsnap
from mimicam.export.runtime.policy import Observation, OneShotPolicy
from mimicam.export.torchscript import export_model


def timeit(fn, reps: int, warmup: int = 5) -> np.ndarray:
    for _ in range(warmup):
        fn()
    out = np.empty(reps)
    for i in range(reps):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return out * 1e3  # ms


def model_cases():
    """(name, module, class, inputs with batch 1 as onboard, method to time)."""
    demo_snippets = 11  # a 12 s demo at 4 fps, snippets of 8 frames with stride 4
    return [
        ("viewpoint_lstm", "ViewpointLSTM", (torch.randn(1, 5, 5), torch.randn(1, 5)), "forward"),
        ("convlstm_planner", "ConvLSTMPlanner", (torch.rand(1, 5, 3, 160, 320), torch.rand(1, 5, 13, 20, 40),
                                                 torch.randn(1, 5, 2, 20, 40)), "forward"),
        ("style_extractor", "StyleExtractor", (torch.randn(1, demo_snippets, 8, 6),
                                               torch.randn(1, demo_snippets, 8, 128),
                                               torch.ones(1, demo_snippets, dtype=torch.bool)), "forward"),
        ("style_extractor", "StyleExtractor", (torch.randn(1, 1, 8, 6), torch.randn(1, 1, 8, 128)), "embed_snippets"),
        # as configs/model/motion_predictor.yaml trains it: reading the demo's motion (a sixth input)
        ("motion_predictor", "MotionPredictor", (torch.randn(1, 160), torch.randn(1, 64), torch.randn(1, 128),
                                                 torch.randn(1, 7), torch.randn(1, 7), torch.randn(1, 7)), "forward"),
    ]


#: models built as their configs/model/<name>.yaml builds them (the others with their constructor defaults):
#: the motion predictor's default config reads the demo's motion, which its constructor does not
FROM_CONFIG = {"motion_predictor": "motion_predictor"}
MODEL_CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "model"


def build(module: str, cls: str) -> torch.nn.Module:
    if module in FROM_CONFIG:
        from omegaconf import OmegaConf

        from mimicam.core.checkpoint import build_model

        return build_model(OmegaConf.to_container(OmegaConf.load(MODEL_CONFIGS / f"{FROM_CONFIG[module]}.yaml")))
    return getattr(importlib.import_module(f"mimicam.models.{module}"), cls)()


def bench_models(reps: int, out_dir: Path) -> dict[str, Path]:
    print(f"{'model':<34}{'eager ms':>10}{'script ms':>11}{'eager/script':>14}")
    exported: dict[str, Path] = {}
    for module, cls, inputs, method in model_cases():
        try:
            model = build(module, cls).eval()
        except (ImportError, AttributeError) as e:
            print(f"{module}.{cls}: skipped ({e})")
            continue
        path = exported.get(module)
        if path is None:
            full = inputs if method == "forward" else None
            if full is None:  # export needs forward inputs; the style extractor's demo batch
                full = next(c[2] for c in model_cases() if c[0] == module and c[3] == "forward")
            path = export_model(model, full, out_dir / f"{module}.pt", {"config": {"recipe": module}})
            exported[module] = path
        scripted = torch.jit.load(str(path))
        e_fn, s_fn = getattr(model, method), getattr(scripted, method)
        with torch.no_grad():
            te = np.median(timeit(lambda f=e_fn, x=inputs: f(*x), reps))
            ts = np.median(timeit(lambda f=s_fn, x=inputs: f(*x), reps))
        print(f"{module + '.' + method:<34}{te:>10.3f}{ts:>11.3f}{te / ts:>14.2f}")
    return exported


def bench_minsnap(reps: int) -> None:
    planner = MinSnapPlanner()
    one = np.array([[0, 0, 1.5, 0], [0.3, 0.1, 1.5, 0.05]])
    five = np.cumsum(np.random.default_rng(0).normal(scale=0.8, size=(6, 4)), axis=0)
    T5 = np.full(5, 1.5)
    t1 = timeit(lambda: solve_minsnap(one, np.array([0.25])), reps)
    t5 = timeit(lambda: solve_minsnap(five, T5), reps)
    tp = timeit(lambda: planner.plan(one, durations=np.array([0.25]), end_vel=np.array([1.2, 0.4, 0, 0.2])), reps)
    print(f"min-snap KKT solve, 1 segment:              median {np.median(t1):.3f} ms")
    print(f"min-snap KKT solve, 5 segments:             median {np.median(t5):.3f} ms")
    print(f"min-snap plan (solve + feasibility checks): median {np.median(tp):.3f} ms")


def bench_essential(reps: int) -> None:
    from mimicam.datasets.geometry import intrinsics

    K = intrinsics(640, 480, 70.0)
    rng = np.random.default_rng(0)
    # flow of a random depth field under a small forward motion + yaw (cells per interval)
    u = (np.arange(40) + 0.5) * 16
    v = (np.arange(20) + 0.5) * 24
    uu, vv = np.meshgrid(u, v)
    X = np.stack([uu, vv, np.ones_like(uu)], -1) @ np.linalg.inv(K).T * rng.uniform(4, 15, (20, 40, 1))
    c = np.array([0.1, 0.0, 0.3])
    x1 = X - c
    uv1 = x1[..., :2] / x1[..., 2:] * K[0, 0] + K[:2, 2]
    flow = np.stack([(uv1[..., 0] - uu) / 16, (uv1[..., 1] - vv) / 24]).astype(np.float32)
    t = timeit(lambda: motion_from_flow(flow, K, (640, 480)), max(5, reps // 10), warmup=1)
    print(f"essential matrix from a flow map (800 pts): median {np.median(t):.2f} ms")


def bench_step(reps: int, exported: dict[str, Path]) -> None:
    from mimicam.datasets.geometry import intrinsics, look_at

    if "style_extractor" not in exported or "motion_predictor" not in exported:
        print("decision step: skipped (style extractor or motion predictor not importable)")
        return
    K = intrinsics(640, 480, 70.0)
    policy = OneShotPolicy(exported["style_extractor"], exported["motion_predictor"], K, (640, 480))
    rng = np.random.default_rng(0)
    policy.set_demo(rng.normal(size=(11, 8, 6)), rng.normal(size=(11, 8, 128)))
    policy.set_demo_motion(np.array([0, 0.3, 0, 1, 0, 0, 0.2]))  # the demo's motion at this progress
    subject = np.array([8.0, 0.0, 0.9])
    p = np.array([0.0, 0.0, 1.5])
    R = look_at(p, subject)
    h = K[1, 1] * 1.8 / 8.0
    obs = Observation(rng.normal(size=(8, 6)).astype(np.float32), rng.normal(size=(8, 128)).astype(np.float32),
                      p, R, bbox_xywh=np.array([320 - 0.2 * h, 240 - h / 2, 0.4 * h, h]),
                      velocity=np.array([0.5, 0, 0]), motion=np.array([0, 0.05, 0, 0, 0, 1, screen_height(5, K[1, 1], 480)]))
    parts = {"subject": [], "network": [], "planning": [], "gimbal": [], "total": []}
    for i in range(reps + 5):
        cmd = policy.step(obs)
        if i >= 5:
            for k, values in parts.items():
                values.append(cmd.timings_ms[k])
    total = np.array(parts["total"])
    print(f"decision step (real exported models, perception excluded), status {cmd.status}:")
    print("  " + "  ".join(f"{k} {np.median(v):.3f}" for k, v in parts.items()) + "  (median ms)")
    print(f"  total p95 {np.percentile(total, 95):.3f} ms, max {total.max():.3f} ms; target <= 20 ms: "
          f"{'met' if np.median(total) <= 20 else 'NOT met'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, reps {args.reps}")
    with tempfile.TemporaryDirectory() as tmp:
        exported = bench_models(args.reps, Path(tmp))
        bench_minsnap(args.reps)
        bench_essential(args.reps)
        bench_step(args.reps, exported)


if __name__ == "__main__":
    main()
