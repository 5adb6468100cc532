"""Tracker throughput and accuracy of HCLT against its RD alone, side by side in one run,
with the loop's own work per FD frame split by stage.

For each RD, the RD alone (``hclt eval``'s plain tracker) and the hybrid ``hclt:<rd>``
(the ``pc`` profile with that RD: its budget schedule; ``--share S`` for a fixed RD
share instead) track the same decoded frames of every sequence, frame by frame in
alternation, so machine load hits both alike; with ``--apart`` each sequence by the RD
alone and then by the hybrid, as ``hclt eval`` runs them. Reported per RD:

- tracker FPS of each (frames / time inside the tracker call, init excluded), their ratio,
  the sequence-mean success AUC of each, and the hybrid's RD share;
- the **ceiling**: the speed-up the hybrid would have with the detector calls it made if
  the loop cost nothing beyond them, ``t_RD / (r·t_RD + f·t_FD)`` with ``r`` and ``f``
  its RD and FD calls per frame (every cause: a LOST frame's recovery calls count), from
  the RD alone's time and the FD's own detection time, both measured in this run;
- the **loop's own work per FD frame**: the step less every detector call made in it
  (the FD's detection, and an RD detection where the FD was doubted), split by the
  record's stage brackets — predict, feature points (``feedforward``: LK and the FD
  correction), quality (histogram, retention, ``Q_t``, hysteresis), update (observer,
  state machine, recovery hand-over) — with the FD's re-training from the last RD box
  apart; what no bracket holds (the switch, the record) is ``other``;
- **where the hybrid's time goes**, per frame: its RD calls, its FD detections, the FD's
  re-training and the loop's own work, and an RD call's mean time inside the hybrid beside
  the RD alone's. With ``--apart`` the two can differ on the same frames: the RD alone
  runs on every frame and finds its weights and buffers in the caches, the hybrid's RD
  after a run of FD frames may not (in alternation both find what the other left).

Single-threaded (1 onnxruntime thread, 1 OpenCV thread), as on one core of a small board.

    python benchmarks/hybrid_speedup.py [--rds vittrack,nanotrack-v2] [--share 0.33]
        [--apart] [--param name=value ...] [--json out.json]

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT`` (LightFC fp32 from the
user cache after ``hclt models pull lightfc_fp32``).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.console import Console
from rich.progress import track
from rich.table import Table

from hclt_cli.eval.datasets import discover, read_frame
from hclt_cli.eval.metrics import overall_metrics, sequence_metrics
from hclt_cli.io.json_out import write_json
from hclt_cli.params import load_profile, parse_assignments
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

STAGES = ("predict", "feedforward", "quality", "update")
"""The record's brackets (``t_<stage>_ms``) the loop's own work is split into."""


class Timed:
    """Times every ``detect`` and ``update`` call of one detector into ``calls``, whoever
    makes it: the methods are replaced on the detector object itself, so the calls of
    the loop's recovery search and sweep, which hold the same RD, are timed too."""

    def __init__(self, detector: Any) -> None:
        self.calls: list[tuple[str, float]] = []
        for method in ("detect", "update"):
            setattr(detector, method, self._timed(method, getattr(detector, method)))

    def _timed(self, method: str, inner: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            out = inner(*args, **kwargs)
            self.calls.append((method, time.perf_counter() - t0))
            return out
        return call

    def take(self) -> list[tuple[str, float]]:
        calls, self.calls = self.calls, []
        return calls


def measure(rd: str, overrides: dict[str, str], builder: TrackerBuilder, sequences: list, apart: bool) -> dict:
    runtime = RuntimeConfig(intra_op_threads=1, opencv_threads=1)
    runtime.apply_opencv()
    params = load_profile("pc").params({"runtime.rd": rd, "recovery.worker": "inline", **overrides})
    alone_s = hybrid_s = fd_s = 0.0
    frames = rd_frames = fd_frames = rd_calls = fd_calls = 0
    spent = {"RD calls": 0.0, "FD detections": 0.0, "FD re-training": 0.0}
    rd_detections = 0
    own: dict[str, list[float]] = {s: [] for s in (*STAGES, "FD re-training", "other", "total")}
    alone_metrics, hybrid_metrics = [], []
    for seq in sequences:
        images = [read_frame(p) for p in seq.frames]
        alone = builder.build(rd, runtime)
        hybrid = builder.hybrid(params, runtime)
        fd = builder.detector(params.runtime.fd, runtime, kind="fd")
        alone.init(images[0], seq.init_box)
        hybrid.init(images[0], seq.init_box)
        rd_timed, fd_timed = Timed(hybrid.rd), Timed(hybrid.fd)
        fd.init(images[0], seq.init_box)
        boxes_alone, boxes_hybrid = [seq.init_box], [seq.init_box]
        for who, image in _order(images[1:], apart):
            if who == "alone":
                t0 = time.perf_counter()
                boxes_alone.append(alone.track(image).box)
                alone_s += time.perf_counter() - t0
                continue
            t1 = time.perf_counter()
            result = hybrid.track(image)
            t2 = time.perf_counter()
            fd.detect(image, seq.init_box.center, seq.init_box.size)  # what an FD frame asks of it
            t3 = time.perf_counter()
            boxes_hybrid.append(result.box)
            hybrid_s += t2 - t1
            fd_s += t3 - t2
            record = result.record
            rd_made, fd_made = rd_timed.take(), fd_timed.take()
            calls = rd_made + fd_made
            spent["RD calls"] += sum(t for m, t in rd_made if m == "detect")
            rd_detections += sum(m == "detect" for m, _ in rd_made)
            spent["FD detections"] += sum(t for m, t in fd_made if m == "detect")
            spent["FD re-training"] += sum(t for m, t in fd_made if m == "update")
            rd_frames += record.detector == "RD"
            rd_calls += record.rd_calls
            fd_calls += record.fd_calls
            frames += 1
            if record.detector == "FD" and record.state == "NORMAL":
                fd_frames += 1
                _split_own(record, calls, own)
        hybrid.close()
        alone_metrics.append(sequence_metrics(seq.name, boxes_alone, seq.gt))
        hybrid_metrics.append(sequence_metrics(seq.name, boxes_hybrid, seq.gt))
    auc_alone = overall_metrics(alone_metrics).sequence_mean.auc
    auc_hybrid = overall_metrics(hybrid_metrics).sequence_mean.auc
    t_rd, t_fd, share = alone_s / frames, fd_s / frames, rd_frames / frames
    rd_per_frame, fd_per_frame = rd_calls / frames, fd_calls / frames
    return {
        "rd": rd, "frames": frames, "rd_share": share, "rd_calls": rd_per_frame, "fd_calls": fd_per_frame,
        "fps_alone": frames / alone_s, "fps_hybrid": frames / hybrid_s, "speedup": alone_s / hybrid_s,
        "fd_alone_ms": t_fd * 1000.0, "rd_alone_ms": t_rd * 1000.0,
        "ceiling": t_rd / (rd_per_frame * t_rd + fd_per_frame * t_fd),
        "auc_alone": auc_alone, "auc_hybrid": auc_hybrid, "delta_auc": auc_hybrid - auc_alone,
        "fd_frames": fd_frames,
        "rd_call_ms_in_hybrid": spent["RD calls"] / max(rd_detections, 1) * 1000.0,
        "rd_detections_timed": rd_detections / frames,
        "hybrid_ms_per_frame": {**{k: v / frames * 1000.0 for k, v in spent.items()},
                                "loop": (hybrid_s - sum(spent.values())) / frames * 1000.0,
                                "total": hybrid_s / frames * 1000.0},
        "own_ms_per_fd_frame": {k: float(np.mean(v)) if v else float("nan") for k, v in own.items()},
    }


def _order(images: list[np.ndarray], apart: bool) -> Iterator[tuple[str, np.ndarray]]:
    """The frames of a sequence as the two trackers take them: in alternation, frame by
    frame, or ``apart``: the RD alone through the whole sequence, then the hybrid, as
    ``hclt eval`` runs them (each finding the caches as its own steps leave them)."""
    if apart:
        yield from (("alone", image) for image in images)
        yield from (("hybrid", image) for image in images)
        return
    for image in images:
        yield "alone", image
        yield "hybrid", image


def _split_own(record: Any, calls: list[tuple[str, float]], own: dict[str, list[float]]) -> None:
    """One NORMAL FD frame's own work (ms): the step less its detector calls, by bracket.
    On such a frame the FD's only re-training is the one deferred from the last RD frame,
    which runs inside the detect bracket, so what the four brackets and it do not hold is
    the loop's glue (``other``)."""
    detect_ms = sum(s for m, s in calls if m == "detect") * 1000.0
    retrain_ms = sum(s for m, s in calls if m == "update") * 1000.0
    total = record.t_step_ms - detect_ms
    brackets = [getattr(record, f"t_{stage}_ms") for stage in STAGES]
    for stage, ms in zip(STAGES, brackets, strict=True):
        own[stage].append(ms)
    own["FD re-training"].append(retrain_ms)
    own["other"].append(total - retrain_ms - sum(brackets))
    own["total"].append(total)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rds", default="vittrack,nanotrack-v2,nanotrack-v3,fear-xs,lighttrack-m,lightfc")
    parser.add_argument("--share", type=float, default=None, help="a fixed RD share instead of the budget schedule")
    parser.add_argument("--param", action="append", default=[])
    parser.add_argument("--apart", action="store_true",
                        help="each sequence by the RD alone, then by the hybrid, instead of frame by frame in turn")
    parser.add_argument("--sequences", default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    builder = TrackerBuilder(Path(os.environ["HCLT_MODEL_DIR"]) if "HCLT_MODEL_DIR" in os.environ else None)
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    if args.sequences:
        wanted = set(args.sequences.split(","))
        sequences = [s for s in sequences if s.name in wanted]
    overrides = parse_assignments(args.param)
    if args.share is not None:
        overrides["rd_share"] = str(args.share)
    rds = args.rds.split(",")
    rows = [measure(rd, overrides, builder, sequences, args.apart)
            for rd in track(rds, description=f"{len(rds)} RDs, alone and as hclt:<rd>, {len(sequences)} sequences")]
    schedule = f"RD share {args.share:.2f}" if args.share is not None else "the pc defaults"
    console = Console(width=180)
    order = "one after the other" if args.apart else "side by side"
    table = Table(title=f"RD alone vs hclt:<rd> with {schedule}, {order}, {rows[0]['frames']} frames of "
                        f"{len(sequences)} sequences, 1 thread ({os.cpu_count()} cores, OpenCV {cv2.__version__})")
    for col in ("RD", "RD FPS", "hybrid FPS", "speed-up", "ceiling", "AUC RD", "AUC hybrid", "ΔAUC", "RD share",
                "RD calls", "FD calls", "RD ms", "FD ms", "own ms / FD frame"):
        table.add_column(col, justify="left" if col == "RD" else "right")
    for r in rows:
        table.add_row(r["rd"], f"{r['fps_alone']:.0f}", f"{r['fps_hybrid']:.0f}", f"{r['speedup']:.2f}×",
                      f"{r['ceiling']:.2f}×", f"{r['auc_alone']:.3f}", f"{r['auc_hybrid']:.3f}",
                      f"{r['delta_auc']:+.3f}", f"{r['rd_share']:.0%}", f"{r['rd_calls']:.3f}",
                      f"{r['fd_calls']:.3f}", f"{r['rd_alone_ms']:.2f}",
                      f"{r['fd_alone_ms']:.2f}", f"{r['own_ms_per_fd_frame']['total']:.3f}")
    console.print(table)
    split = Table(title="The loop's own work per FD frame (ms): the step less its detector calls, by stage")
    split.add_column("RD")
    keys = (*STAGES, "FD re-training", "other", "total")
    for key in keys:
        split.add_column(key, justify="right")
    for r in rows:
        split.add_row(r["rd"], *(f"{r['own_ms_per_fd_frame'][k]:.3f}" for k in keys))
    console.print(split)
    where = Table(title="Where the hybrid's time goes (ms per frame), and an RD call's time alone and in the hybrid")
    parts = ("RD calls", "FD detections", "FD re-training", "loop", "total")
    for col in ("RD", *parts, "RD call alone", "RD call in hybrid"):
        where.add_column(col, justify="left" if col == "RD" else "right")
    for r in rows:
        where.add_row(r["rd"], *(f"{r['hybrid_ms_per_frame'][k]:.3f}" for k in parts),
                      f"{r['rd_alone_ms']:.2f}", f"{r['rd_call_ms_in_hybrid']:.2f}")
    console.print(where)
    if args.json:
        write_json(args.json, {"share": args.share, "overrides": overrides, "rows": rows})


if __name__ == "__main__":
    main()
