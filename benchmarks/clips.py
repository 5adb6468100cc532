"""Test clips for the benchmarks that run ``hclt track`` on a video: a sequence's frames
written as an MPEG-4 Part 2 file at 30 FPS."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

FPS = 30.0


def write_ping_pong(images: list[np.ndarray], frames: int, path: Path) -> None:
    """``frames`` frames of ``images`` played forwards, backwards, forwards..., so that the
    motion stays continuous however long the clip is."""
    order = list(range(len(images))) + list(range(len(images) - 2, 0, -1))
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), FPS, (w, h))
    for i in range(frames):
        writer.write(images[order[i % len(order)]])
    writer.release()
