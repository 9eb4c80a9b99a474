"""Run logging: a rerun recording (`.rrd`, no viewer needed) plus a plain `metrics.jsonl` beside it.

Every command logs through `RunLogger`; swapping the backend touches this file only.
"""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np


class RunLogger:
    """Logs scalars, images, plots, 3D trajectories and text of one run.

    Files: `<run_dir>/<name>.rrd` (rerun recording) and `<run_dir>/metrics.jsonl` (one JSON object
    per scalar: {"step", "name", "value", "time"}); plots are also saved as PNG under `plots/`.
    """

    def __init__(self, run_dir: str | Path, name: str = "run", application_id: str = "mimicam",
                 enabled: bool = True):
        import rerun as rr

        self._rr = rr
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.rrd_path = self.run_dir / f"{name}.rrd"
        self.metrics_path = self.run_dir / "metrics.jsonl"
        self.plots_dir = self.run_dir / "plots"
        self.enabled = enabled
        self._rec = None
        if enabled:
            self._rec = rr.RecordingStream(application_id, recording_id=f"{name}-{time.time_ns()}")
            self._rec.save(str(self.rrd_path))
        self._metrics = open(self.metrics_path, "a", encoding="utf-8")

    # -- time -------------------------------------------------------------------------------------
    def _at(self, step: int | None) -> None:
        if self._rec is not None and step is not None:
            self._rec.set_time("step", sequence=int(step))

    # -- scalars ----------------------------------------------------------------------------------
    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        """One scalar (loss, metric) at a step, to both the recording and metrics.jsonl."""
        value = float(value)
        rec = {"step": step, "name": name, "value": value if math.isfinite(value) else None,
               "time": time.time()}
        self._metrics.write(json.dumps(rec) + "\n")
        self._metrics.flush()
        if self._rec is not None and math.isfinite(value):
            self._at(step)
            self._rec.log(name, self._rr.Scalars(value))

    def log_scalars(self, values: dict[str, float], step: int | None = None, prefix: str = "") -> None:
        for k, v in values.items():
            self.log_scalar(f"{prefix}{k}", v, step)

    # -- images and plots -------------------------------------------------------------------------
    def log_image(self, name: str, image: np.ndarray, step: int | None = None) -> None:
        """An RGB (H, W, 3) uint8 or float [0, 1] image, or a (H, W) grayscale image."""
        img = np.asarray(image)
        if img.dtype != np.uint8:
            img = (np.clip(img, 0.0, 1.0) * 255).astype(np.uint8)
        if self._rec is not None:
            self._at(step)
            self._rec.log(name, self._rr.Image(img))

    def log_plot(self, name: str, fig: Any, step: int | None = None, save_png: bool = True) -> Path | None:
        """A matplotlib figure: saved as `plots/<name>.png` and logged as an image."""
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        png = buf.getvalue()
        path = None
        if save_png:
            path = self.plots_dir / f"{name.replace('/', '_')}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(png)
        if self._rec is not None:
            self._at(step)
            self._rec.log(name, self._rr.EncodedImage(contents=png, media_type="image/png"))
        return path

    # -- 3D and text ------------------------------------------------------------------------------
    def log_trajectory(self, name: str, points: np.ndarray, step: int | None = None,
                       color: tuple[int, int, int] | None = None) -> None:
        """A 3D polyline (N, 3) in world metres (camera path, subject path)."""
        if self._rec is not None:
            self._at(step)
            self._rec.log(name, self._rr.LineStrips3D([np.asarray(points, np.float32)],
                                                       colors=[color] if color else None))

    def log_points3d(self, name: str, points: np.ndarray, step: int | None = None) -> None:
        if self._rec is not None:
            self._at(step)
            self._rec.log(name, self._rr.Points3D(np.asarray(points, np.float32)))

    def log_text(self, name: str, text: str, markdown: bool = True) -> None:
        if self._rec is not None:
            media = self._rr.MediaType.MARKDOWN if markdown else self._rr.MediaType.TEXT
            self._rec.log(name, self._rr.TextDocument(text, media_type=media), static=True)

    # -- lifetime ---------------------------------------------------------------------------------
    def close(self) -> None:
        if self._rec is not None:
            self._rec.flush()
            self._rec = None
        if not self._metrics.closed:
            self._metrics.close()

    def __enter__(self) -> "RunLogger":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def read_metrics(path: str | Path) -> list[dict[str, Any]]:
    """Parse a metrics.jsonl file."""
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
