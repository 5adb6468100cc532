"""Tracker throughput and accuracy of HCLT against its RD alone, side by side in one run.

For each RD, the RD alone (``hclt eval``'s plain tracker) and the hybrid ``hclt:<rd>``
with a fixed RD share track the same decoded frames of every sequence, frame by frame
in alternation, so machine load hits both alike. Reported: tracker FPS of each (frames
/ time inside the tracker call, init excluded), their ratio, the sequence-mean success
AUC of each, the hybrid's actual RD share (the FD fallback, off by default, adds RD
frames to the fixed share; the quality gate is off in fixed-share mode), and the mean
per-frame time of the hybrid's RD and FD frames. The FD (KCF) also runs one detection
on each of the same frames, for the **ceiling**: the speed-up the hybrid would have at
exactly the requested share if the loop cost nothing beyond its two detectors,
``t_RD / (share·t_RD + (1 − share)·t_FD)``, from the measured times of the RD alone and
of that detection. The hybrid can only approach it; where the ceiling itself is below a
target, no loop reaches that target with these detectors on this machine.
Single-threaded (1 onnxruntime thread, 1 OpenCV thread), as on one core of a
small board.

    python benchmarks/hybrid_speedup.py [--rds vittrack,nanotrack-v3,fear-xs,lighttrack-m]
        [--share 0.33] [--param name=value ...] [--json out.json]

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np
from rich.console import Console
from rich.table import Table

from hclt_cli.eval.datasets import discover, read_frame
from hclt_cli.eval.metrics import overall_metrics, sequence_metrics
from hclt_cli.params import load_profile, parse_assignments
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder


def measure(rd: str, share: float, overrides: dict[str, str], builder: TrackerBuilder, sequences: list) -> dict:
    runtime = RuntimeConfig(intra_op_threads=1, opencv_threads=1)
    runtime.apply_opencv()
    values = {"runtime.rd": rd, "rd_share": str(share), "recovery.worker": "inline", **overrides}
    params = load_profile("pc").params().with_values(values)
    alone_s = hybrid_s = fd_s = 0.0
    frames = rd_frames = 0
    step_ms: dict[str, list[float]] = {"RD": [], "FD": []}
    alone_metrics, hybrid_metrics = [], []
    for seq in sequences:
        images = [read_frame(p) for p in seq.frames]
        alone = builder.build(rd, runtime)
        hybrid = builder.hybrid(params, runtime)
        fd = builder.detector(params.runtime.fd, runtime, kind="fd")
        alone.init(images[0], seq.init_box)
        hybrid.init(images[0], seq.init_box)
        fd.init(images[0], seq.init_box)
        boxes_alone, boxes_hybrid = [seq.init_box], [seq.init_box]
        for image in images[1:]:
            t0 = time.perf_counter()
            boxes_alone.append(alone.track(image).box)
            t1 = time.perf_counter()
            result = hybrid.track(image)
            t2 = time.perf_counter()
            fd.detect(image, seq.init_box.center, seq.init_box.size)  # what an FD frame asks of it
            t3 = time.perf_counter()
            boxes_hybrid.append(result.box)
            alone_s += t1 - t0
            hybrid_s += t2 - t1
            fd_s += t3 - t2
            record = result.info["record"]
            step_ms[record.detector].append((t2 - t1) * 1000.0)
            rd_frames += record.detector == "RD"
            frames += 1
        hybrid.close()
        alone_metrics.append(sequence_metrics(seq.name, boxes_alone, seq.gt))
        hybrid_metrics.append(sequence_metrics(seq.name, boxes_hybrid, seq.gt))
    auc_alone = overall_metrics(alone_metrics).sequence_mean.auc
    auc_hybrid = overall_metrics(hybrid_metrics).sequence_mean.auc
    t_rd, t_fd = alone_s / frames, fd_s / frames
    return {
        "rd": rd, "share": share, "frames": frames,
        "fps_alone": frames / alone_s, "fps_hybrid": frames / hybrid_s, "speedup": alone_s / hybrid_s,
        "fd_alone_ms": t_fd * 1000.0, "ceiling": t_rd / (share * t_rd + (1.0 - share) * t_fd),
        "auc_alone": auc_alone, "auc_hybrid": auc_hybrid, "delta_auc": auc_hybrid - auc_alone,
        "rd_share": rd_frames / frames,
        "rd_frame_ms": float(np.mean(step_ms["RD"])) if step_ms["RD"] else float("nan"),
        "fd_frame_ms": float(np.mean(step_ms["FD"])) if step_ms["FD"] else float("nan"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rds", default="vittrack,nanotrack-v3,fear-xs,lighttrack-m")
    parser.add_argument("--share", type=float, default=1 / 3)
    parser.add_argument("--param", action="append", default=[])
    parser.add_argument("--sequences", default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    builder = TrackerBuilder(Path(os.environ["HCLT_MODEL_DIR"]) if "HCLT_MODEL_DIR" in os.environ else None)
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    if args.sequences:
        wanted = set(args.sequences.split(","))
        sequences = [s for s in sequences if s.name in wanted]
    overrides = parse_assignments(args.param)
    rows = [measure(rd, args.share, overrides, builder, sequences) for rd in args.rds.split(",")]
    table = Table(title=f"RD alone vs hclt:<rd> at RD share {args.share:.2f}, side by side, "
                        f"{rows[0]['frames']} frames of {len(sequences)} sequences, 1 thread "
                        f"({os.cpu_count()} cores, OpenCV {cv2.__version__})")
    for col in ("RD", "RD FPS", "hybrid FPS", "speed-up", "ceiling", "AUC RD", "AUC hybrid", "ΔAUC", "RD share",
                "RD frame ms", "FD frame ms", "FD alone ms"):
        table.add_column(col, justify="left" if col == "RD" else "right")
    for r in rows:
        table.add_row(r["rd"], f"{r['fps_alone']:.0f}", f"{r['fps_hybrid']:.0f}", f"{r['speedup']:.2f}×",
                      f"{r['ceiling']:.2f}×",
                      f"{r['auc_alone']:.3f}", f"{r['auc_hybrid']:.3f}", f"{r['delta_auc']:+.3f}",
                      f"{r['rd_share']:.0%}", f"{r['rd_frame_ms']:.2f}", f"{r['fd_frame_ms']:.2f}",
                      f"{r['fd_alone_ms']:.2f}")
    Console(width=160).print(table)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"share": args.share, "overrides": overrides, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
