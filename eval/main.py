"""`mimicam-eval task=<style|motion|heldout|viewpoint|planner|flight|real|curves|report|all|plan> ckpt=<root>`.

Runs the chosen evaluation(s) into the Hydra run folder: `<task>/metrics.json`, `plots/*.png`, the
rerun recording `eval_<task>.rrd`, `metrics.jsonl`, and `report.md` over everything in the folder.
A task is `tasks.<name>._target_`, called with run_dir, log, dataset, size and ckpt_root (plus its own
keys); `flight` (eval/flight/) plugs in through configs/eval/flight.yaml the same way.

Evaluation trains nothing: every task finds the runs it needs under `ckpt` by their identity
(`mimicam.eval.runs`), evaluates those and lists the missing ones with the `mimicam-train` command
that makes each (printed, in `missing_runs.md` and in report.md). A single task none of whose runs is
found is an error (exit 2) listing the commands. `task=plan` only prints (and writes `train_plan.sh`)
the commands of every run the configured tasks need.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")
ORDER = ("style", "motion", "heldout", "viewpoint", "planner", "flight", "real", "curves")


def _tasks(cfg: DictConfig) -> dict[str, dict[str, Any]]:
    return {k: dict(v) for k, v in (OmegaConf.to_container(cfg.get("tasks", {}), resolve=True) or {}).items()}


def plan(cfg: DictConfig, run_dir: str | Path | None = None) -> str:
    """`task=plan`: the `mimicam-train` commands of every run the configured tasks need (runs already
    under `ckpt` commented out); written to `<run_dir>/train_plan.sh` when given."""
    from mimicam.eval import runs

    dataset = OmegaConf.to_container(cfg.dataset, resolve=True)
    tasks = _tasks(cfg)
    specs = runs.required_runs(tasks, [t for t in ORDER if t in tasks])
    text = runs.plan_text(specs, runs.RunIndex(None if cfg.ckpt is None else str(cfg.ckpt), dataset))
    if run_dir is not None:
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        (Path(run_dir) / "train_plan.sh").write_text(text)
    return text


def run_eval(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Run `cfg.task` (or every task for `all`) into `run_dir`, then write report.md; returns the results
    ({task: result, "report": path, "missing_runs": [...]})."""
    from hydra.utils import instantiate

    from mimicam.core.run_log import RunLogger
    from mimicam.eval.report import MISSING_RUNS, write_report
    from mimicam.eval.runs import EvalError, MissingRunsError

    run_dir = Path(run_dir)
    task = str(cfg.task)
    tasks = cfg.get("tasks", {})
    if task == "plan":
        text = plan(cfg, run_dir)
        print(text, end="")
        return {"plan": str(run_dir / "train_plan.sh")}
    if task == "all":
        names = [t for t in ORDER if t in tasks]
        if "real" in names and not tasks["real"].get("labels"):  # real clips need human labels
            names.remove("real")
            print("[eval] real skipped: no labels (labels=<csv of clip,style> adds it)")
    elif task in tasks:
        names = [task]
    else:
        raise EvalError(f"unknown task {task!r}; configured tasks: {', '.join(list(tasks) + ['all', 'plan'])}")
    if cfg.get("torch_threads"):
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    dataset = OmegaConf.to_container(cfg.dataset, resolve=True)
    ckpt_root = None if cfg.ckpt is None else str(cfg.ckpt)
    log = RunLogger(run_dir, name=f"eval_{task}")
    results: dict[str, Any] = {}
    missing: dict[str, dict[str, Any]] = {}
    expected = _expected_errors()
    try:
        for name in names:
            t0 = time.time()
            fn = instantiate(tasks[name], _partial_=True, _convert_="all")
            try:
                results[name] = fn(run_dir=run_dir, log=log, dataset=dataset, size=cfg.size, ckpt_root=ckpt_root)
            except expected as e:
                if isinstance(e, MissingRunsError):
                    missing.update({m["ckpt_dir"]: m for m in e.missing})
                if task != "all":
                    if missing:
                        _write_missing(run_dir, list(missing.values()), ckpt_root)
                    raise
                # `all`: one task that cannot run (e.g. no random-camera data) must not sink the others
                (run_dir / name).mkdir(parents=True, exist_ok=True)
                (run_dir / name / "error.json").write_text(json.dumps({"error": f"{type(e).__name__}: {e}"}))
                print(f"[eval] {name} FAILED: {type(e).__name__}: {e}", file=sys.stderr)
                continue
            if isinstance(results[name], dict):
                missing.update({m["ckpt_dir"]: m for m in results[name].get("missing_runs") or []})
            print(f"[eval] {name} done in {time.time() - t0:.1f}s")
        results["missing_runs"] = list(missing.values())
        if missing:
            _write_missing(run_dir, results["missing_runs"], ckpt_root)
            print(f"[eval] missing runs ({len(missing)}), not evaluated; train them with:\n"
                  + "\n".join(m["command"] for m in missing.values()))
        elif (run_dir / MISSING_RUNS).exists():
            (run_dir / MISSING_RUNS).unlink()
        report = write_report(run_dir)
        log.log_text("report", report.read_text())
    finally:
        log.close()
    results["report"] = str(report)
    return results


def _write_missing(run_dir: Path, missing: list[dict[str, Any]], root: str | None) -> None:
    from mimicam.eval.report import MISSING_RUNS
    from mimicam.eval.runs import missing_markdown

    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / MISSING_RUNS).write_text(missing_markdown(missing, root))


def _expected_errors() -> tuple[type[Exception], ...]:
    """Errors that mean 'cannot run as configured' (bad data, checkpoints, config), not a bug."""
    from hydra.errors import InstantiationException

    from mimicam.core.checkpoint import CheckpointError
    from mimicam.datasets.windows import DatasetError
    from mimicam.eval.runs import EvalError

    return (EvalError, DatasetError, CheckpointError, InstantiationException)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="eval")
def _main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        out = run_eval(cfg, run_dir)
    except _expected_errors() as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    if "plan" in out:
        print(f"[eval] plan: {out['plan']}", file=sys.stderr)
        return
    print(f"[eval] report: {out['report']}")
    print(f"[eval] run folder: {run_dir}")


def main() -> None:
    from mimicam.core.cli import run_command

    run_command(_main)


if __name__ == "__main__":
    main()
