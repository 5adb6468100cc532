"""What the sampler's blur check costs, next to what tracking a frame costs, in one run.

The issue asks for the FFT blur metric to cost under 10 % of a frame's tracking time.
Both are measured here on the same machine, in the same process, on the same real
frames, interleaved frame by frame so that both see the same load on a shared machine:
the median time of ``blur_metric`` with the default ``SamplerParams`` (and any other
``--blur-size``), and the median time of an HCLT step (``hclt:nanotrack-v3`` with the pc
profile), each on the sequence's 1280×720 frames and on the same frames at 640×360,
tracking the ground-truth target from the first frame.

Each frame is decoded from JPEG bytes held in memory just before it is measured, then
the blur metric runs on it, then the tracker: the order of the live pipeline, where the
grabber decodes a frame, the sampler measures it and the loop tracks it. (Frames
decoded long before, whose pixels have left the caches, cost the metric a fifth to a
third more; a live frame is measured as soon as it is decoded.)

    python benchmarks/blur_cost.py [--model-dir DIR] [--data-root DIR] [--sequence NAME]

Model and data directories default to ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from hclt_cli.eval.datasets import discover, read_frame
from hclt_cli.geometry import Box
from hclt_cli.io.blur import blur_metric
from hclt_cli.params import SamplerParams
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder


def timed(run: Callable[[], object]) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def jpeg(image: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()


def decode(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model-dir", type=Path, default=os.environ.get("HCLT_MODEL_DIR"))
    parser.add_argument("--data-root", type=Path, default=os.environ.get("HCLT_DATA_ROOT"))
    parser.add_argument("--sequence", default="dtb70_Surfing06", help="a 1280x720 sequence")
    parser.add_argument("--warmup", type=int, default=30, help="frames tracked before measuring")
    parser.add_argument("--frames", type=int, default=70, help="frames tracked and measured")
    parser.add_argument("--blur-size", type=int, action="append",
                        help="another blur_size to measure (repeatable); the default always is")
    args = parser.parse_args()
    if args.model_dir is None or args.data_root is None:
        parser.error("give --model-dir and --data-root (or set HCLT_MODEL_DIR, HCLT_DATA_ROOT)")

    sequence = next((s for s in discover(args.data_root) if s.name == args.sequence), None)
    if sequence is None:
        parser.error(f"no sequence {args.sequence!r} below {args.data_root}")
    full = [read_frame(p) for p in sequence.frames[: args.warmup + args.frames + 1]]
    h, w = full[0].shape[:2]
    half = [cv2.resize(f, (w // 2, h // 2), interpolation=cv2.INTER_AREA) for f in full]
    streams = {
        f"{w}x{h}": ([jpeg(f) for f in full], 1.0),
        f"{w // 2}x{h // 2}": ([jpeg(f) for f in half], 0.5),
    }

    default = SamplerParams()
    sizes = [default.blur_size] + sorted(set(args.blur_size or []) - {default.blur_size})
    builder = TrackerBuilder(args.model_dir)
    trackers = {}
    for label, (frames, scale) in streams.items():
        b = sequence.init_box
        trackers[label] = tracker = builder.build("hclt:nanotrack-v3", RuntimeConfig())
        tracker.init(decode(frames[0]), Box(b.x * scale, b.y * scale, b.w * scale, b.h * scale))
        # Warm-up: the first inference calls are slow, and the switch's run-time averages
        # (which decide how often the RD runs) need some frames to forget them.
        for frame in frames[1 : args.warmup + 1]:
            tracker.track(decode(frame))

    step: dict[str, list[float]] = {label: [] for label in streams}
    rd: dict[str, int] = dict.fromkeys(streams, 0)
    blur: dict[tuple[int, str], list[float]] = {}
    for k in range(args.warmup + 1, len(full)):
        for label, (frames, _) in streams.items():
            frame = decode(frames[k])
            for size in sizes:
                blur.setdefault((size, label), []).append(
                    timed(lambda frame=frame, size=size: blur_metric(frame, size, default.blur_radius)))
            start = time.perf_counter()
            result = trackers[label].track(frame)
            step[label].append(time.perf_counter() - start)
            rd[label] += result.record.detector == "RD"

    n = len(step[next(iter(streams))])
    print(f"sequence {sequence.name}: {n} frames, cv2 threads {cv2.getNumThreads()},"
          f" blur_radius {default.blur_radius}")
    for label in streams:
        step_ms = 1000 * statistics.median(step[label])
        mean_ms, rd_share = 1000 * statistics.mean(step[label]), 100 * rd[label] / n
        print(f"{label:9s} HCLT step (hclt:nanotrack-v3) median {step_ms:6.2f} ms"
              f" (mean {mean_ms:.2f} ms, RD on {rd_share:.0f} % of frames)")
        for size in sizes:
            cost = 1000 * statistics.median(blur[(size, label)])
            mark = " (default)" if size == default.blur_size else ""
            print(f"{label:9s}   blur_metric size {size:3d}{mark:10s} median {cost:5.2f} ms"
                  f" = {100 * cost / step_ms:4.1f} % of the HCLT step")


if __name__ == "__main__":
    main()
