"""What decoding one input frame costs here, per megapixel: the ``decode_per_megapixel``
entry of a profile's ``[costs]``, which ``hclt eval --realtime`` charges every frame a
tracker takes beside its detector calls.

Every frame of every sequence below the data root is decoded as ``hclt eval`` decodes it
(``hclt_cli.eval.datasets.read_frame``: the file read, then OpenCV's decoder), ``--repeats``
times; a frame's time is the fastest of its repeats (the machine may be shared, and a
slower repeat measures the other processes, not the decoder), divided by its megapixels.
The cost is the median over the frames, printed per sequence and overall, with OpenCV on
one thread as the ``pc`` profile runs it (JPEG decoding does not use more).

    python benchmarks/decode_cost.py [--repeats 5] [--frames 60]

The data root comes from ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numpy as np

from hclt_cli.eval.datasets import discover, read_frame


def ms_per_megapixel(frames: list[Path], repeats: int) -> list[float]:
    """Per frame: the fastest of ``repeats`` decodes, in ms per megapixel."""
    out = []
    for path in frames:
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            image = read_frame(path)
            best = min(best, time.perf_counter() - t0)
        out.append(best * 1000.0 / (image.shape[0] * image.shape[1] / 1e6))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="decodes per frame (the fastest counts)")
    parser.add_argument("--frames", type=int, default=60, help="frames per sequence")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    every = []
    print(f"{'sequence':<22} {'size':>10} {'ms/frame':>9} {'ms/MP':>7}")
    for seq in sequences:
        frames = list(seq.frames[:args.frames])
        costs = ms_per_megapixel(frames, args.repeats)
        h, w = read_frame(frames[0]).shape[:2]
        print(f"{seq.name:<22} {f'{w}x{h}':>10} {np.median(costs) * w * h / 1e6:9.3f} {np.median(costs):7.3f}")
        every += costs
    print(f"# median over {len(every)} frames of {len(sequences)} sequences, fastest of {args.repeats}, "
          f"{os.cpu_count()} cores")
    print(f"decode_per_megapixel = {np.median(every):.3f}")


if __name__ == "__main__":
    main()
