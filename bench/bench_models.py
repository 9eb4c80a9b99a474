"""Training throughput (samples/s of forward + backward + Adamax step) and forward latency per model.

Thesis sizes for every model, random inputs of the docs/interface.md §4 shapes, measured at 2 and 1
CPU threads side by side. Usage: `python bench/bench_models.py [--seconds 2] [--threads 2 1]`.

OpenMP threads are set to wait passively (OMP_WAIT_POLICY=PASSIVE unless already set): on a shared,
loaded 2-core machine the default spinning made 2 threads 10-40x slower than 1 thread.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch starts its OpenMP pool

import torch
import torch.nn.functional as F

from mimicam.models.convlstm_planner import ConvLSTMPlanner
from mimicam.models.motion_predictor import ConstantMotionBaseline, MotionPredictor
from mimicam.models.style_extractor import StyleExtractor
from mimicam.models.viewpoint_lstm import ViewpointLSTM


def _motion(B):
    return torch.cat([torch.randn(B, 3) * 0.3, F.normalize(torch.randn(B, 3), dim=1), torch.rand(B, 1)], 1)


def batches() -> dict[str, tuple[torch.nn.Module, dict[str, torch.Tensor]]]:
    """name -> (model, batch) at the thesis sizes; batch sizes chosen per model."""
    B = 32
    vp = {"shot_past": torch.randn(B, 5, 5), "shot_desired": torch.randn(B, 5), "shot_next": torch.randn(B, 5)}
    Bp, M, N = 4, 5, 5
    pl = {"image": torch.rand(Bp, M, 3, 160, 320), "keypoint_maps": torch.rand(Bp, M, 13, 20, 40),
          "flow": torch.randn(Bp, M, 2, 20, 40), "future_keypoint_maps": torch.rand(Bp, N, 13, 20, 40),
          "future_flow": torch.randn(Bp, N, 2, 20, 40)}
    Bs, S = 8, 12  # 12 snippets of 8 frames, stride 4 = 13 s at 4 fps
    st = {"fg_snippets": torch.rand(Bs, S, 8, 6), "bg_snippets": torch.randn(Bs, S, 8, 128) * 0.02,
          "snippet_mask": torch.ones(Bs, S, dtype=torch.bool), "style": torch.arange(Bs) % 5}
    mp = {"style_feature": torch.randn(B, 160), "fg_embed": torch.randn(B, 64), "bg_embed": torch.randn(B, 128),
          "motion_prev": _motion(B), "motion": _motion(B), "motion_next": _motion(B),
          "style_fg_embed": torch.randn(B, 64), "style_bg_embed": torch.randn(B, 128),
          "style_motion_prev": _motion(B), "style_motion": _motion(B), "style_motion_next": _motion(B)}
    return {
        "viewpoint_lstm": (ViewpointLSTM(), vp),
        "convlstm_planner": (ConvLSTMPlanner(n_input=M, n_output=N), pl),
        "style (FG+BG+Att)": (StyleExtractor(), st),
        "style_fg_only": (StyleExtractor(use_bg=False, use_attention=False, video_hidden=160), st),
        "motion_predictor": (MotionPredictor(), mp),
        "motion_predictor_duan": (MotionPredictor(loss="duan"), mp),
        "constant_motion": (ConstantMotionBaseline(), mp),
    }


def _timed(fn, seconds: float, min_iters: int = 3) -> float:
    """Seconds per call (median-free mean after one warm-up call)."""
    fn()
    n, t0 = 0, time.perf_counter()
    while n < min_iters or time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return (time.perf_counter() - t0) / n


def bench(model: torch.nn.Module, batch: dict[str, torch.Tensor], seconds: float) -> tuple[float, float]:
    """(training samples/s, forward latency ms at batch size 1)."""
    B = next(iter(batch.values())).shape[0]
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adamax(params, lr=1e-3) if params else None

    def step():
        loss, _ = model.compute_loss(batch)
        if opt is not None:
            opt.zero_grad()
            loss.backward()
            opt.step()

    model.train()
    sps = B / _timed(step, seconds)
    one = tuple(t[:1] for t in model.forward_inputs(batch))
    model.eval()
    with torch.no_grad():
        lat = _timed(lambda: model(*one), seconds / 2, min_iters=5) * 1e3
    return sps, lat


def normalization_speed(windows: int = 64, seconds: float = 2.0) -> tuple[float, float]:
    """Seconds for the planner's RGB statistics of `windows` M=5 windows (160x320): channels moved last
    and copied into float64 rows (the former `Moments.update`) vs summed along the channel dim."""
    from mimicam.models.layers import Moments

    img = torch.rand(windows, 5, 3, 160, 320)

    def rows():
        x = img.movedim(-3, -1).reshape(-1, 3).double()
        x = x[torch.isfinite(x).all(dim=1)]
        return x.sum(0), (x * x).sum(0), x.abs().amax(0)

    return _timed(rows, seconds, min_iters=2), _timed(lambda: Moments(3).update(img, dim=-3), seconds, min_iters=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="time budget per measurement")
    ap.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    args = ap.parse_args()
    torch.manual_seed(0)
    load0 = os.getloadavg()
    results: dict[str, dict[int, tuple[float, float]]] = {}
    for name, (model, batch) in batches().items():
        results[name] = {}
        for th in args.threads:
            torch.set_num_threads(th)
            results[name][th] = bench(model, batch, args.seconds)
    print(f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}, load average before: {load0}, "
          f"after: {os.getloadavg()}, torch {torch.__version__}")
    cols = " | ".join(f"train samples/s @{t}t | fwd ms (B=1) @{t}t" for t in args.threads)
    print(f"| model | params | {cols} | speed-up {args.threads[0]}t/{args.threads[-1]}t |")
    print("|" + " --- |" * (3 + 2 * len(args.threads)))
    models = batches()
    for name, per in results.items():
        n = sum(p.numel() for p in models[name][0].parameters())
        vals = " | ".join(f"{per[t][0]:.1f} | {per[t][1]:.2f}" for t in args.threads)
        ratio = per[args.threads[0]][0] / per[args.threads[-1]][0]
        print(f"| {name} | {n} | {vals} | {ratio:.2f} |")
    old, new = normalization_speed(seconds=args.seconds)
    print(f"planner normalisation statistics, 64 windows: rows in float64 {old * 1e3:.0f} ms, Moments along the "
          f"channel dim {new * 1e3:.0f} ms, ratio {old / new:.1f}x (the training loop now also reads each frame "
          f"once, PlannerData.normalization_batches)")


if __name__ == "__main__":
    main()
