"""`mimicam-eval task=<style|motion|heldout|viewpoint|planner|flight|report|all> ckpt=...`.

Runs the chosen evaluation(s) into the Hydra run folder: `<task>/metrics.json`, `plots/*.png`, the
rerun recording `eval_<task>.rrd`, `metrics.jsonl`, and `report.md` over everything in the folder.
A task is `tasks.<name>._target_`, called with run_dir, log, dataset, size and ckpt_root (plus its own
keys); `flight` (eval/flight.py) plugs in through configs/eval/flight.yaml the same way.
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
ORDER = ("style", "motion", "heldout", "viewpoint", "planner", "flight")


def run_eval(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Run `cfg.task` (or every task for `all`) into `run_dir`, then write report.md; returns the results."""
    from hydra.utils import instantiate

    from mimicam.eval.report import write_report
    from mimicam.eval.runs import EvalError
    from mimicam.train.run_log import RunLogger

    run_dir = Path(run_dir)
    task = str(cfg.task)
    tasks = cfg.get("tasks", {})
    if task == "all":
        names = [t for t in ORDER if t in tasks]
    elif task in tasks:
        names = [task]
    else:
        raise EvalError(f"unknown task {task!r}; configured tasks: {', '.join(list(tasks) + ['all'])}")
    if cfg.get("torch_threads"):
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    dataset = OmegaConf.to_container(cfg.dataset, resolve=True)
    from mimicam.eval import runs

    runs.STAGE_OVERRIDES.clear()
    runs.STAGE_OVERRIDES.update(OmegaConf.to_container(cfg.get("train_overrides", {}), resolve=True) or {})
    log = RunLogger(run_dir, name=f"eval_{task}")
    results: dict[str, Any] = {}
    expected = _expected_errors()
    try:
        for name in names:
            t0 = time.time()
            fn = instantiate(tasks[name], _partial_=True, _convert_="all")
            try:
                results[name] = fn(run_dir=run_dir, log=log, dataset=dataset, size=cfg.size,
                                   ckpt_root=None if cfg.ckpt is None else str(cfg.ckpt))
            except expected as e:
                if task != "all":
                    raise
                # `all`: one task that cannot run (e.g. no random-camera data) must not sink the others
                (run_dir / name).mkdir(parents=True, exist_ok=True)
                (run_dir / name / "error.json").write_text(json.dumps({"error": f"{type(e).__name__}: {e}"}))
                print(f"[eval] {name} FAILED: {type(e).__name__}: {e}", file=sys.stderr)
                continue
            print(f"[eval] {name} done in {time.time() - t0:.1f}s")
        report = write_report(run_dir)
        log.log_text("report", report.read_text())
    finally:
        log.close()
    results["report"] = str(report)
    return results


def _expected_errors() -> tuple[type[Exception], ...]:
    """Errors that mean 'cannot run as configured' (bad data, checkpoints, config), not a bug."""
    from hydra.errors import InstantiationException

    from mimicam.datasets.windows import DatasetError
    from mimicam.eval.runs import EvalError
    from mimicam.train.checkpoint import CheckpointError
    from mimicam.train.loop import TrainError

    return (EvalError, DatasetError, CheckpointError, TrainError, InstantiationException)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="eval")
def _main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        out = run_eval(cfg, run_dir)
    except _expected_errors() as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    print(f"[eval] report: {out['report']}")
    print(f"[eval] run folder: {run_dir}")


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
