"""Measure each detector's score scale: the ``ScoreScale`` constants its module registers.

A detector's confidence is a logistic function of its evidence (the logit of a Siamese
peak, the log of KCF's peak-to-sidelobe ratio), ``hclt_cli.detectors.confidence``. This
script measures the two constants of that function for each detector by logistic
regression on every frame of the sequences below the data root:

- **An RD** runs alone, the way ``hclt eval`` runs it (search at its last box). A frame
  is "right" when the box overlaps the ground truth with IoU > 0.5; a frame whose target
  is absent is "wrong" whatever the box.
- **The FD** runs as the hybrid uses it: re-trained on an RD box every ``--every``
  frames, tracking alone in between. On each FD frame the RD also searches (its answer
  is not used) and the FD's box is "right" when it overlaps the RD's with IoU >= 0.6:
  the FD's confidence is the probability that it agrees with the RD, which is what the
  economy schedule asks of it.

Printed per detector: frames, share right, ROC AUC of the evidence (how well it ranks
right above wrong, whatever the scale), the fitted ``center`` and ``width``, and their
range over leave-one-sequence-out fits (how much they depend on any one sequence). 1
onnxruntime thread, 1 OpenCV thread.

    python benchmarks/score_calibration.py [--rds vittrack,nanotrack-v2,...] [--fd kcf]
        [--fd-rd vittrack] [--every 5] [--json out.json]

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from hclt_cli.eval.datasets import Sequence, discover, read_frame
from hclt_cli.io.json_out import write_json
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

RD_RIGHT_IOU = 0.5
FD_AGREE_IOU = 0.6


def rd_samples(builder: TrackerBuilder, name: str, seq: Sequence, runtime: RuntimeConfig) -> list[tuple[float, bool]]:
    """(evidence, right) for every frame after the first, the RD running alone."""
    rd = builder.detector(name, runtime)
    frames = [read_frame(p) for p in seq.frames]
    rd.init(frames[0], seq.init_box)
    box, out = seq.init_box, []
    for frame, truth in zip(frames[1:], seq.gt[1:], strict=True):
        det = rd.detect(frame, box.center, box.size)
        box = det.box
        out.append((det.extras["evidence"], truth is not None and box.iou(truth) > RD_RIGHT_IOU))
    return out


def fd_samples(builder: TrackerBuilder, fd_name: str, rd_name: str, seq: Sequence, every: int,
               runtime: RuntimeConfig) -> list[tuple[float, bool]]:
    """(evidence, agrees with the RD) for every FD frame of a fixed schedule."""
    rd = builder.detector(rd_name, runtime, kind="rd")
    fd = builder.detector(fd_name, runtime, kind="fd")
    frames = [read_frame(p) for p in seq.frames]
    rd.init(frames[0], seq.init_box)
    fd.init(frames[0], seq.init_box)
    box, out = seq.init_box, []
    for k, frame in enumerate(frames[1:], start=1):
        if k % every == 0:
            box = rd.detect(frame, box.center, box.size).box
            fd.update(frame, box, rate=1.0)  # type: ignore[call-arg]
            continue
        det = fd.detect(frame, box.center, box.size)
        shadow = rd.detect(frame, box.center, box.size)
        out.append((det.extras["evidence"], det.box.iou(shadow.box) >= FD_AGREE_IOU))
        box = det.box
    return out


def fit_logistic(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``(center, width)`` of ``P(y | x) = 1 / (1 + exp(−(x − center)/width))`` by Newton's
    method on the log-likelihood (a tiny ridge keeps separable data finite)."""
    design = np.stack([np.ones_like(x), x], axis=1)
    w = np.zeros(2)
    for _ in range(100):
        p = 1.0 / (1.0 + np.exp(-design @ w))
        hessian = (design * (p * (1 - p))[:, None]).T @ design + 1e-6 * np.eye(2)
        step = np.linalg.solve(hessian, design.T @ (p - y) + 1e-6 * w)
        w -= step
        if np.abs(step).max() < 1e-9:
            break
    return float(-w[0] / w[1]), float(1.0 / w[1])


