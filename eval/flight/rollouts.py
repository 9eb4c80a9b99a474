"""DAgger rollouts (issue #17): the learned one-shot policy flies new scenes, and every state it visits
is labelled with a motion of the style's scripted camera in the same scene (`mimicam-eval task=rollouts`).

Along the scripted flight the motion predictor is accurate one step at a time; in closed loop it drifts
into states its training clips never show (a hovering start, an orbit too wide). The episodes are a
LeRobot dataset like the builder's (the keys the motion stage reads) plus
`action.camera_motion_expert`, the label of each state: `MotionData` takes it as the target in place
of the next motion. Retrain with `mimicam-train recipe=motion recipe.data.extra_roots=[<out_root>]`
(the rollouts as extra content clips; the demos stay the dataset's own clips).

`horizon` 0 (the demo's DAgger): the label is the scripted camera's own next motion at that time, what
the `expert-labels` yardstick flies, and the state's current motion is the a_t the predictor was given
onboard: the predictor learns to produce the style's motion from the states its own motion leads to.
Two rounds of these raised style success from 0.33 to 0.50 on 24 flight demos (README).

Mixed rollouts (`mixed`, as the flight's mixed demos): the policy is shown a mixed demo and its style
feature switches at the demo's segment; the flight is written as one single-style episode per segment of
the scene's scripted camera, each later segment with the 7 states before it as history (not labelled).
Those episodes start where the previous style left the drone (content of another style's start), the
state a mixed demo's second style begins from, which single-style rollouts never show.

`horizon` N ≥ 1: the label rejoins the scripted path. Drone at p_j, R_j; the scripted camera at p*, R*
N decisions later: ω = log(R_jᵀ R*) / (N Δt) and v = R_jᵀ (p* - p_j) / |·| in the drone's camera frame
(what the onboard chain applies from its current pose, docs/interface.md §3), s = the subject's screen
height seen from the scripted camera at the next decision; |ω| capped at the scripted camera's largest
rate in that flight. One step asks for the whole offset at once: on the first rollouts (4 per style)
that made the targets 10-30x the dataset's step-to-step change and the retrained predictor's validation
loss tripled (0.33 -> 1.01); 4 steps gave 0.74, 8 steps 0.52; one round did not raise style success.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from mimicam.core.jsonio import atomic_write_json
from mimicam.datasets.geometry import STYLE_IDS, STYLE_NAMES
from mimicam.datasets.labels import camera_motion_labels
from mimicam.datasets.windows import EXPERT_KEY
from mimicam.datasets.write import write_episodes_extra
from mimicam.eval.flight.fly import decision_stride, fly, make_policy
from mimicam.eval.flight.models import resolve_models
from mimicam.eval.flight.parallel import map_jobs
from mimicam.eval.flight.scene import demo_and_flight, demo_segments_gt, scene_spec
from mimicam.eval.flight.sim import FlightError, FlightRecord
from mimicam.eval.flight.teacher import orbit_rate, segment_style, teacher_labels
from mimicam.models.style_extractor import SNIPPET_LENGTH

#: what flies the rollouts: a learned policy, or the onboard chain on the scripted camera's own labels
#: (`expert-labels`: the states the chain itself reaches, labelled as they are flown; DAgger's β = 1 round)
ROLLOUT_POLICIES = ("proposed", "duan", "expert-labels")

#: what labels a visited state: the scripted camera's path (`horizon`) or the style re-planned from it
LABELS = ("scripted", "teacher")

#: seeds of rollout scenes start here (× 1000 + the run seed): never the flight evaluation's scenes
SEED_OFFSET = 500


def rollout_features() -> dict[str, dict[str, Any]]:
    """The LeRobot features of a rollout dataset (the builder's names and shapes, docs/interface.md §3)."""
    f32 = "float32"
    return {
        "observation.bg_motion": {"dtype": f32, "shape": (2, 8, 8), "names": None},
        "observation.fg": {"dtype": f32, "shape": (6,), "names": None},
        "action.camera_motion": {"dtype": f32, "shape": (7,), "names": None},
        EXPERT_KEY: {"dtype": f32, "shape": (7,), "names": None},
        "style": {"dtype": "int64", "shape": (1,), "names": None},
        "frame_valid": {"dtype": "bool", "shape": (1,), "names": None},
    }


def _labels_at(positions: np.ndarray, R: np.ndarray, box_h: np.ndarray, frames: np.ndarray, dt: float,
               image_h: float) -> np.ndarray:
    """Camera-motion labels (D, 7) of a flight at its decision frames (central differences, GT box heights)."""
    return camera_motion_labels(R[frames], positions[frames], np.arange(len(frames)) * dt, box_h[frames], image_h)


def relabel(flown: FlightRecord, expert: FlightRecord, stride: int, fps: float, image_h: float,
            horizon: int = 1) -> dict[str, np.ndarray]:
    """The rollout's per-decision arrays: flown motion `action.camera_motion` (D, 7) and the corrective
    label `action.camera_motion_expert` (D, 7; NaN where no scripted pose is `horizon` decisions ahead):
    rotation and direction towards the scripted camera's pose `horizon` decisions later (rates over that
    time: the path is rejoined in `horizon` steps, not in one jump), size = the scripted camera's at the
    next decision. `horizon` 0: the label is the scripted camera's own next motion at that time (what the
    `expert-labels` yardstick flies), and `action.camera_motion` the a_t the predictor was given onboard."""
    dt = stride / fps
    frames = np.asarray(flown.sampled, int)
    P, R, H = np.asarray(flown.positions, float), np.asarray(flown.R_c2w, float), np.asarray(flown.box_h, float)
    Pe, Re, He = np.asarray(expert.positions, float), np.asarray(expert.R_c2w, float), np.asarray(expert.box_h, float)
    flown_motion = _labels_at(P, R, H, frames, dt, image_h)
    expert_motion = _labels_at(Pe, Re, He, frames, dt, image_h)
    if int(horizon) == 0:  # the scripted camera's own next motion; a_t as the predictor was given it
        fed = np.asarray(flown.motion_in, float).reshape(-1, 7) if len(flown.motion_in) == len(frames) \
            else np.full((len(frames), 7), np.nan)
        current = np.where(np.isfinite(fed).all(1, keepdims=True), fed, flown_motion)
        target = np.full((len(frames), 7), np.nan)
        target[:-1] = expert_motion[1:]
        return {"action.camera_motion": current, EXPERT_KEY: target}
    w_cap = float(np.max(np.linalg.norm(expert_motion[:, :3], axis=1)))
    target = np.full((len(frames), 7), np.nan)
    for j, k in enumerate(frames):
        n = k + stride * int(horizon)
        if n >= len(Pe):
            continue
        s_next = He[k + stride]
        lab = camera_motion_labels(np.stack([R[k], Re[n]]), np.stack([P[k], Pe[n]]), np.array([0.0, horizon * dt]),
                                   np.array([s_next, s_next]), image_h)[0]  # in the drone's frame at k
        w = np.linalg.norm(lab[:3])
        if w > w_cap:
            lab[:3] *= w_cap / w
        target[j] = lab
    return {"action.camera_motion": flown_motion, EXPERT_KEY: target}


def rollout_episode(scene, demo_scene, models: dict, policy: str, stride: int, perception: dict | None,
                    onboard: dict | None, horizon: int = 1, raw: Path | None = None, labels: str = "scripted"
                    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fly `policy` in `scene` shown `demo_scene`'s demo; (per-decision arrays, summary). `raw`: an .npz
    to keep both flights' poses and box heights in (relabelling without flying again). `labels`
    "scripted": the scripted camera's (`relabel`, `horizon`); "teacher": the style re-planned from each
    flown state (eval/flight/teacher.py), with the a_t the predictor was given onboard."""
    dt = stride / scene.fps
    demo_rec = fly(demo_scene, None, stride, perception, keep_frames=False)
    expert_rec = fly(scene, None, stride, perception, keep_frames=False, features=False)  # labels only
    pol = make_policy(policy, scene, demo_rec, models, dt, demo_segments_gt(demo_scene, stride), {}, {}, onboard,
                      expert_rec)
    rec = fly(scene, pol, stride, perception, keep_frames=False)
    arrays = relabel(rec, expert_rec, stride, scene.fps, scene.size[1], 0 if labels == "teacher" else horizon)
    if labels == "teacher":
        arrays[EXPERT_KEY] = teacher_labels(scene, np.asarray(rec.positions), np.asarray(rec.R_c2w), rec.sampled,
                                            stride, orbit_rate(demo_scene), seed=scene.seed)
    if raw is not None:
        raw.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(raw, **{f"{who}_{k}": np.asarray(getattr(r, k)) for who, r in (("flown", rec),
                                    ("expert", expert_rec)) for k in ("positions", "R_c2w", "box_h", "sampled")},
                            fg=np.asarray(rec.fg), bg_motion=np.asarray(rec.bg_motion),
                            motion_in=np.asarray(rec.motion_in, float).reshape(-1, 7))
    D = len(rec.sampled)
    data = {"observation.fg": np.asarray(rec.fg, np.float32),
            "observation.bg_motion": np.asarray(rec.bg_motion, np.float32),
            "style": segment_styles(scene, rec.sampled),
            "frame_valid": np.isfinite(arrays[EXPERT_KEY]).all(1) & np.isfinite(arrays["action.camera_motion"]).all(1)}
    data |= {k: np.nan_to_num(v, nan=0.0).astype(np.float32) for k, v in arrays.items()}
    off = np.linalg.norm(np.asarray(rec.positions)[rec.sampled] - np.asarray(expert_rec.positions)[rec.sampled], axis=1)
    summary = {"decisions": D, "valid": int(data["frame_valid"].sum()), "mean_offset_m": float(off.mean()),
               "final_offset_m": float(off[-1])}
    return data, summary


def segment_styles(scene, sampled: Sequence[int]) -> np.ndarray:
    """Style id (D,) of each decision frame: that of the scripted camera's segment holding it."""
    return np.array([STYLE_IDS[segment_style(scene, int(k))] for k in sampled], np.int64)


def split_by_style(data: dict[str, np.ndarray], history: int = SNIPPET_LENGTH - 1) -> list[dict[str, np.ndarray]]:
    """A rollout's arrays (D, ...) cut into single-style runs; each run after the first keeps `history`
    states before it, marked not valid (`frame_valid` False, their labels another style's)."""
    style = data["style"]
    cuts = [0] + [j for j in range(1, len(style)) if style[j] != style[j - 1]] + [len(style)]
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        h = min(a, int(history))
        part = {k: v[a - h:b].copy() for k, v in data.items()}
        part["style"][:] = style[a]
        part["frame_valid"][:h] = False
        out.append(part)
    return out


def _rollout_job(job: tuple[int, tuple[str, ...], int], ctx: dict[str, Any]):
    """Rollout `job` = (n, styles, i) of `run`: [(clip id, style, per-decision arrays)], summary; a mixed
    rollout gives one single-style episode per segment (`split_by_style`)."""
    n, styles, i = job
    base = ctx["seed"] * 1000 + SEED_OFFSET + 2 * n
    name = "+".join(styles)
    clip_id = f"rollout_{name}_{ctx['seed']}_{i}"
    try:
        demo_scene, scene = demo_and_flight(styles, base, ctx["seconds"], ctx["mixed_seconds"], ctx["width"],
                                            ctx["height"], ctx["fps"], ctx["spec"], 1.4, f"rollout {name} {i}",
                                            f"rollout demo {name} {i}")
    except FlightError as e:  # a scene the scripted camera cannot fly: reported and skipped
        return [], clip_id, {"skipped": str(e)}
    data, summ = rollout_episode(scene, demo_scene, ctx["models"], ctx["policy"], ctx["stride"], ctx["perception"],
                                 ctx["onboard"], ctx["horizon"], raw=Path(ctx["raw_dir"]) / f"{clip_id}.npz",
                                 labels=ctx["labels"])
    parts = split_by_style(data) if len(styles) > 1 else [data]
    eps = [(clip_id if len(parts) == 1 else f"{clip_id}_seg{k}", str(STYLE_NAMES[int(p["style"][0])]), p)
           for k, p in enumerate(parts)]
    return eps, clip_id, summ


def write_rollouts(out_root: Path, episodes: list[tuple[str, str, dict[str, np.ndarray]]], fps: int,
                   repo_id: str) -> None:
    """Write (clip_id, style, arrays) episodes as a LeRobot dataset at `out_root` (temporary folder, then
    swapped in: a killed run leaves the old dataset)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from mimicam.datasets.write import _swap_in

    out_root = Path(out_root)
    out_root.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_root.with_name(f".{out_root.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    feats = rollout_features()
    ds = LeRobotDataset.create(repo_id, fps, root=tmp, features=feats, use_videos=False)
    extras = []
    try:
        for i, (clip_id, style, data) in enumerate(episodes):
            for t in range(len(data["style"])):
                ds.add_frame({k: (data[k][t].reshape(feats[k]["shape"])) for k in feats} | {"task": style})
            ds.save_episode()
            extras.append({"episode_index": i, "clip_id": clip_id, "source": "rollout", "split": "train",
                           "styles": [style], "segments": [], "fps": fps, "keep": True, "kind": "rollout",
                           "pose_source": "gt"})
        ds.finalize()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    write_episodes_extra(tmp, extras)
    _swap_in(tmp, out_root)


def run(*, run_dir: str | Path, log=None, dataset: dict | None = None, size=None, ckpt_root: str | None = None,
        out_root: str | None = None, styles: Sequence[str] | None = None, per_style: int = 4,
        mixed: Sequence[Sequence[str]] | None = (), mixed_seconds: float = 4.0,
        policy: str = "proposed", style_ckpt: str | None = None, motion_ckpt: str | None = None,
        seconds: float = 6.0, width: int = 160, height: int = 120, fps: float = 12.0, dataset_fps: float = 4.0,
        seed: int = 0, perception: dict | None = None, onboard: dict | None = None, horizon: int = 4,
        labels: str = "scripted", repo_id: str = "mimicam/rollouts", progress: bool = True, workers: int = 1,
        scene: dict | None = None) -> dict[str, Any]:
    """Task `rollouts`: fly `policy` in `per_style` new scenes per style and write the labelled rollouts
    to `out_root` (default `<run>/rollouts/lerobot`); returns the summary (also `rollouts/metrics.json`).
    `mixed`: style combinations flown `per_style` times each as well (mixed demos, one episode per segment).
    `styles`, `mixed`, `perception`, `onboard` None: those of configs/eval/flight.yaml; `workers` > 1: rollouts
    flown in that many processes (eval/flight/parallel.py), the same episodes; `scene`: as the flight task's."""
    from omegaconf import OmegaConf

    from mimicam.eval.flight.task import FLIGHT_CONFIG

    flight = OmegaConf.load(FLIGHT_CONFIG)  # what the flight task flies, for what is not given
    styles = list(styles) if styles else list(flight.styles)
    mixed = [list(m) for m in (flight.mixed if mixed is None else mixed)]
    perception = OmegaConf.to_container(flight.perception) if perception is None else perception
    onboard = OmegaConf.to_container(flight.onboard) if onboard is None else onboard
    run_dir = Path(run_dir)
    out_dir = run_dir / "rollouts"
    out_dir.mkdir(parents=True, exist_ok=True)
    stride = decision_stride(fps, dataset_fps)
    if labels not in LABELS:
        raise FlightError(f"rollouts: labels must be one of {LABELS}, got {labels!r}")
    if policy not in ROLLOUT_POLICIES:
        raise FlightError(f"rollouts fly one of {', '.join(ROLLOUT_POLICIES)}, not {policy!r}")
    models: dict[str, Any] = {}  # expert-labels: the chain on the scripted labels, no model
    if policy != "expert-labels":
        models = resolve_models(style_ckpt, motion_ckpt if policy == "proposed" else None,
                                motion_ckpt if policy == "duan" else None, ckpt_root=ckpt_root,
                                export_dir=out_dir / "export", dataset=dataset, policies=(policy,))
        if not isinstance(models.get(policy), tuple):
            raise FlightError(f"no {policy} policy to roll out: {models.get(policy)}")
    ctx = {"seed": seed, "seconds": seconds, "width": width, "height": height, "fps": fps, "spec": scene_spec(scene),
           "models": models, "policy": policy, "stride": stride, "perception": perception, "onboard": onboard,
           "horizon": horizon, "labels": labels, "raw_dir": str(out_dir / "raw"), "mixed_seconds": mixed_seconds}
    kinds = [(s,) for s in styles] + [tuple(m) for m in mixed]
    jobs = [(n, k, i) for n, (k, i) in enumerate((k, i) for k in kinds for i in range(int(per_style)))]
    episodes, summaries = [], {}
    skipped = {}
    for eps, clip_id, summ in map_jobs(partial(_rollout_job, ctx=ctx), jobs, workers, "rollouts", progress):
        if "skipped" in summ:
            skipped[clip_id] = summ["skipped"]
            print(f"[rollouts] skipped {clip_id}: {summ['skipped']}")
            continue
        episodes.extend(eps)
        summaries[clip_id] = summ
    if not episodes:
        raise FlightError(f"no rollout could be flown: {skipped}")
    root = Path(out_root) if out_root else out_dir / "lerobot"
    write_rollouts(root, episodes, int(round(dataset_fps)), repo_id)
    out = {"root": str(root), "episodes": len(episodes), "flights": len(jobs), "policy": policy, "models": list(models.get(policy, ())),
           "decisions": int(sum(s["decisions"] for s in summaries.values())),
           "mean_offset_m": float(np.mean([s["mean_offset_m"] for s in summaries.values()])),
           "clips": summaries, "skipped": skipped}
    atomic_write_json(out_dir / "metrics.json", out)
    print(f"[rollouts] {len(episodes)} episodes, {out['decisions']} labelled states, mean offset from the "
          f"scripted camera {out['mean_offset_m']:.2f} m -> {root}")
    return out
