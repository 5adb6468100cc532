"""What an RD call costs when it is not the only thing the machine does: back to back
against one call every few frames.

The RD alone calls its networks on every frame; the hybrid calls them on a quarter of the
frames, with the FD's detections between. Timed on this machine, the spaced calls can be
dearer than the back-to-back ones that ``detector_costs.py`` (and so a profile's
``[costs]`` and the modelled clock) measure. This script tells what the spacing itself
costs from what the work between the calls does to them: for each RD, over the same
frames, each call searching at the ground-truth box of its frame, four ways in turn on
every sequence (the order rotating from one sequence to the next, after an untimed call
on the sequence's first frame, so that no way always runs first):

- ``back to back``: the RD on every frame;
- ``FD between``: the RD on every ``--every``-th frame, the KCF's detection on the frames
  between (what the hybrid's FD frames ask of the machine);
- ``idle between``: the same spacing, the machine left idle as long as the FD took (at
  least: a sleep this short overshoots);
- ``busy between``: the same spacing, a Python loop spinning that long.

Printed per RD: the mean and median call time of each way and the mean's ratio to back to
back. Threads: 1 onnxruntime, 1 OpenCV, as the ``pc`` profile runs them.

    python benchmarks/call_spacing.py [--rds nanotrack-v2,vittrack] [--every 4] [--frames 120]

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import track
from rich.table import Table

from hclt_cli.detectors.base import Detector
from hclt_cli.eval.datasets import discover, read_frame
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

WAYS = ("back to back", "FD between", "idle between", "busy between")


def _spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def _boxes(gt: tuple[Box | None, ...], first: Box) -> list[Box]:
    """Each frame's ground-truth box, the last known one where the target is absent."""
    boxes, last = [], first
    for box in gt:
        last = box if box is not None else last
        boxes.append(last)
    return boxes


def _timed(call: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def measure(rd: Detector, fd: Detector, images: list[np.ndarray], boxes: list[Box], every: int,
            times: dict[str, list[float]], first: int) -> None:
    """One sequence's RD calls, each way in turn from the ``first``-th of :data:`WAYS` on
    (see the module docstring)."""
    def rd_call(k: int) -> float:
        return _timed(lambda: rd.detect(images[k], boxes[k].center, boxes[k].size))

    def fd_call(k: int) -> float:
        return _timed(lambda: fd.detect(images[k], boxes[k].center, boxes[k].size))

    frames = range(1, len(images))
    pause = statistics.mean(fd_call(k) for k in frames)  # what the FD's frames take here
    rd_call(0)  # untimed: the first call of a sequence sets its buffers up
    waits: dict[str, Callable[[int], object] | None] = {
        "back to back": None, "FD between": fd_call,
        "idle between": lambda _k: time.sleep(pause), "busy between": lambda _k: _spin(pause)}
    for way in WAYS[first:] + WAYS[:first]:
        wait = waits[way]
        for k in frames:
            if wait is None or k % every == 0:
                times[way].append(rd_call(k))
            else:
                wait(k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rds", default="nanotrack-v2,vittrack")
    parser.add_argument("--every", type=int, default=4, help="the spaced ways call the RD on every N-th frame")
    parser.add_argument("--frames", type=int, default=120, help="frames of each sequence")
    args = parser.parse_args()
    if args.every < 2:
        parser.error("--every must be at least 2")
    builder = TrackerBuilder(Path(os.environ["HCLT_MODEL_DIR"]) if "HCLT_MODEL_DIR" in os.environ else None)
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    runtime = RuntimeConfig(intra_op_threads=1, opencv_threads=1)
    runtime.apply_opencv()
    rds = args.rds.split(",")
    table = Table(title=f"An RD call back to back and on every {args.every}th frame (ms), {len(sequences)} "
                        f"sequences, first {args.frames} frames each, 1 thread ({os.cpu_count()} cores)")
    table.add_column("RD")
    for way in WAYS:
        table.add_column(f"{way}: mean / median", justify="right")
        if way != "back to back":
            table.add_column("×", justify="right")
    for name in track(rds, description=f"{len(rds)} RDs, {len(sequences)} sequences"):
        times: dict[str, list[float]] = {way: [] for way in WAYS}
        for n, seq in enumerate(sequences):
            images = [read_frame(p) for p in seq.frames[:args.frames]]
            rd, fd = builder.detector(name, runtime), builder.detector("kcf", runtime, kind="fd")
            rd.init(images[0], seq.init_box)
            fd.init(images[0], seq.init_box)
            measure(rd, fd, images, _boxes(seq.gt[:args.frames], seq.init_box), args.every, times, n % len(WAYS))
        base = statistics.mean(times["back to back"])
        cells = [name]
        for way in WAYS:
            mean, median = statistics.mean(times[way]), statistics.median(times[way])
            cells.append(f"{mean * 1e3:.3f} / {median * 1e3:.3f}")
            if way != "back to back":
                cells.append(f"{mean / base:.2f}" if math.isfinite(mean / base) else "—")
        table.add_row(*cells)
    Console(width=200).print(table)


if __name__ == "__main__":
    main()
