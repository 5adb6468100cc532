"""How much one run says: each RD and its hybrid from slightly different first boxes.

A one-pass score of a single sequence is one draw from a chaotic process: a tracker that
loses the target at a distractor, a border or an occlusion, or does not, can move the
sequence's AUC by 0.3 or more on a change nobody would call a change. This script runs
each RD alone and ``hclt:<rd>`` (the ``pc`` profile with that RD) from the ground-truth
first box and from four perturbations of it — shifted by half a pixel (right and down,
left and down) and scaled by 1.01 and 0.99 — on every sequence below the data root, as
OTB's spatial robustness evaluation (SRE) does with larger perturbations (``--boxes 9``
adds four more: the other two diagonal shifts, ×1.02 and ×0.98), and prints per
sequence the mean AUC of each over the runs, the difference of the means, and each
one's range. A per-sequence difference smaller than the RD's own range is a draw, not a
property of the hybrid. Then every draw in which the hybrid scored :data:`LOST_BY` or more
below its RD from the same first box: a target the hybrid lost while its RD kept it,
which is a bug to trace whatever the means say.

    python benchmarks/init_jitter.py [--rds vittrack,nanotrack-v2] [--jobs 2] [--json out.json]
        [--sequences MotorRolling,yamaha] [--device rk3588 --param runtime.backend=rknn-sim]
        [--frame-step 2] [--boxes 9]

``--frame-step K`` keeps every K-th frame of each sequence from the first, as a camera at
1/K of the rate would deliver them (UAV123's 10 FPS set is its 30 FPS set so thinned):
the target moves K times as far between frames, and the sequences are no longer the ones
the loop's values were chosen on.

``--device`` and ``--param`` apply to both trackers as in ``hclt eval`` (the profile's
runtime, with ``rknn`` run on onnxruntime off the board), so the RK3588's simulated
builds can be jittered like the PC's models.

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT`` (the converted LightFC
from the user cache, ``HCLT_CACHE_DIR``). 1 onnxruntime thread per job; the recovery
search runs inline, as in ``hclt eval``.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import MofNCompleteColumn, Progress, TimeElapsedColumn
from rich.table import Table

from hclt_cli.device.here import runtime_for_here
from hclt_cli.eval.datasets import Sequence, discover, read_frame
from hclt_cli.eval.metrics import sequence_metrics
from hclt_cli.geometry import Box
from hclt_cli.io.json_out import write_json
from hclt_cli.params import load_profile
from hclt_cli.trackers import TrackerBuilder

JITTERS = ((0.0, 0.0, 1.0), (0.5, 0.5, 1.0), (-0.5, 0.5, 1.0), (0.0, 0.0, 1.01), (0.0, 0.0, 0.99),
           (0.5, -0.5, 1.0), (-0.5, -0.5, 1.0), (0.0, 0.0, 1.02), (0.0, 0.0, 0.98))
"""(dx, dy, scale) of the first box: the ground truth, then perturbations; ``--boxes N``
runs the first ``N``. The first five are the default set; the four after them (the other
two diagonal half-pixel shifts, ×1.02 and ×0.98) halve the scatter of a mean when a
difference near a bar has to be told from a draw."""

DEFAULT_BOXES = 5

LOST_BY = 0.10
"""A draw in which the hybrid scores this much below its RD from the same first box is
listed as a lost target (one early loss of the target costs a sequence about that much)."""


def describe(jitter: tuple[float, float, float]) -> str:
    dx, dy, scale = jitter
    if (dx, dy, scale) == (0.0, 0.0, 1.0):
        return "ground truth"
    return f"×{scale:g}" if scale != 1.0 else f"{dx:+g}, {dy:+g} px"


def jittered(box: Box, dx: float, dy: float, scale: float) -> Box:
    return Box.from_center(box.cx + dx, box.cy + dy, box.w * scale, box.h * scale)


def every(seq: Sequence, step: int) -> Sequence:
    """``seq`` as a camera at 1/``step`` of its rate sees it: every ``step``-th frame,
    from the first, with its ground truth."""
    if step < 1:
        raise ValueError(f"frame step must be at least 1, got {step}")
    return replace(seq, frames=seq.frames[::step], gt=seq.gt[::step])


Job = tuple[str, Sequence, str, tuple[tuple[str, str], ...], tuple[tuple[float, float, float], ...]]


def run(job: Job) -> tuple[str, str, list[float]]:
    """AUCs of one tracker on one sequence, one per first box."""
    name, seq, device, overrides, jitters = job
    settings = {"recovery.worker": "inline", **dict(overrides)}
    runtime, _ = runtime_for_here(load_profile(device).params(settings))
    runtime = replace(runtime, intra_op_threads=1, opencv_threads=1)
    runtime.apply_opencv()
    builder = TrackerBuilder(Path(os.environ["HCLT_MODEL_DIR"]), device, tuple(settings.items()))
    frames = [read_frame(p) for p in seq.frames]
    aucs = []
    for dx, dy, scale in jitters:
        tracker = builder.build(name, runtime)
        tracker.init(frames[0], jittered(seq.init_box, dx, dy, scale))
        boxes = [seq.init_box] + [tracker.track(f).box for f in frames[1:]]
        close = getattr(tracker, "close", None)
        if close is not None:
            close()
        aucs.append(sequence_metrics(seq.name, boxes, seq.gt).auc)
    return name, seq.name, aucs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rds", default="vittrack,nanotrack-v2,fear-xs")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--sequences", default=None, help="only these sequences (comma-separated)")
    parser.add_argument("--device", default="pc")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--frame-step", type=int, default=1, help="keep every K-th frame of each sequence")
    parser.add_argument("--boxes", type=int, default=DEFAULT_BOXES,
                        help=f"first boxes per sequence, 1 to {len(JITTERS)} (the ground truth first)")
    args = parser.parse_args()
    if args.frame_step < 1:
        parser.error(f"--frame-step must be at least 1, got {args.frame_step}")
    if not 1 <= args.boxes <= len(JITTERS):
        parser.error(f"--boxes must be 1 to {len(JITTERS)}, got {args.boxes}")
    jitters = JITTERS[:args.boxes]
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    if args.sequences:
        sequences = [s for s in sequences if s.name in args.sequences.split(",")]
    sequences = [every(s, args.frame_step) for s in sequences]
    thinned = f", one frame in {args.frame_step}" if args.frame_step > 1 else ""
    overrides = tuple(tuple(p.split("=", 1)) for p in args.param)
    names = [n for rd in args.rds.split(",") for n in (rd, f"hclt:{rd}")]
    jobs: list[Job] = [(name, seq, args.device, overrides, jitters) for name in names for seq in sequences]
    results = {}
    with ProcessPoolExecutor(args.jobs) as pool, Progress(*Progress.get_default_columns(), MofNCompleteColumn(),
                                                          TimeElapsedColumn()) as progress:
        task = progress.add_task(f"{len(jitters)} first boxes, tracker × sequence", total=len(jobs))
        for future in as_completed([pool.submit(run, job) for job in jobs]):
            name, seq_name, aucs = future.result()
            results[(name, seq_name)] = aucs
            progress.advance(task)
    console = Console(width=170)
    summary = {}
    for rd in args.rds.split(","):
        table = Table(title=f"{rd} alone vs hclt:{rd}, AUC over {len(jitters)} first boxes"
                            f" ({', '.join(describe(j) for j in jitters)}){thinned}")
        for col in ("sequence", "RD mean", "RD range", "hybrid mean", "hybrid range", "Δ of means", "Δ at GT box"):
            table.add_column(col, justify="left" if col == "sequence" else "right")
        deltas, gt_deltas = [], []
        for seq in sequences:
            a, h = np.array(results[(rd, seq.name)]), np.array(results[(f"hclt:{rd}", seq.name)])
            deltas.append(h.mean() - a.mean())
            gt_deltas.append(h[0] - a[0])
            table.add_row(seq.name, f"{a.mean():.3f}", f"{a.min():.3f}–{a.max():.3f}", f"{h.mean():.3f}",
                          f"{h.min():.3f}–{h.max():.3f}", f"{deltas[-1]:+.3f}", f"{gt_deltas[-1]:+.3f}")
        table.add_row("mean", "", "", "", "", f"{np.mean(deltas):+.3f}", f"{np.mean(gt_deltas):+.3f}")
        table.add_row("worst", "", "", "", "", f"{min(deltas):+.3f}", f"{min(gt_deltas):+.3f}")
        console.print(table)
        summary[rd] = {seq.name: {"rd": results[(rd, seq.name)], "hybrid": results[(f"hclt:{rd}", seq.name)]}
                       for seq in sequences}
    lost = lost_draws(summary, jitters)
    table = Table(title=f"Draws where hclt:<rd> scored {LOST_BY:g} or more below its RD from the same first box")
    for col in ("RD", "sequence", "first box", "RD", "hybrid"):
        table.add_column(col, justify="left" if col in ("RD", "sequence", "first box") else "right")
    for row in lost:
        table.add_row(row["rd"], row["sequence"], row["first_box"], f"{row['rd_auc']:.3f}", f"{row['hybrid_auc']:.3f}")
    console.print(table if lost else f"No draw where a hybrid scored {LOST_BY:g} or more below its RD.")
    if args.json:
        write_json(args.json, {"jitters": jitters, "frame_step": args.frame_step, "auc": summary, "lost_draws": lost})


def lost_draws(summary: dict[str, dict[str, dict[str, list[float]]]],
               jitters: tuple[tuple[float, float, float], ...]) -> list[dict[str, object]]:
    """The draws, per RD and sequence, where the hybrid scored :data:`LOST_BY` or more
    below its RD from the same first box (``jitters``, in the order the AUCs are in)."""
    return [{"rd": rd, "sequence": seq, "first_box": describe(jitter), "rd_auc": a, "hybrid_auc": h}
            for rd, per_seq in summary.items() for seq, aucs in per_seq.items()
            for jitter, a, h in zip(jitters, aucs["rd"], aucs["hybrid"], strict=True) if h <= a - LOST_BY]


if __name__ == "__main__":
    main()
