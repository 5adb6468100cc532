"""Per-call cost of every detector on this machine: the ``[costs]`` table of a profile.

The modelled scheduling clock (``hclt_cli.loop.clock``) charges each detector call a
fixed cost from the device profile, so that a schedule does not depend on the machine's
load. This script measures those costs here: every detector (each RD and the FD) tracks
the first ``--frames`` frames of every sequence below the data root on its own, and the
median wall time of its ``detect`` calls is its cost; an RD with a narrower search is
also timed over that region, each frame's two calls one after the other, and its
``<rd>-narrow`` cost printed with its ratio to the usual call (the ratio carries to
another host better than either time). ``loop`` is the hybrid's own work
per step, everything but the detector calls, measured the same way on ``hclt:<rd>``
with the economy schedule of the ``pc`` profile. Threads: 1 onnxruntime, 1 OpenCV, as
the ``pc`` profile runs them. Prints the TOML table to paste into a profile.

    python benchmarks/detector_costs.py [--frames 60] [--rd vittrack]

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import cast

import numpy as np

from hclt_cli.detectors.base import Detection, Detector, ReliableDetector, detector_specs
from hclt_cli.eval.datasets import discover, read_frame
from hclt_cli.geometry import Box
from hclt_cli.params import NARROW_SUFFIX, load_profile
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder


def detect_times(
    builder: TrackerBuilder, name: str, sequences: list, frames: int, runtime: RuntimeConfig
) -> dict[float, list[float]]:
    """Wall seconds of every ``detect`` of ``name`` tracking alone (search at its last box),
    by search region: the usual one and, for an RD that has one, the narrower one on the
    same frames (the usual search's box is the one tracked)."""
    times: dict[float, list[float]] = {}
    for seq in sequences:
        images = [read_frame(p) for p in seq.frames[:frames]]
        detector = builder.detector(name, runtime)
        detector.init(images[0], seq.init_box)
        narrow: float | None = getattr(detector, "narrow_region", None)
        regions = [1.0] if narrow is None else [1.0, narrow]
        box = seq.init_box
        for region in regions:
            _detect(detector, images[0], box, region)  # warm-up, not timed
        for image in images[1:]:
            for region in reversed(regions):
                t0 = time.perf_counter()
                det = _detect(detector, image, box, region)
                times.setdefault(region, []).append(time.perf_counter() - t0)
            box = det.box
    return times


def _detect(detector: Detector, image: np.ndarray, box: Box, region: float) -> Detection:
    """One search at ``box``; the FD, which has one region, is not asked for one."""
    if region == 1.0:
        return detector.detect(image, box.center, box.size)
    return cast(ReliableDetector, detector).detect(image, box.center, box.size, search_scale=region)


def loop_times(builder: TrackerBuilder, rd: str, sequences: list, frames: int, runtime: RuntimeConfig) -> list[float]:
    """Wall seconds per hybrid step outside the detector calls (the step less its detect brackets)."""
    params = load_profile("pc").params({"runtime.rd": rd, "recovery.worker": "inline"})
    times = []
    for seq in sequences:
        images = [read_frame(p) for p in seq.frames[:frames]]
        tracker = builder.hybrid(params, runtime)
        tracker.init(images[0], seq.init_box)
        for image in images[1:]:
            record = tracker.step(image)
            times.append((record.t_step_ms - record.t_detect_ms - record.t_sweep_ms) / 1000.0)
        tracker.close()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per sequence")
    parser.add_argument("--rd", default="vittrack", help="the RD of the hybrid whose loop is timed")
    args = parser.parse_args()
    builder = TrackerBuilder(Path(os.environ["HCLT_MODEL_DIR"]) if "HCLT_MODEL_DIR" in os.environ else None)
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    runtime = RuntimeConfig(intra_op_threads=1, opencv_threads=1)
    runtime.apply_opencv()
    print(f"# median ms per call, {len(sequences)} sequences x {args.frames} frames, "
          f"1 thread, {os.cpu_count()} cores")
    print("[costs]")
    for name in detector_specs():
        times = detect_times(builder, name, sequences, args.frames, runtime)
        usual = float(np.median(times.pop(1.0)))
        print(f'"{name}" = {usual * 1000.0:.3f}')
        for narrow in times.values():
            cost = float(np.median(narrow))
            print(f'"{name}{NARROW_SUFFIX}" = {cost * 1000.0:.3f}  # {cost / usual:.3f} of a usual call')
    loop = loop_times(builder, args.rd, sequences, args.frames, runtime)
    print(f"loop = {max(np.median(loop), 0.0) * 1000.0:.3f}")


if __name__ == "__main__":
    main()