def roc_auc(x: np.ndarray, y: np.ndarray) -> float:
    """Probability that a right frame has more evidence than a wrong one (ties half)."""
    order = x.argsort()
    ranks = np.empty(len(x))
    ranks[order] = np.arange(1, len(x) + 1)
    for value in np.unique(x):  # average ranks of ties
        tied = x == value
        ranks[tied] = ranks[tied].mean()
    pos = y.sum()
    return float((ranks[y].sum() - pos * (pos + 1) / 2) / (pos * (len(y) - pos)))


def summarise(label: str, per_sequence: dict[str, list[tuple[float, bool]]]) -> dict:
    x = np.array([e for rows in per_sequence.values() for e, _ in rows])
    y = np.array([r for rows in per_sequence.values() for _, r in rows])
    center, width = fit_logistic(x, y.astype(float))
    held_out = []
    for name in per_sequence:
        rest = [(e, r) for other, rows in per_sequence.items() if other != name for e, r in rows]
        xs, ys = np.array([e for e, _ in rest]), np.array([float(r) for _, r in rest])
        held_out.append(fit_logistic(xs, ys))
    return {"detector": label, "frames": int(len(x)), "right": float(y.mean()), "roc_auc": roc_auc(x, y),
            "center": center, "width": width,
            "center_range": [min(c for c, _ in held_out), max(c for c, _ in held_out)],
            "width_range": [min(w for _, w in held_out), max(w for _, w in held_out)]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rds", default="vittrack,nanotrack-v2,nanotrack-v3,fear-xs,lighttrack-m")
    parser.add_argument("--fd", default="kcf")
    parser.add_argument("--fd-rd", default="vittrack", help="the RD that re-trains the FD and judges it")
    parser.add_argument("--every", type=int, default=5, help="RD every this many frames while measuring the FD")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    builder = TrackerBuilder(Path(os.environ["HCLT_MODEL_DIR"]) if "HCLT_MODEL_DIR" in os.environ else None)
    sequences = discover(Path(os.environ["HCLT_DATA_ROOT"]))
    runtime = RuntimeConfig(intra_op_threads=1, opencv_threads=1)
    runtime.apply_opencv()
    rows = []
    jobs = [(rd, None) for rd in args.rds.split(",") if rd] + ([(args.fd, args.fd_rd)] if args.fd else [])
    with Progress() as bar:
        task = bar.add_task("detectors", total=len(jobs) * len(sequences))
        for name, judge in jobs:
            samples = {}
            for seq in sequences:
                samples[seq.name] = (rd_samples(builder, name, seq, runtime) if judge is None
                                     else fd_samples(builder, name, judge, seq, args.every, runtime))
                bar.advance(task)
            rows.append(summarise(name if judge is None else f"{name} (vs {judge}, RD every {args.every})", samples))
    table = Table(title=f"Score scales, {len(sequences)} sequences (confidence = 1/(1+exp(-(evidence-center)/width)))")
    for col in ("detector", "frames", "right", "ROC AUC", "center", "width", "center (LOSO)", "width (LOSO)"):
        table.add_column(col, justify="left" if col == "detector" else "right")
    for r in rows:
        table.add_row(r["detector"], str(r["frames"]), f"{r['right']:.0%}", f"{r['roc_auc']:.3f}",
                      f"{r['center']:.3f}", f"{r['width']:.3f}",
                      f"{r['center_range'][0]:.2f}…{r['center_range'][1]:.2f}",
                      f"{r['width_range'][0]:.2f}…{r['width_range'][1]:.2f}")
    Console(width=160).print(table)
    if args.json:
        write_json(args.json, {"rows": rows})


if __name__ == "__main__":
    main()
