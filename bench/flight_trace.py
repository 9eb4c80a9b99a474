"""One flight demo of `mimicam-eval task=flight`, flown again by one policy and printed decision by decision:
where the drone is relative to the subject, how fast it moves away from it, the motion the predictor was
given and what it asked for, next to the demo's motion at the same progress, then the style verdict.

    .venv/bin/python bench/flight_trace.py --export <run>/flight/export --demo 4 --policy dagger \
        [--styles super-dolly] [--onboard size_target=ratio ...] [--segments found --style-ckpt <ckpt>]

`--demo` is the flight task's demo index (its job order: the styles, then the mixed combinations, then the
next repeat; the `make demo` flight has 7 per repeat), `--styles` that demo's styles joined by `+`; the scenes
are those of `--seed` (the task's `seed`) at the demo's 320x240. `--export` holds the exported models of a
flight run (`style_extractor.pt`, `motion_<policy>.pt`); `expert-labels` needs none. Mixed demos switch at
the demo's labelled segments unless `--segments found` (then the style extractor checkpoint segments them,
as the task does). What session 44 read the closed-loop failures from (README, issue 17).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from mimicam.datasets.synthetic.styles import subject_ref
from mimicam.eval.flight.fly import decision_stride, fly, make_policy
from mimicam.eval.flight.scene import demo_and_flight, demo_segments_gt, scene_spec
from mimicam.eval.flight.score import imitation, judged_segments
from mimicam.eval.flight.task import segment_demo

FLIGHT_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "eval" / "flight.yaml"


def _value(text: str):
    """An --onboard value as YAML reads it (numbers, true/false, strings)."""
    return OmegaConf.create({"v": text})["v"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--export", type=Path, help="a flight run's export folder (style_extractor.pt, motion_<policy>.pt)")
    ap.add_argument("--demo", type=int, default=0, help="the flight task's demo index")
    ap.add_argument("--styles", default="fly-by", help="the demo's styles, joined by +")
    ap.add_argument("--policy", default="dagger")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--size", type=int, nargs=2, default=(320, 240))
    ap.add_argument("--onboard", nargs="*", default=[], help="key=value overrides of configs/eval/flight.yaml onboard")
    ap.add_argument("--segments", choices=("gt", "found"), default="gt")
    ap.add_argument("--style-ckpt", help="style extractor checkpoint (--segments found)")
    args = ap.parse_args()

    cfg = OmegaConf.load(FLIGHT_CONFIG)
    onboard = OmegaConf.to_container(cfg.onboard)
    for kv in args.onboard:
        key, _, val = kv.partition("=")
        onboard[key] = _value(val)
    perception = OmegaConf.to_container(cfg.perception)
    styles, (W, H), fps = args.styles.split("+"), args.size, 12.0
    stride = decision_stride(fps, 4.0)
    # the flight task's scenes of that demo (eval/flight/task.py `_fly_demo`)
    demo_scene, scene = demo_and_flight(styles, args.seed * 1000 + 2 * args.demo, args.seconds, float(cfg.mixed_seconds),
                                        W, H, fps, scene_spec({}), cfg.subject_speed_max, "flight", "demo")
    demo_rec = fly(demo_scene, None, stride, perception, keep_frames=False)
    segs = demo_segments_gt(demo_scene, stride)
    if len(styles) > 1 and args.segments == "found":
        if not args.style_ckpt:
            ap.error("--segments found needs --style-ckpt")
        found = segment_demo(args.style_ckpt, demo_rec, styles)
        print(f"segments: labelled {segs}, found {found['segments']} ({'+'.join(found['labels'])})")
        segs = found["segments"]
    models = {}
    if args.export is not None:
        models[args.policy] = (str(args.export / "style_extractor.pt"), str(args.export / f"motion_{args.policy}.pt"))
    expert = fly(scene, None, stride, perception, keep_frames=False, features=False) \
        if args.policy == "expert-labels" else None
    pol = make_policy(args.policy, scene, demo_rec, models, stride / fps, segs,
                      OmegaConf.to_container(cfg.follow), OmegaConf.to_container(cfg.best_view), onboard, expert)
    asked: list[np.ndarray] = []  # the motion each decision asked for
    if pol is not None:
        step = pol.step

        def recorded(obs, extras=None):
            cmd = step(obs, extras)
            asked.append(np.asarray(cmd.motion, float))
            return cmd

        pol.step = recorded
    rec = fly(scene, pol, stride, perception, keep_frames=False)

    ref = subject_ref(scene.motion)
    P = np.asarray(rec.positions)
    rel = P - ref.smooth[:len(P)]
    az = np.degrees(np.unwrap(np.arctan2(rel[:, 1], rel[:, 0])))
    vel = np.gradient(P, 1.0 / fps, axis=0)
    demo_motion = getattr(pol, "motion", None)
    if demo_motion is None:
        demo_motion = getattr(pol, "labels", None)
    print(f"segments: demo {demo_scene.expert.segments}, flight {scene.expert.segments}")
    print("frame  azimuth°  dist m  speed  away m/s  subject m/s | a_t given (ω; direction; s) | asked s | "
          "demo (ω; direction; expert-labels: the labels flown)")
    for j, k in enumerate(rec.sampled):
        u = rel[k, :2] / max(float(np.linalg.norm(rel[k, :2])), 1e-9)
        given = rec.motion_in[j] if j < len(rec.motion_in) else np.full(7, np.nan)
        out = asked[j] if j < len(asked) else np.full(7, np.nan)
        dm = demo_motion[min(j, len(demo_motion) - 1)] if demo_motion is not None else np.full(7, np.nan)
        print(f"{k:5d} {az[k]:9.1f} {np.hypot(*rel[k, :2]):7.2f} {np.linalg.norm(vel[k]):6.2f} {vel[k, :2] @ u:+9.2f} "
              f"{ref.speed[k]:12.2f} | {np.round(given[:3], 2)} {np.round(given[3:6], 2)} {given[6]:.3f} | {out[6]:.3f} | "
              f"{np.round(dm[:3], 2)} {np.round(dm[3:6], 2)}")
    labelled = scene if args.policy in ("expert", "expert-labels") else demo_scene
    judged = judged_segments(labelled.expert.segments, labelled.n_frames, len(rec.positions))
    result = imitation(rec, demo_rec, scene, demo_scene, judged, scene.size)
    print(json.dumps({k: result[k] for k in ("style_success", "style_segments", "path_error", "lost_vs_demo")},
                     default=float, indent=1))


if __name__ == "__main__":
    main()
