"""`make demo` / `mimicam-demo`: the whole pipeline on synthetic data, one report folder at the end.

render clips → build LeRobot datasets (SfM labels) → train the pipeline's models and every run the
evaluation needs (ablations, seeds, held-out styles, M/N choices, random-camera viewpoint: the RunSpec
list `mimicam.eval.runs` derives from the evaluation's config, one `mimicam-train` per run into
`<ckpt_dir>/<layout>`) → export to TorchScript → evaluate on held-out clips and styles (the evaluation
trains nothing) → fly the closed-loop test → report; with `demo.dagger.per_style` > 0, one DAgger round
before the evaluation (the proposed policy's labelled rollouts, the predictor retrained on them: the
flight's `dagger` policy). Each step is the same console command a user would
type (its log goes to `<run>/logs/<step>.log`), and each one skips work already done, so a rerun after
an interruption continues instead of starting over. `demo=full` evaluates at a size that decides (3 seeds,
a held-out set rendered apart, 40 flight demos), `demo=thesis` sizes the training data like the thesis;
`debug=default` shrinks it to a smoke run.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")


class DemoError(Exception):
    """A pipeline step failed; the message names the step and its log."""


def _bin(name: str) -> str:
    exe = Path(sys.executable).parent / name
    return str(exe) if exe.exists() else name


def _size_overrides(size: DictConfig) -> list[str]:
    out = []
    for k, v in OmegaConf.to_container(size, resolve=True).items():
        out.append(f"size.{k}={'null' if v is None else v}")
    return out


_PRINT = threading.Lock()


def _say(line: str) -> None:
    with _PRINT:  # steps may run side by side (run_steps): one whole line at a time
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


def run_step(name: str, argv: list[str], log_dir: Path, env: dict[str, str]) -> float:
    """Run one console command, its output into `<log_dir>/<name>.log`; raise DemoError on failure."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    _say(f"[demo] {name}: {' '.join(shlex.quote(a) for a in argv)}")
    t0 = time.time()
    with open(log_path, "w") as log:
        proc = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, env=env)
    seconds = time.time() - t0
    if proc.returncode != 0:
        tail = log_path.read_text(errors="replace").splitlines()[-25:]
        raise DemoError(f"step {name!r} failed (exit {proc.returncode}) after {seconds:.0f}s; "
                        f"log: {log_path}\n" + "\n".join(tail))
    _say(f"[demo] {name}: done in {seconds:.0f}s")
    return seconds


