"""What a second onnxruntime thread buys each RD, and what the pools' spinning costs.

Every RD call runs several onnxruntime sessions one after the other (a backbone, then a
fusion or a head, some RDs three heads), each with an intra-op pool of its own. By
onnxruntime's default a pool's threads spin for a while after its run returns, on the
cores the next session's run needs; hclt's sessions stop them as the run ends
(``session.force_spinning_stop``, :func:`hclt_cli.runtime.onnx.session_options`). This
script times each RD's ``detect`` (tracking alone, searching at its last box, as
``detector_costs.py`` does) with 1 and with ``--threads`` intra-op threads, each with the
pools stopped after the run (hclt's sessions) and left spinning (onnxruntime's default),
in alternation over ``--rounds`` rounds so that the host's drift hits every setting
alike. Prints the median ms per call and each setting's ratio to one thread.

    python benchmarks/session_threads.py [--rds lightfc,nanotrack-v2] [--threads 2]
        [--frames 20] [--rounds 2]

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``. OpenCV on 1 thread.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from detector_costs import detect_times
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

import hclt_cli.runtime.onnx as onnx_sessions
from hclt_cli.detectors.base import detector_specs
from hclt_cli.eval.datasets import discover
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

SPINNING = {"stopped after the run": "1", "onnxruntime's default": "0"}
"""The two values of ``session.force_spinning_stop`` compared."""


def timed(builder: TrackerBuilder, rd: str, sequences: list, frames: int, threads: int, stop: str) -> list[float]:
    """Seconds of every usual-region ``detect`` of ``rd`` with ``threads`` intra-op threads
    and ``session.force_spinning_stop`` set to ``stop``."""
    onnx_sessions.STOP_SPINNING_AFTER_RUN = ("session.force_spinning_stop", stop)
    return detect_times(builder, rd, sequences, frames, RuntimeConfig(intra_op_threads=threads, opencv_threads=1))[1.0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    rds = [name for name, spec in detector_specs().items() if spec.kind == "rd"]
    parser.add_argument("--rds", default=",".join(rds), help="comma-separated RDs (default: every RD)")
    parser.add_argument("--threads", type=int, default=2, help="the intra-op threads set against one")
    parser.add_argument("--frames", type=int, default=20, help="frames per sequence")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of every setting, in alternation")
    args = parser.parse_args()
    builder = TrackerBuilder(Path(os.environ["HCLT_MODEL_DIR"]) if "HCLT_MODEL_DIR" in os.environ else None)
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    RuntimeConfig(opencv_threads=1).apply_opencv()
    settings = [(threads, label) for threads in (1, args.threads) for label in SPINNING]
    names = args.rds.split(",")
    times: dict[tuple[str, int, str], list[float]] = {}
    with Progress(transient=True) as progress:
        task = progress.add_task("timing", total=len(names) * args.rounds * len(settings))
        for _ in range(args.rounds):
            for rd in names:
                for threads, label in settings:
                    progress.update(task, description=f"{rd}, {threads} thread(s), {label}")
                    key = (rd, threads, label)
                    times.setdefault(key, []).extend(
                        timed(builder, rd, sequences, args.frames, threads, SPINNING[label]))
                    progress.advance(task)
    table = Table(title=f"median ms per RD call, {len(sequences)} sequences x {args.frames} frames x "
                        f"{args.rounds} rounds, {os.cpu_count()} cores")
    table.add_column("RD")
    for threads, label in settings:
        table.add_column(f"{threads} thread{'s' if threads > 1 else ''}, {label}", justify="right")
    for rd in names:
        one = float(np.median(times[(rd, 1, next(iter(SPINNING)))]))
        cells = []
        for threads, label in settings:
            ms = float(np.median(times[(rd, threads, label)]))
            cells.append(f"{ms * 1000.0:.2f} ({ms / one:.2f}x)")
        table.add_row(rd, *cells)
    Console().print(table)


if __name__ == "__main__":
    main()
