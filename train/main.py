"""`mimicam-train recipe=<viewpoint|planner|style|motion>`: train one recipe (data windows + model + optimiser) from its Hydra config."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="train")
def _main(cfg: DictConfig) -> None:
    from hydra.errors import InstantiationException

    from mimicam.core.checkpoint import CheckpointError
    from mimicam.datasets.windows import DatasetError
    from mimicam.train.loop import TrainError, train

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    expected = (TrainError, DatasetError, CheckpointError)
    try:
        summary = train(cfg, run_dir)
    except expected as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except InstantiationException as e:  # a recipe's data or model target raised one of ours
        if not isinstance(e.__cause__, expected):
            raise
        print(f"error: {e.__cause__}", file=sys.stderr)
        sys.exit(2)
    if summary.get("last"):
        print(json.dumps({k: summary[k] for k in ("recipe", "steps", "val", "last")}, indent=2))
        print(f"[train] checkpoints: {summary['checkpoints']}")
        print(f"[train] run folder: {run_dir}")


def main() -> None:
    from mimicam.core.cli import run_command

    run_command(_main)


if __name__ == "__main__":
    main()
