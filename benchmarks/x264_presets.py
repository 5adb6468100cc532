"""x264 presets and tunes for the annotated video: CPU per frame, size per frame, quality.

The clip of ``pipeline_throughput.py`` (``otb/uav123_wakeboard7`` at ``--height``, played
forwards and backwards, stored as MPEG-4 Part 2 and decoded back, as ``hclt track`` sees
it) is converted to 4:2:0 once; then every configuration encodes the same ``--frames``
frames through PyAV's libx264 as :mod:`hclt_cli.io.h264` does (CRF 23, no B-frames, a
keyframe every ``--keyframe-s``, half a second by default), interleaved over ``--repeats`` rounds. Each row gives the
process CPU time per frame of the encode alone (median), the bytes per frame, and the
luma PSNR of the decoded frames against what went in.

    python benchmarks/x264_presets.py [--frames 240] [--height 720] [--repeats 3] [--keyframe-s 0.5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
from clips import FPS, write_ping_pong
from rich.console import Console
from rich.table import Table

from hclt_cli.eval.datasets import load_sequence, read_frame
from hclt_cli.io.h264 import CRF, KEYFRAME_S

CONFIGS = [(preset, tune, 1) for preset in ("ultrafast", "superfast", "veryfast")
           for tune in (None, "zerolatency", "fastdecode")] + [
    ("ultrafast", None, 2), ("ultrafast", "zerolatency", 2), ("superfast", None, 2)]
"""(preset, tune, threads)."""


def clip_frames(sequence: Path, frames: int, height: int) -> list[np.ndarray]:
    seq = load_sequence(sequence)
    images = [read_frame(p) for p in seq.frames]
    scale = height / images[0].shape[0]
    size = (round(images[0].shape[1] * scale / 2) * 2, height)
    with tempfile.TemporaryDirectory(prefix="hclt-x264-") as tmp:
        path = Path(tmp) / "clip.mp4"
        write_ping_pong([cv2.resize(image, size, interpolation=cv2.INTER_AREA) for image in images], frames, path)
        capture, out = cv2.VideoCapture(str(path)), []
        while (image := capture.read()[1]) is not None:
            out.append(image)
    return out


def encode(yuvs: list[np.ndarray], width: int, height: int, keyframe_s: float, preset: str, tune: str | None,
           threads: int) -> tuple[float, list[bytes]]:
    """(CPU ms per frame, packets) of one encode."""
    context = av.CodecContext.create("libx264", "w")
    context.width, context.height, context.pix_fmt = width, height, "yuv420p"
    context.time_base, context.framerate = Fraction(1, round(FPS)), Fraction(round(FPS))
    options = {"preset": preset, "crf": str(CRF), "bf": "0", "g": str(round(FPS * keyframe_s))}
    if tune:
        options["tune"] = tune
    context.options = options
    context.thread_count = threads
    packets: list[bytes] = []
    start = time.process_time()
    for i, yuv in enumerate(yuvs):
        picture = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        picture.pts = i
        packets += [bytes(p) for p in context.encode(picture)]
    packets += [bytes(p) for p in context.encode(None)]
    return 1000 * (time.process_time() - start) / len(yuvs), packets


def psnr(packets: list[bytes], yuvs: list[np.ndarray], height: int) -> float:
    decoder = av.CodecContext.create("h264", "r")
    pictures = [p for packet in packets for p in decoder.decode(av.Packet(packet))] + decoder.decode(None)
    mse = statistics.fmean(
        float(np.mean((p.to_ndarray(format="yuv420p")[:height].astype(np.float32) - y[:height]) ** 2))
        for p, y in zip(pictures, yuvs, strict=True))
    return float(10 * np.log10(255 ** 2 / mse))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-root", type=Path, default=Path(os.environ.get("HCLT_DATA_ROOT", "../shared/data")))
    parser.add_argument("--sequence", default="otb/uav123_wakeboard7")
    parser.add_argument("--frames", type=int, default=240)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--keyframe-s", type=float, default=KEYFRAME_S)
    args = parser.parse_args()
    images = clip_frames(args.data_root / args.sequence, args.frames, args.height)
    height, width = images[0].shape[:2]
    yuvs = [cv2.cvtColor(image, cv2.COLOR_BGR2YUV_I420) for image in images]
    cpu: dict[tuple[str, str | None, int], list[float]] = {c: [] for c in CONFIGS}
    sizes, quality = {}, {}
    for _ in range(args.repeats):
        for config in CONFIGS:
            ms, packets = encode(yuvs, width, height, args.keyframe_s, *config)
            cpu[config].append(ms)
            sizes[config] = sum(map(len, packets)) / len(yuvs) / 1024
            quality.setdefault(config, psnr(packets, yuvs, height))
    table = Table(title=f"x264 on {len(yuvs)} frames of {width}x{height}, CRF {CRF}, a keyframe every "
                        f"{args.keyframe_s:g} s (median of {args.repeats})")
    for name in ("preset", "tune", "threads", "CPU ms / frame", "KB / frame", "PSNR dB"):
        table.add_column(name, justify="left" if name in ("preset", "tune") else "right")
    for config in CONFIGS:
        preset, tune, threads = config
        table.add_row(preset, tune or "-", str(threads), f"{statistics.median(cpu[config]):.2f}",
                      f"{sizes[config]:.1f}", f"{quality[config]:.2f}")
    Console().print(table)


if __name__ == "__main__":
    main()
