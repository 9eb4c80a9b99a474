"""`mimicam-synth`: render a synthetic dataset (Hydra app, config `configs/synth.yaml`).

    mimicam-synth                       # ${size.n_clips} clips into ${paths.synthetic}
    mimicam-synth debug=default out_dir=/tmp/synth
    mimicam-synth dataset=synthetic_random
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig

from mimicam.datasets.synthetic.errors import SynthError

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "configs")


def run(cfg: DictConfig) -> Path:
    """Build the dataset spec from `cfg.dataset` and generate it; returns the output folder."""
    try:
        spec = instantiate(cfg.dataset, _convert_="all")
    except InstantiationException as e:  # surface our own config errors, not Hydra's wrapper
        if isinstance(e.__cause__, SynthError):
            raise e.__cause__ from None
        raise
    out = Path(cfg.out_dir if cfg.get("out_dir") else cfg.paths.synthetic)
    return spec.generate(out, seed=int(cfg.seed), progress=bool(cfg.get("progress", True)))


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="synth")
def _main(cfg: DictConfig) -> None:
    try:
        out = run(cfg)
    except SynthError as e:
        print(f"mimicam-synth: error: {e}", file=sys.stderr)
        sys.exit(2)
    from hydra.core.hydra_config import HydraConfig

    print(f"[synth] run folder: {HydraConfig.get().runtime.output_dir}")
    print(out.resolve())


def main() -> None:
    from mimicam.core.cli import run_command

    run_command(_main)


if __name__ == "__main__":
    main()
