"""The trained runs an evaluation needs, found by what they are: evaluation trains nothing.

Every checkpoint root below `ckpt=<root>` (a folder with a `last` pointer) states what it is in the
`run` block of its config.json (`mimicam.core.runs`: recipe, variant, held-out styles, seed, dataset,
style extractor). From its config (`tasks.*`) an evaluation derives the runs it needs as `RunSpec`s,
finds each one by those fields, evaluates what it finds and lists what it does not, with the exact
`mimicam-train` command that makes it (`mimicam-eval task=plan ckpt=<root>` prints all of them; `make
demo` runs them). The commands put each run at a stable place below the root:

    style/<variant>/seed_<s>                      style-extractor ablations (thesis Table 4.7)
    motion/<method>/seed_<s>                      motion predictors, on style/fg_bg_att/seed_<s>
    heldout_<style>/style/fg_bg_att/seed_<s>      extractor trained without <style>
    heldout_<style>/motion/<method>/seed_<s>      predictor trained without <style>, on that extractor
    viewpoint/<professional|random>/seed_<s>      viewpoint predictor per training data (Table 4.2)
    planner/M<m>_N<n>/seed_<s>                    ConvLSTM planner per (M, N)

A run found elsewhere below the root with the same identity serves as well (the one at the stable
place first, else the first in path order).
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mimicam.core import checkpoint as ck
from mimicam.core.runs import dataset_hash, read_run, run_of
from mimicam.datasets import windows as W
from mimicam.datasets.geometry import STYLE_NAMES

#: style-extractor ablations of the thesis' Table 4.7: variant -> (model config, label)
STYLE_VARIANTS: dict[str, tuple[str, str]] = {
    "fg_only": ("style_fg_only", "FG-only"),
    "bg_only": ("style_bg_only", "BG-only"),
    "fg_bg": ("style_fg_bg", "FG+BG"),
    "fg_bg_att": ("style_fg_bg_att", "FG+BG+Att"),
}
#: compared camera-motion methods: variant -> model config
MOTION_METHODS: dict[str, str] = {"proposed": "motion_predictor", "duan": "motion_predictor_duan",
                                  "literal": "motion_predictor_literal", "dagger": "motion_predictor_dagger"}
#: the extractor the motion predictors (and the held-out-style runs) are trained on
MOTION_STYLE_VARIANT = "fg_bg_att"
#: experiment configs of the held-out-style trainings (configs/experiment/)
HELDOUT_EXPERIMENTS = {"style": "train_heldout_style", "motion": "train_heldout_motion"}
DEFAULT_ROOT = "checkpoints"


class EvalError(Exception):
    """An evaluation that cannot run as configured (missing data or checkpoints)."""


class MissingRunsError(EvalError):
    """None of the runs a task needs is under the checkpoint root; `missing` lists them with commands."""

    def __init__(self, task: str, missing: list[dict[str, Any]], root: str | None):
        self.task, self.missing, self.root = task, missing, root
        where = f"under {root}" if root else "(no ckpt=<root> given)"
        super().__init__(f"task {task}: none of the runs it needs is {where}; train them with "
                         f"(or see `mimicam-eval task=plan ckpt=<root>`):\n" + commands_text(missing))


def _names(styles: Iterable[int]) -> str:
    return "+".join(STYLE_NAMES[int(s)] for s in styles)


# -- what a run is -------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """One training run an evaluation needs, by identity (the checkpoint's `run` block)."""

    recipe: str                             # style | motion | viewpoint | planner
    variant: str                            # the model config's `variant:` (ablation / method)
    seed: int
    heldout_styles: tuple[int, ...] = ()    # style ids the run must never have seen
    source: str | None = None               # viewpoint: "professional" | "random" (its training data)
    data_root: str | None = None            # training data, when not the evaluation's dataset.root
    mn: tuple[int, int] | None = None       # planner: (M observed, N predicted) frames
    style: RunSpec | None = None            # motion: the extractor it is trained on

    @property
    def ckpt_dir(self) -> str:
        """Where the run's command puts it, relative to the checkpoint root."""
        prefix = f"heldout_{_names(self.heldout_styles)}/" if self.heldout_styles else ""
        seed = f"seed_{self.seed}"
        if self.recipe in ("style", "motion"):
            return f"{prefix}{self.recipe}/{self.variant}/{seed}"
        if self.recipe == "viewpoint":
            return f"{prefix}viewpoint/{self.source or 'professional'}/{seed}"
        if self.recipe == "planner":
            return f"{prefix}planner/M{self.mn[0]}_N{self.mn[1]}/{seed}"
        return f"{prefix}{self.recipe}/{self.variant}/{seed}"

    @property
    def label(self) -> str:
        what = {"viewpoint": f"viewpoint on {self.source or 'professional'} data",
                "planner": f"planner M={self.mn[0]} N={self.mn[1]}" if self.mn else "planner"}.get(
            self.recipe, f"{self.recipe} {self.variant}")
        held = f" without {_names(self.heldout_styles)}" if self.heldout_styles else ""
        return f"{what}{held}, seed {self.seed}"

    def identity(self) -> dict[str, Any]:
        """The fields a checkpoint's `run` block must have to be this run."""
        return {"recipe": self.recipe, "variant": self.variant, "seed": self.seed,
                "heldout_styles": list(self.heldout_styles)}

    def overrides(self, ckpt_root: str | Path, dataset_root: str | Path, repo_id: str,
                  style_ckpt: str | Path | None = None) -> list[str]:
        """The `mimicam-train` overrides that make this run into `<ckpt_root>/<ckpt_dir>`."""
        held = f"[{','.join(str(int(s)) for s in self.heldout_styles)}]"
        if self.recipe in ("style", "motion"):
            model = (STYLE_VARIANTS[self.variant][0] if self.recipe == "style" else MOTION_METHODS[self.variant])
            head = ([f"experiment={HELDOUT_EXPERIMENTS[self.recipe]}", f"model={model}",
                     f"recipe.data.exclude_styles={held}"] if self.heldout_styles
                    else [f"recipe={self.recipe}", f"model={model}"])
        else:
            head = [f"recipe={self.recipe}"]
            if self.mn is not None:
                head += [f"model.n_input={self.mn[0]}", f"model.n_output={self.mn[1]}"]
            if self.heldout_styles:
                head += [f"+recipe.data.exclude_styles={held}"]
        out = head + [f"seed={self.seed}", f"dataset.root={self.data_root or dataset_root}",
                      f"dataset.repo_id={repo_id}", f"ckpt_dir={Path(ckpt_root) / self.ckpt_dir}"]
        if self.recipe == "motion":
            style = style_ckpt or (Path(ckpt_root) / self.style.ckpt_dir)
            out.append(f"recipe.data.style_ckpt={style}")
        return out

    def argv(self, ckpt_root: str | Path, dataset_root: str | Path, repo_id: str,
             extra_overrides: Sequence[str] = (), style_ckpt: str | Path | None = None,
             exe: str = "mimicam-train") -> list[str]:
        """The exact command that trains this run (`extra_overrides`, e.g. sizes, go last)."""
        return [exe] + self.overrides(ckpt_root, dataset_root, repo_id, style_ckpt) + list(extra_overrides)


# -- the runs each task needs ----------------------------------------------------------------------
def _seeds(seeds: int | Sequence[int]) -> list[int]:
    return list(range(int(seeds))) if isinstance(seeds, int) else [int(s) for s in seeds]


def style_specs(variants: Sequence[str], seeds: int | Sequence[int]) -> list[RunSpec]:
    unknown = [v for v in variants if v not in STYLE_VARIANTS]
    if unknown:
        raise EvalError(f"unknown style ablations {unknown}; known: {', '.join(STYLE_VARIANTS)}")
    return [RunSpec("style", v, s) for v in variants for s in _seeds(seeds)]


def motion_specs(methods: Sequence[str], seeds: int | Sequence[int], heldout: Sequence[int] = ()) -> list[RunSpec]:
    """Motion predictors of `methods`, each on the FG+BG+Att extractor of its seed (and held-out styles)."""
    unknown = [m for m in methods if m not in MOTION_METHODS]
    if unknown:
        raise EvalError(f"unknown motion methods {unknown}; known: {', '.join(MOTION_METHODS)}")
    held = tuple(sorted(int(h) for h in heldout))
    return [RunSpec("motion", m, s, held, style=RunSpec("style", MOTION_STYLE_VARIANT, s, held))
            for s in _seeds(seeds) for m in methods]


def heldout_ids(styles: Sequence[str]) -> list[int]:
    unknown = [s for s in styles if s not in STYLE_NAMES]
    if unknown:
        raise EvalError(f"unknown held-out styles {unknown}; known: {', '.join(STYLE_NAMES)}")
    return [STYLE_NAMES.index(s) for s in styles]


def heldout_specs(styles: Sequence[str], seeds: int | Sequence[int], methods: Sequence[str]) -> list[RunSpec]:
    out = []
    for h in heldout_ids(styles):
        specs = motion_specs(methods, seeds, [h])
        out += [RunSpec("style", MOTION_STYLE_VARIANT, s, (h,)) for s in _seeds(seeds)] + specs
    return out


def viewpoint_specs(seeds: int | Sequence[int], random_root: str | None = None,
                    train_root: str | None = None) -> list[RunSpec]:
    """Trained on the evaluation's (professional) dataset, or on `train_root` when the test clips are
    another dataset's; and on `random_root` when one is configured."""
    out = [RunSpec("viewpoint", "default", s, source="professional", data_root=str(train_root) if train_root else None)
           for s in _seeds(seeds)]
    if random_root:
        out += [RunSpec("viewpoint", "default", s, source="random", data_root=str(random_root))
                for s in _seeds(seeds)]
    return out


def planner_specs(mn: Sequence[Sequence[int]], seeds: int | Sequence[int], root: str | None = None) -> list[RunSpec]:
    return [RunSpec("planner", "default", s, data_root=str(root) if root else None, mn=(int(m), int(n)))
            for m, n in mn for s in _seeds(seeds)]


#: the flight's learned policy -> the eval key that gives its motion predictor (eval/flight/models.py)
FLIGHT_MOTION_ARGS = {"proposed": "motion_ckpt", "duan": "duan_ckpt", "dagger": "dagger_ckpt",
                      "literal": "literal_ckpt"}


def flight_specs(cfg: dict[str, Any]) -> list[RunSpec]:
    """The closed-loop flight's models when not given as files: FG+BG+Att seed 0 and its predictors."""
    if cfg.get("style_ckpt"):
        return []
    methods = [p for p in cfg.get("policies", []) if p in FLIGHT_MOTION_ARGS and p != "dagger"  # dagger: rollouts first
               and not cfg.get(FLIGHT_MOTION_ARGS[p])]
    return [RunSpec("style", MOTION_STYLE_VARIANT, 0)] + motion_specs(methods, [0])


def task_specs(name: str, cfg: dict[str, Any]) -> list[RunSpec]:
    """The runs task `name` needs with its config `cfg` (`tasks.<name>`)."""
    if name == "style":
        return style_specs(cfg.get("variants", list(STYLE_VARIANTS)), cfg.get("seeds", 3))
    if name == "motion":
        methods = cfg.get("methods", ["proposed", "duan"])
        # the constant baseline needs matched pairs, embedded by an extractor: the seed's FG+BG+Att
        return motion_specs(methods, cfg.get("seeds", 3)) or style_specs([MOTION_STYLE_VARIANT], cfg.get("seeds", 3))
    if name == "heldout":
        return heldout_specs(cfg.get("styles", list(STYLE_NAMES)), cfg.get("seeds", 1), cfg.get("methods", ["proposed"]))
    if name == "viewpoint":
        return viewpoint_specs(cfg.get("seeds", 3), cfg.get("random_root"), cfg.get("train_root"))
    if name == "planner":
        return planner_specs(cfg.get("mn", [[3, 3], [5, 5]]), cfg.get("seeds", 1), cfg.get("root"))
    if name == "flight":
        return flight_specs(cfg)
    return []


def with_dependencies(specs: Iterable[RunSpec]) -> list[RunSpec]:
    """`specs` without duplicates, each motion run's extractor before it."""
    out: dict[str, RunSpec] = {}
    for s in specs:
        if s.style is not None:
            out.setdefault(s.style.ckpt_dir, s.style)
        out.setdefault(s.ckpt_dir, s)
    return list(out.values())


def required_runs(tasks: dict[str, Any], names: Sequence[str] | None = None) -> list[RunSpec]:
    """Every run the tasks `names` (default: all of `tasks`) need, deduplicated, extractors first."""
    specs: list[RunSpec] = []
    for name in names or list(tasks):
        if name in tasks:
            specs += task_specs(name, dict(tasks[name]))
    return with_dependencies(specs)


# -- finding runs ---------------------------------------------------------------------------------
def find_runs(root: str | Path | None, recipe: str | None = None) -> list[dict[str, Any]]:
    """Every checkpoint root below `root`, optionally of one recipe: {"path" (checkpoint root), "ckpt"
    (resolved folder), "run" (identity block), "model", "config", "recipe", "seed"}. A checkpoint
    without a `run` block raises CheckpointError naming the file (retrain it)."""
    if not root or not Path(root).exists():
        return []
    out = []
    for pointer in sorted(Path(root).rglob(ck.LAST)):
        if not pointer.is_file():
            continue
        try:
            ckpt = ck.resolve_checkpoint(pointer.parent)
            meta = json.loads((ckpt / "config.json").read_text())
        except (ck.CheckpointError, OSError, json.JSONDecodeError):
            continue  # an incomplete or foreign folder
        run = run_of(meta, ckpt / "config.json")
        if recipe is not None and run["recipe"] != recipe:
            continue
        out.append({"path": str(pointer.parent), "ckpt": str(ckpt), "run": run, "model": meta.get("model", {}),
                    "config": meta.get("config", {}), "recipe": run["recipe"], "seed": run["seed"]})
    return out


def plain_runs(root: str | Path | None, recipe: str, variant: str) -> list[dict[str, Any]]:
    """The runs of `variant` under `root` trained on every style (no held-out styles) and every training
    clip (no `max_train_clips` subset), lowest seed first:
    what the flight and real-clip tasks use when no checkpoint is given."""
    found = [r for r in find_runs(root, recipe)
             if r["run"].get("variant") == variant and not r["run"].get("heldout_styles")
             and not r["run"].get("clip_subset")]
    return sorted(found, key=lambda r: (int(r["run"].get("seed") or 0), str(r["path"])))


def _resolved(p: str | Path | None) -> str | None:
    return str(Path(p).resolve()) if p else None


class RunIndex:
    """The runs below one checkpoint root, looked up by RunSpec; records what is missing."""

    def __init__(self, root: str | Path | None, dataset: dict[str, Any]):
        self.root = None if root is None else str(root)
        self.dataset = dataset
        self.runs = find_runs(root)
        self.missing: dict[str, dict[str, Any]] = {}
        self._hash: dict[str, str | None] = {}

    # identity
    def _same_dataset(self, run: dict[str, Any], root: str | None) -> bool:
        ds = run["run"].get("dataset") or {}
        if not root or not ds.get("root"):
            return False
        if _resolved(ds["root"]) == _resolved(root):
            return True
        if root not in self._hash:
            try:
                self._hash[root] = dataset_hash(root)
            except ck.CheckpointError:
                self._hash[root] = None
        return self._hash[root] is not None and ds.get("hash") == self._hash[root]

    def matches(self, spec: RunSpec, run: dict[str, Any]) -> bool:
        r = run["run"]
        if r.get("clip_subset"):  # trained on part of the clips (a learning-curve point): never a task's run
            return False
        if (r["recipe"], r["variant"], int(r["seed"])) != (spec.recipe, spec.variant, spec.seed):
            return False
        if tuple(sorted(int(s) for s in r["heldout_styles"])) != spec.heldout_styles:
            return False
        if spec.recipe == "viewpoint" and not self._same_dataset(run, spec.data_root or self.dataset.get("root")):
            return False
        if spec.mn is not None and (run["model"].get("n_input"), run["model"].get("n_output")) != spec.mn:
            return False
        return True

    def find(self, spec: RunSpec) -> dict[str, Any] | None:
        """The run of `spec`: the one at `<root>/<spec.ckpt_dir>` first, else the first match."""
        hits = [r for r in self.runs if self.matches(spec, r)]
        if not hits:
            return None
        canonical = _resolved(Path(self.root) / spec.ckpt_dir) if self.root else None
        return next((r for r in hits if _resolved(r["path"]) == canonical), hits[0])

    # bookkeeping of what is missing
    def command(self, spec: RunSpec, style_ckpt: str | None = None, overwrite: bool = False) -> list[str]:
        argv = spec.argv(self.root or DEFAULT_ROOT, self.dataset.get("root"), self.dataset.get("repo_id"),
                         style_ckpt=style_ckpt)
        return argv + (["overwrite=true"] if overwrite else [])

    def record_missing(self, spec: RunSpec, reason: str | None = None, overwrite: bool = False) -> None:
        style_ckpt = None
        if spec.style is not None:
            style = self.find(spec.style)
            if style is None:
                self.record_missing(spec.style)
            else:
                style_ckpt = style["path"]
        if spec.ckpt_dir not in self.missing:
            self.missing[spec.ckpt_dir] = {
                "run": spec.label, **spec.identity(), "ckpt_dir": spec.ckpt_dir,
                "command": shlex.join(self.command(spec, style_ckpt, overwrite))} | ({"reason": reason} if reason else {})

    def need(self, spec: RunSpec) -> dict[str, Any] | None:
        """The run of `spec`, or None (then it is recorded as missing, with its command)."""
        hit = self.find(spec)
        if hit is None:
            self.record_missing(spec)
        return hit

    def need_motion(self, spec: RunSpec) -> tuple[dict[str, Any], str] | None:
        """(motion run, its style extractor's checkpoint) of a motion spec; the extractor is the one the
        run states it was trained on (`run.style_ckpt`), which must exist and share its held-out styles."""
        hit = self.need(spec)
        if hit is None:
            return None
        style = hit["run"].get("style_ckpt")
        reason = None
        try:
            srun = read_run(style) if style else None
            if srun is None:
                reason = f"{hit['path']} names no style extractor (run.style_ckpt)"
            elif srun["recipe"] != "style":
                reason = f"{hit['path']}: its style_ckpt {style} is a {srun['recipe']} run"
            elif sorted(srun["heldout_styles"]) != list(spec.heldout_styles):
                reason = (f"{hit['path']}: its extractor {style} was trained without styles {srun['heldout_styles']}, "
                          f"this run needs {list(spec.heldout_styles)}")
        except ck.CheckpointError as e:
            reason = f"{hit['path']}: its style extractor is unusable ({e})"
        if reason is not None:
            at_place = self.root is not None and _resolved(hit["path"]) == _resolved(Path(self.root) / spec.ckpt_dir)
            self.record_missing(spec, reason, overwrite=at_place)
            return None
        return hit, str(style)

    def missing_list(self) -> list[dict[str, Any]]:
        return list(self.missing.values())

    def error(self, task: str) -> MissingRunsError:
        return MissingRunsError(task, self.missing_list(), self.root)


def commands_text(missing: Sequence[dict[str, Any]]) -> str:
    """A shell-pasteable list: one comment line (what, why) and one command per missing run."""
    lines = []
    for m in missing:
        lines.append(f"# {m['run']} -> {m['ckpt_dir']}" + (f" ({m['reason']})" if m.get("reason") else ""))
        lines.append(m["command"])
    return "\n".join(lines)


def missing_markdown(missing: Sequence[dict[str, Any]], root: str | None) -> str:
    """`missing_runs.md`: what was not found under `root`, with the commands that make it."""
    where = f"`{root}`" if root else "the checkpoint root (none given: `ckpt=<root>`)"
    return (f"## Missing runs\n\n{len(missing)} run(s) the evaluation needs are not under {where}; the "
            "tasks evaluated what they found. Train the missing ones with (then rerun the evaluation):\n\n"
            "```bash\n" + commands_text(missing) + "\n```\n")


def plan_text(specs: Sequence[RunSpec], index: RunIndex) -> str:
    """Every required run as a command; runs already under the root are commented out."""
    lines = [f"# runs the evaluation needs under {index.root or DEFAULT_ROOT} (found ones are commented out)"]
    for spec in specs:
        hit = index.find(spec)
        if hit is not None:
            lines.append(f"# found {spec.label} at {hit['path']}")
            continue
        style = index.find(spec.style) if spec.style is not None else None
        lines.append(f"# {spec.label}")
        lines.append(shlex.join(index.command(spec, style["path"] if style else None)))
    return "\n".join(lines) + "\n"


# -- evaluation data -----------------------------------------------------------------------------
def eval_episodes(root: str, repo_id: str, keys: list[str], split: str = "test") -> tuple[list[W.Episode], str]:
    """Episodes of the evaluation split; falls back to 'val' (then 'train') when it is empty, and says so.
    `split="all"`: every episode (a dataset built only for testing, none of it seen in training)."""
    eps = W.load_episodes(Path(root), repo_id, keys=keys)
    if split == "all":
        if not eps:
            raise EvalError(f"dataset {root} has no episodes")
        return eps, "all"
    for s in (split, "val", "train"):
        chosen = [e for e in eps if e.split == s]
        if chosen:
            return chosen, s
    raise EvalError(f"dataset {root} has no episodes")