def _compose(config_name: str, overrides: list[str]) -> DictConfig:
    """Compose another command's config (inside this Hydra app, or outside one)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return compose(config_name=config_name, overrides=overrides)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides)


def merge_overrides(base: list[str], extra: list[str]) -> list[str]:
    """`base` Hydra overrides with those of `extra` appended, a base entry dropped where extra sets the same
    key (a key given twice is a composition error)."""
    keys = {o.split("=", 1)[0].lstrip("+~") for o in extra}
    return [o for o in base if o.split("=", 1)[0].lstrip("+~") not in keys] + list(extra)


def _train_step(spec, ckpts: Path, lerobot: Path, repo_id: str, extra: list[str], threads: int | None,
                style_ckpt: Path | None = None) -> list[str]:
    """`mimicam-train` of one RunSpec into `<ckpts>/<spec.ckpt_dir>`; resumes (a no-op when finished)
    a run already there. `threads`: OMP_NUM_THREADS of the process (the evaluation trained these runs
    in-process with torch_threads before issue #12; the same thread count keeps their numbers).
    `style_ckpt`: a motion run's extractor when it is not under `ckpts` (RunSpec.overrides)."""
    argv = spec.argv(ckpts, lerobot, repo_id, ["train.progress=false"] + extra, style_ckpt=style_ckpt,
                     exe=_bin("mimicam-train"))
    if (ckpts / spec.ckpt_dir / "last").exists():
        argv.append("resume=true")  # continue (or no-op when the run already reached its end)
    return (["env", f"OMP_NUM_THREADS={int(threads)}"] if threads else []) + argv


def main_runs(cfg: DictConfig) -> dict[str, Any]:
    """The pipeline's own models (exported, flown, and evaluated where the evaluation needs them):
    step name -> RunSpec, trained with `demo.train.<recipe>`."""
    from mimicam.eval.runs import RunSpec

    seed = int(cfg.seed)
    style = RunSpec("style", "fg_bg_att", seed)
    planner = _compose("train", ["recipe=planner"]).model
    return {"train_style": style,
            "train_motion": RunSpec("motion", "proposed", seed, style=style),
            "train_motion_duan": RunSpec("motion", "duan", seed, style=style),
            "train_viewpoint": RunSpec("viewpoint", "default", seed, source="professional"),
            "train_planner": RunSpec("planner", "default", seed, mn=(int(planner.n_input), int(planner.n_output)))}


def eval_runs(eval_overrides: list[str]) -> tuple[list[Any], DictConfig]:
    """The runs `mimicam-eval` with these overrides needs (the list the evaluation itself derives)."""
    from mimicam.eval.main import ORDER
    from mimicam.eval.runs import required_runs

    ecfg = _compose("eval", [o for o in eval_overrides if not o.startswith("hydra.")])
    tasks = {k: dict(v) for k, v in OmegaConf.to_container(ecfg.tasks, resolve=True).items()}
    return required_runs(tasks, [t for t in ORDER if t in tasks]), ecfg


#: the tasks that test on every clip of `demo.eval_set` (the flight flies its own scenes)
EVAL_SET_TASKS = ("style", "motion", "heldout", "viewpoint", "planner")


def demo_jobs(d: DictConfig) -> int:
    """`demo.jobs`: steps side by side (at least 1)."""
    return int(d.get("jobs", 1) or 1)


def plan(cfg: DictConfig, run_dir: Path) -> list[tuple[str, list[str]]]:
    """The demo's steps as (name, argv) pairs."""
    from mimicam.eval.runs import RunSpec

    d = cfg.demo
    data, ckpts = Path(str(d.data_dir)), Path(str(d.ckpt_dir))
    size = _size_overrides(cfg.size)
    seed = [f"seed={cfg.seed}"]
    hyd = lambda step: [f"hydra.run.dir={run_dir / 'runs' / step}"]  # noqa: E731
    synth, synth_rand, synth_sfm = data / "synthetic", data / "synthetic_random", data / "synthetic_sfm"
    built, built_rand, built_sfm = data / "built", data / "built_random", data / "built_sfm"
    lerobot = built / "lerobot"
    ds = [f"dataset.root={lerobot}"]
    no_n = [o for o in size if not o.startswith("size.n_clips=")]
    pose = f"dataset.stages.camera.pose_source={d.pose_source}"
    # the builder samples every clip at the dataset rate: frames in between would be rendered for nothing
    fps = [f"dataset.fps={float(d.synth_fps):g}"] if d.get("synth_fps") else []
    steps: list[tuple[str, list[str]]] = [
        ("synth", [_bin("mimicam-synth"), f"out_dir={synth}"] + fps + size + seed + hyd("synth")),
        ("synth_random", [_bin("mimicam-synth"), "dataset=synthetic_random", f"out_dir={synth_rand}",
                          f"size.n_clips={int(d.random_clips)}"] + fps + no_n + seed + hyd("synth_random")),
        ("build", [_bin("mimicam-build"), f"paths.synthetic={synth}", f"build_root={built}", pose]
         + list(d.build_overrides) + size + seed + hyd("build")),
        ("build_random", [_bin("mimicam-build"), f"paths.synthetic={synth_rand}", f"build_root={built_rand}", pose]
         + list(d.build_overrides) + size + seed + hyd("build_random")),
    ]
    # the style extractor's own clips, in another rendered world (demo.style_dataset), so that it transfers to
    # real footage; every style run trains on them (the ablations keep equal data), the other stages on the
    # clips of the world the flight flies in
    style_lerobot = lerobot
    if d.get("style_dataset"):
        synth_style, built_style = data / "synthetic_style", data / "built_style"
        style_lerobot = built_style / "lerobot"
        # its own number of clips (demo.style_clips; null: size.n_clips)
        style_size = size if d.get("style_clips") is None else no_n + [f"size.n_clips={int(d.style_clips)}"]
        steps += [
            ("synth_style", [_bin("mimicam-synth"), f"dataset={d.style_dataset}", f"out_dir={synth_style}"] + fps
             + style_size + seed + hyd("synth_style")),
            ("build_style", [_bin("mimicam-build"), f"paths.synthetic={synth_style}", f"build_root={built_style}", pose]
             + list(d.build_overrides) + style_size + seed + hyd("build_style")),
        ]
    data_of = lambda recipe: style_lerobot if recipe == "style" else lerobot  # noqa: E731
    # demo.style_with_default_world: every style run also trains on the default world's clips (an extra root)
    both = [f"recipe.data.extra_roots=[{lerobot}]"] if d.get("style_with_default_world") and style_lerobot != lerobot else []
    extra_of = lambda recipe: both if recipe == "style" else []  # noqa: E731
    if d.sfm_check.clips:
        # Structure from motion on clips of every style: the label-accuracy report (SfM vs GT labels)
        sfm_size = [f"size.n_clips={int(d.sfm_check.clips)}", f"size.clip_seconds={float(d.sfm_check.seconds)}"]
        steps += [
            ("synth_sfm", [_bin("mimicam-synth"), f"out_dir={synth_sfm}", "dataset.mixed_fraction=0"] + fps
             + [o for o in no_n if not o.startswith("size.clip_seconds=")] + sfm_size + seed + hyd("synth_sfm")),
            ("build_sfm", [_bin("mimicam-build"), f"paths.synthetic={synth_sfm}", f"build_root={built_sfm}",
                           "dataset.stages.camera.pose_source=sfm"]
             + [o for o in no_n if not o.startswith("size.clip_seconds=")] + sfm_size + seed + hyd("build_sfm")),
        ]
    # the clips the evaluation tests on: the dataset's test split, or a held-out set rendered apart (demo.eval_set)
    eval_data = ds
    es = d.get("eval_set")
    if es:
        synth_eval, built_eval = data / "synthetic_eval", data / "built_eval"
        es_size = no_n + [f"size.n_clips={int(es.n_clips)}"]
        es_seed = [f"seed={int(cfg.seed) + int(es.seed_offset)}"]  # other renders than any training clip's
        steps += [
            ("synth_eval", [_bin("mimicam-synth"), f"out_dir={synth_eval}", f"dataset.mixed_fraction={float(es.mixed_fraction)}"]
             + fps + es_size + es_seed + hyd("synth_eval")),
            ("build_eval", [_bin("mimicam-build"), f"paths.synthetic={synth_eval}", f"build_root={built_eval}", pose]
             + es_size + es_seed + hyd("build_eval")),
        ]
        eval_data = ([f"dataset.root={built_eval / 'lerobot'}", f"tasks.viewpoint.train_root={lerobot}"]
                     + [f"tasks.{t}.split=all" for t in EVAL_SET_TASKS])
    common = size + seed + ds
    main = main_runs(cfg)
    eval_over = (["task=all", f"ckpt={ckpts}", f"tasks.viewpoint.random_root={built_rand / 'lerobot'}",
                  f"style_ckpt={ckpts / main['train_style'].ckpt_dir}",
                  f"motion_ckpt={ckpts / main['train_motion'].ckpt_dir}",
                  f"duan_ckpt={ckpts / main['train_motion_duan'].ckpt_dir}"] + list(d.eval_overrides)
                 + size + seed + eval_data)
    needed, ecfg = eval_runs(eval_over)
    repo_id = str(ecfg.dataset.repo_id)
    # the pipeline's models (sizes of demo.train), then every other run the evaluation needs (demo.train_extra)
    for name, spec in main.items():
        steps.append((name, _train_step(spec, ckpts, data_of(spec.recipe), repo_id,
                                        size + list(d.train[spec.recipe]) + extra_of(spec.recipe) + hyd(name), None)))
    taken = {spec.ckpt_dir for spec in main.values()}
    threads = ecfg.get("torch_threads")
    extras = []  # after the DAgger chain in plan order: side by side, the chain's steps start first
    for spec in needed:
        if spec.ckpt_dir in taken:
            continue
        name = "train_" + spec.ckpt_dir.replace("/", "_")
        extra = list(d.train_extra.get(spec.recipe) or [])
        extras.append((name, _train_step(spec, ckpts, data_of(spec.recipe), repo_id, size + extra + extra_of(spec.recipe) + hyd(name), threads)))
    jobs = demo_jobs(d)
    for name in ("style", "motion", "motion_duan", "viewpoint", "planner"):
        steps.append((f"export_{name}", [_bin("mimicam-export"), f"ckpt={ckpts / main['train_' + name].ckpt_dir}"]
                      + hyd(f"export_{name}")))
    if int(d.dagger.per_style) > 0:
        # DAgger (issue #17): `rounds` of the current policy's labelled rollouts, each followed by the
        # predictor retrained on every rollout so far; the last round's is the flight's `dagger`
        style_dir, motion_dir = ckpts / main["train_style"].ckpt_dir, ckpts / main["train_motion"].ckpt_dir
        rounds = int(d.dagger.get("rounds", 1))
        dagger = RunSpec("motion", "dagger", int(cfg.seed), style=main["train_style"])
        flown_by, roots = motion_dir, []
        for r in range(rounds):
            last = r == rounds - 1
            tag = "" if rounds == 1 else f"_{r}"
            rollouts = data / f"rollouts{tag}"
            roots.append(str(rollouts))
            # each round flies new scenes (the rollouts' seed), never the flight evaluation's
            steps.append((f"rollouts{tag}", [_bin("mimicam-eval"), "task=rollouts", f"ckpt={ckpts}",
                                             f"style_ckpt={style_dir}", f"motion_ckpt={flown_by}",
                                             f"tasks.rollouts.out_root={rollouts}",
                                             f"tasks.rollouts.per_style={int(d.dagger.per_style)}"]
                          + ([f"tasks.rollouts.horizon={int(d.dagger.horizon)}"] if d.dagger.get("horizon") is not None
                             else [])
                          + [o for o in d.eval_overrides if o.startswith(("tasks.flight.", "torch_threads"))]
                          + [o for o in common if not o.startswith("seed=")] + [f"seed={int(cfg.seed) + r}"]
                          # side by side with the trainings (run_steps): one process, one slot
                          + (["tasks.rollouts.workers=1"] if jobs > 1 else [])
                          + hyd(f"rollouts{tag}")))
            root = ckpts if last else data / f"dagger_round_{r}"  # a round's run outside the flight's root
            name = "train_motion_dagger" if last else f"train_motion_dagger_{r}"
            train = merge_overrides(list(d.train.motion), list(d.dagger.get("train") or []))
            steps.append((name, _train_step(dagger, root, lerobot, repo_id, size + train
                                            + [f"recipe.data.extra_roots=[{','.join(roots)}]"] + hyd(name),
                                            None, style_ckpt=style_dir)))
            flown_by = root / dagger.ckpt_dir
        steps.append(("export_motion_dagger", [_bin("mimicam-export"), f"ckpt={ckpts / dagger.ckpt_dir}"]
                      + hyd("export_motion_dagger")))
        pols = [p for p in ecfg.tasks.flight.policies if p != "dagger"] + ["dagger"]
        eval_over = [o for o in eval_over if not o.startswith("tasks.flight.policies=")]
        eval_over += [f"dagger_ckpt={ckpts / dagger.ckpt_dir}", f"tasks.flight.policies=[{','.join(pols)}]"]
    # the learning curve against the number of training clips (task=curves): the pipeline's extractor and
    # predictor (on the pipeline's extractor) trained on `demo.clip_curve` clips each, into <ckpts>/curves/n<N>
    # (subset runs: no other task takes them)
    style_dir = ckpts / main["train_style"].ckpt_dir
    for n in (int(x) for x in d.get("clip_curve") or []):
        root, cap = ckpts / "curves" / f"n{n}", [f"recipe.data.max_train_clips={n}"]
        for recipe, key in (("style", "train_style"), ("motion", "train_motion")):
            name = f"train_curve_{recipe}_n{n}"
            extras.append((name, _train_step(main[key], root, data_of(recipe), repo_id,
                                             size + list(d.train[recipe]) + extra_of(recipe) + cap + hyd(name), None,
                                             style_ckpt=style_dir if recipe == "motion" else None)))
    real = real_clips(d)
    if real is not None:
        # the demo's style extractor on real clips with human labels (task=real, issue 16): built like a
        # user's folder, side by side with the trainings
        source, labels = real
        built_real = data / "built_real"
        extras.insert(0, ("build_real", [_bin("mimicam-build"), "dataset=build_folder", f"source={source}",
                                         f"build_root={built_real}", f"workers={1 if jobs > 1 else int(cfg.size.workers)}"]
                          + [f"dataset.stages.camera.{k}={v}" for k, v in (d.real.get("camera") or {}).items()]
                          + (["dataset.stages.camera.num_threads=1"] if jobs > 1 else [])
                          + seed + hyd("build_real")))
        eval_over += [f"labels={labels}", f"tasks.real.root={built_real / 'lerobot'}", "tasks.real.repo_id=mimicam/real"]
    else:
        print("[demo] no real clips (demo.real.source): report.md has no real-clip section", file=sys.stderr)
    steps += extras
    report_dir = run_dir / "report"
    steps.append(("eval", [_bin("mimicam-eval")] + eval_over + [f"hydra.run.dir={report_dir}"]))
    return steps


#: real clips beside the clone that `demo.real.source: auto` evaluates when they are there
SHARED_REAL = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real"
LABELS_NAME = "styles.csv"


def real_clips(d: DictConfig) -> tuple[Path, Path] | None:
    """The folder of real clips the demo names with its style extractor and its labels csv, or None.
    `auto`: ../shared/data/real beside the clone when it holds a styles.csv; a folder named outright must
    hold its clips and labels (else DemoError)."""
    r = d.get("real") or {}
    source = r.get("source")
    if source is None:
        return None
    auto = str(source) == "auto"
    folder = SHARED_REAL.resolve() if auto else Path(str(source)).expanduser().resolve()
    labels = Path(str(r.get("labels"))).expanduser().resolve() if r.get("labels") else folder / LABELS_NAME
    if not folder.is_dir() or not labels.is_file():
        if auto:
            return None
        raise DemoError(f"demo.real.source={source}: " + (f"no folder {folder}" if not folder.is_dir()
                        else f"no labels csv {labels} (demo.real.labels, `clip,style` per clip)"))
    return folder, labels


def _get(d: Any, *path: str) -> Any:
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def motion_source(synth_root: Path) -> str | None:
    """Where the subject motions of a rendered dataset came from (its manifest's `subject_motions`):
    the same seed renders other clips without the BVH files, so the numbers depend on it."""
    m = _load(synth_root / "manifest.json")
    sm = (m or {}).get("subject_motions")
    if not sm:
        return None
    n = sm["bvh_clips"] + sm["procedural_clips"]
    if not sm["bvh_files"]:
        return f"procedural only ({n} clips): no BVH files in {sm['bvh_dir']}"
    return (f"{sm['bvh_clips']} of {n} clips from the BVH files {', '.join(sm['bvh_files'])}"
            f" ({sm['bvh_dir'] or 'motions.bvh_files'}), {sm['procedural_clips']} procedural")


def headline(report_dir: Path, sfm_root: Path | None = None,
             synth_roots: dict[str, Path] | None = None) -> dict[str, Any]:
    """The numbers worth printing, read from the evaluation's metrics files (whatever exists), and the
    subject motions' source of each rendered dataset in `synth_roots` (name: folder)."""
    out: dict[str, Any] = {}
    sources = {k: motion_source(p) for k, p in (synth_roots or {}).items()}
    if any(sources.values()):
        out["subject motions of the rendered clips"] = {k: v for k, v in sources.items() if v}
    if sfm_root is not None and (sfm_root / "label_accuracy.json").exists():
        acc = json.loads((sfm_root / "label_accuracy.json").read_text())
        out["sfm_label_error (median ω rad/s, direction °)"] = {
            s: [round(v.get("omega_err", float("nan")), 4), round(v.get("dir_err_deg", float("nan")), 2)]
            for s, v in (acc.get("styles") or {}).items()}
    for task in ("style", "motion", "heldout", "viewpoint", "planner", "flight", "real"):
        if (report_dir / task / "error.json").exists():
            out[task] = json.loads((report_dir / task / "error.json").read_text())
    m = _load(report_dir / "style" / "metrics.json")
    if m:
        out["style_accuracy (held-out clips)"] = {v: _get(r, "mean_std", "accuracy", "mean")
                                                  for v, r in (m.get("variants") or {}).items()}
    m = _load(report_dir / "motion" / "metrics.json")
    if m:
        out["motion_error_all_styles (ω, v, s)"] = {
            k: [round(_get(r, "mean_std", "all", e, "mean") or float("nan"), 4) for e in ("omega", "direction", "scale")]
            for k, r in (m.get("methods") or {}).items()}
    m = _load(report_dir / "viewpoint" / "metrics.json")
    if m:
        out["viewpoint (px, m)"] = {k: [round(_get(r, "mean_std", "screen_px", "mean") or float("nan"), 1),
                                        round(_get(r, "mean_std", "position_m", "mean") or float("nan"), 2)]
                                    for k, r in (m.get("sources") or {}).items()}
    m = _load(report_dir / "flight" / "metrics.json")
    if m:
        out["flight (position error px, lost fraction)"] = {
            k: [round(r.get("position_error_px", float("nan")), 1), round(r.get("lost_fraction", float("nan")), 2)]
            for k, r in (m.get("summary") or {}).items()}
        out["flight imitation (style success, subject-frame path error, lost vs demo)"] = {
            k: [round(r[key], 2) if key in r else None for key in ("style_success", "path_error", "lost_vs_demo")]
            for k, r in (m.get("summary") or {}).items()}
        sm = _get(m, "config", "subject_motions")
        if sm:
            n = sm["bvh_scenes"] + sm["procedural_scenes"]
            out["subject motions of the flight scenes"] = (
                f"{sm['bvh_scenes']} of {n} demo and flight scenes from the BVH files {', '.join(sm['bvh_files'])}, "
                f"{sm['procedural_scenes']} procedural" if sm["bvh_files"] else f"procedural only ({n} scenes): no BVH files")
    m = _load(report_dir / "real" / "metrics.json")
    if m:
        out["real clips (style extractor against human labels)"] = real_headline(m)
    return out


def real_headline(m: dict[str, Any]) -> dict[str, str]:
    """task=real's counts in words: right calls beside the constant guess, and what the builder kept."""
    single, guess = m.get("single") or {}, m.get("constant_guess") or {}
    other, mixed, build = m.get("other") or {}, m.get("mixed") or {}, m.get("build") or {}
    out = {"single-style clips named right": f"{single.get('n_correct', 0)} of {single.get('n', 0)} "
                                             f"({single.get('n_uncertain', 0)} uncertain)",
           "best constant guess": f"{guess.get('style')}: {guess.get('n_correct', 0)} of {single.get('n', 0)}"}
    if m.get("against_guess"):
        from mimicam.eval.real import against_guess_text

        out["accuracy, extractor - constant guess"] = against_guess_text(m["against_guess"])
    if other.get("n"):
        out["clips of no style called other or uncertain"] = f"{other.get('n_right', 0)} of {other['n']}"
    if mixed.get("n"):
        out["mixed clips with every style found"] = f"{mixed.get('n_found_all', 0)} of {mixed['n']}"
    if build:
        out["clips built"] = (f"{build.get('n_built')} of {build.get('n_clips')} ({build.get('n_rejected')} rejected, "
                              f"{build.get('n_errors')} errors)")
    return out


def _load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None


#: argument keys whose value is what a step writes (a later step naming a path under it depends on it)
OUTPUT_KEYS = ("ckpt_dir", "out_dir", "build_root", "tasks.rollouts.out_root")
#: steps that may run side by side (one thread each); every other step runs alone
PARALLEL_PREFIXES = ("train_", "export_", "rollouts", "build_real")


def _paths(argv: list[str], outputs: bool) -> list[tuple[str, ...]]:
    out = []
    for a in argv:
        key, eq, value = a.partition("=")
        if not eq or key.startswith(("hydra.", "+hydra.")) or (key in OUTPUT_KEYS) != outputs:
            continue
        for v in value.strip("[]").split(","):
            if v and not v.replace(".", "").replace("-", "").isdigit():
                out.append(Path(v).parts)
    return out


def step_dependencies(steps: list[tuple[str, list[str]]]) -> dict[str, set[str]]:
    """For each step, the earlier steps it reads from: an argument of it names a path under (or above)
    one of their outputs (`OUTPUT_KEYS`), e.g. `recipe.data.style_ckpt=` the style run's `ckpt_dir=`."""
    def related(a: tuple[str, ...], b: tuple[str, ...]) -> bool:
        n = min(len(a), len(b))
        return n > 0 and a[:n] == b[:n]

    deps: dict[str, set[str]] = {}
    for j, (name, argv) in enumerate(steps):
        inputs = _paths(argv, outputs=False)
        deps[name] = {steps[i][0] for i in range(j)
                      if any(related(o, x) for o in _paths(steps[i][1], outputs=True) for x in inputs)}
    return deps


def run_steps(steps: list[tuple[str, list[str]]], log_dir: Path, env: dict[str, str], jobs: int = 1
              ) -> dict[str, float]:
    """Run the steps in order; with `jobs` > 1, training, export and rollout steps run up to `jobs` at a time
    (each with OMP_NUM_THREADS=1, as soon as the steps they read from are done); any other step
    waits for all before it and runs alone. The first failure stops new steps and is raised."""
    times: dict[str, float] = {}
    if jobs <= 1:
        for name, argv in steps:
            times[name] = run_step(name, argv, log_dir, env)
        return times
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    deps = step_dependencies(steps)
    one = dict(env, OMP_NUM_THREADS="1")
    running: dict[Any, str] = {}
    done: set[str] = set()
    error: BaseException | None = None

    def reap(block_until):
        nonlocal error
        while running and block_until():
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for f in finished:
                name = running.pop(f)
                try:
                    times[name] = f.result()
                    done.add(name)
                except BaseException as e:  # noqa: BLE001 - re-raised once the others stopped
                    error = error or e

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        i = 0
        while i < len(steps) and error is None:
            name, argv = steps[i]
            if not name.startswith(PARALLEL_PREFIXES):
                reap(lambda: True)
                if error is None:
                    times[name] = run_step(name, argv, log_dir, env)
                    done.add(name)
                i += 1
                continue
            # a block of consecutive parallel steps: start any whose inputs are done, in plan order
            j = i
            while j < len(steps) and steps[j][0].startswith(PARALLEL_PREFIXES):
                j += 1
            block = list(steps[i:j])
            while block and error is None:
                ready = [st for st in block if deps[st[0]] <= done]
                if ready and len(running) < jobs:
                    st = ready[0]
                    block.remove(st)
                    running[pool.submit(run_step, st[0], st[1], log_dir, one)] = st[0]
                    continue
                if not running:  # nothing can start and nothing runs: a dependency outside the block
                    raise DemoError(f"steps {[n for n, _ in block]} wait for steps that never ran")
                n_before = len(running)
                reap(lambda: len(running) == n_before)
            reap(lambda: True)
            i = j
        reap(lambda: True)
    if error is not None:
        raise error
    return times


def run_demo(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", MPLBACKEND="Agg")
    only = set(cfg.demo.only or [])
    steps = [(n, a) for n, a in plan(cfg, run_dir) if not only or n in only]
    t0 = time.time()
    times = run_steps(steps, run_dir / "logs", env, demo_jobs(cfg.demo))
    report_dir, data = run_dir / "report", Path(str(cfg.demo.data_dir))
    summary = {"run_dir": str(run_dir), "report": str(report_dir / "report.md"), "seconds": times,
               "total_seconds": time.time() - t0,
               "headline": headline(report_dir, data / "built_sfm", {
                   "training": data / "synthetic", "style training": data / "synthetic_style",
                   "evaluation set": data / "synthetic_eval"})}
    (run_dir / "demo_summary.json").write_text(json.dumps(summary, indent=2, default=str))
    return summary


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="demo")
def _main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        summary = run_demo(cfg, run_dir)
    except DemoError as e:
        print(f"[demo] error: {e}", file=sys.stderr)
        sys.exit(1)
    print("[demo] step times (s): " + ", ".join(f"{k} {v:.0f}" for k, v in summary["seconds"].items()))
    print(f"[demo] total {summary['total_seconds'] / 60:.1f} min")
    print("[demo] headline numbers:")
    print(json.dumps(summary["headline"], indent=1, default=str, ensure_ascii=False))
    print(f"[demo] report: {summary['report']}")
    print(f"[demo] run folder: {run_dir}")


def main() -> None:
    from mimicam.core.cli import run_command

    run_command(_main)


if __name__ == "__main__":
    main()
