import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mimicam.core.run_log import RunLogger, read_metrics  # noqa: E402


def _rerun_cli() -> str:
    cli = Path(sys.executable).parent / "rerun"
    return str(cli) if cli.exists() else shutil.which("rerun")


def test_logger_writes_verified_rrd_and_metrics(tmp_path):
    with RunLogger(tmp_path, name="unit") as log:
        for step in range(5):
            log.log_scalar("train/loss", 1.0 / (step + 1), step)
        log.log_scalars({"acc": 0.5, "nan": float("nan")}, step=5, prefix="val/")
        log.log_image("sample", np.random.rand(8, 8, 3), step=5)
        fig, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        png = log.log_plot("curve", fig, step=5)
        plt.close(fig)
        log.log_trajectory("world/camera", np.random.rand(10, 3))
        log.log_text("report", "# hello")
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["value"] for r in rows[:5]] == [1.0, 0.5, 1 / 3, 0.25, 0.2]
    assert rows[-1]["name"] == "val/nan" and rows[-1]["value"] is None
    assert png.exists() and png.read_bytes()[:4] == b"\x89PNG"
    out = subprocess.run([_rerun_cli(), "rrd", "verify", str(tmp_path / "unit.rrd")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_rrd_verify_rejects_garbage(tmp_path):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    out = subprocess.run([_rerun_cli(), "rrd", "verify", str(bad)], capture_output=True, text=True)
    assert out.returncode != 0
