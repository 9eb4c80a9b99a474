"""Side-by-side flight videos: `<run>/flight/<demo>.mp4` = demo | each flown policy."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mimicam.eval.flight.score import progress_index
from mimicam.eval.flight.sim import FlightError, FlightRecord


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = img.copy()
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_side_by_side(path: Path, demo: FlightRecord, flights: dict[str, FlightRecord], fps: float) -> Path:
    """mp4v video: demo | each flown policy, at the flight's frames (demo time-normalised)."""
    names = list(flights)
    N = min(len(f.frames) for f in flights.values())
    j = progress_index(N, len(demo.frames))
    H, W = demo.frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (W * (1 + len(names)), H))
    if not vw.isOpened():
        raise FlightError(f"{path}: OpenCV cannot open an mp4v video writer")
    for i in range(N):
        row = [_label(demo.frames[j[i]], "demo")] + [_label(flights[n].frames[i], n) for n in names]
        vw.write(np.concatenate(row, axis=1))
    vw.release()
    return path
