"""`mimicam-export ckpt=<checkpoint dir> [out=<dir>]`: checkpoint → TorchScript file for the drone."""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "configs")


class ExportInputError(Exception):
    """The checkpoint lacks what the exporter needs (e.g. example inputs for the parity check)."""


def export_checkpoint(ckpt: str | Path, exporter, out: str | Path | None = None, name: str | None = None,
                      which: str = "last") -> Path:
    """Export the model of a checkpoint folder; parity is checked on its saved example inputs."""
    from mimicam.core.checkpoint import load_example_inputs, load_model, resolve_checkpoint

    folder = resolve_checkpoint(ckpt, which)
    meta = json.loads((folder / "config.json").read_text())
    model = load_model(folder)
    inputs = load_example_inputs(folder)
    if inputs is None:
        raise ExportInputError(f"{folder}: no example_inputs.safetensors (input_0..input_k, forward-arg order); "
                               "the parity check needs a real batch: re-save the checkpoint with example_inputs")
    stem = name or meta.get("recipe") or type(model).__name__
    out_dir = Path(out) if out is not None else folder / "export"
    extra = {"config": meta, "checkpoint": str(folder), "recipe": meta.get("recipe"), "step": meta.get("step")}
    return exporter(model, inputs, out_dir / f"{stem}.pt", extra)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="export")
def _main(cfg: DictConfig) -> None:
    import sys

    from hydra.core.hydra_config import HydraConfig

    from mimicam.core.checkpoint import CheckpointError
    from mimicam.export.torchscript import ExportParityError

    exporter = instantiate(cfg.export)
    try:
        path = export_checkpoint(cfg.ckpt, exporter, cfg.out, cfg.name, cfg.which)
    except (CheckpointError, ExportInputError, ExportParityError) as e:
        print(f"mimicam-export: error: {e}", file=sys.stderr)
        sys.exit(2)
    print(f"[export] run folder: {HydraConfig.get().runtime.output_dir}")
    print(path)


def main() -> None:
    from mimicam.core.cli import run_command

    run_command(_main)


if __name__ == "__main__":
    main()
