"""hclt's detectors next to OpenCV's, per call and in accuracy, on the same frames in one run.

Two pairs, each run over every sequence below the data root:

* ``kcf``: hclt's KCF as a tracker (``DetectorTracker(KCF()).track``: detect around the
  last box, then re-train there) against ``cv2.TrackerKCF`` from opencv-contrib with
  gray features only (``desc_npca = desc_pca = GRAY``, ``compress_feature = False``,
  ``compressed_size = 1``; every other parameter at OpenCV's default unless
  ``--kcf-detect-thresh`` is given), timed on ``update``. Both run on OpenCV with
  ``cv2.setNumThreads(1)``.
* ``nanotrack-v2``: hclt's NanoTrack v2 (``DetectorTracker`` over onnxruntime, 1 intra-op
  and 1 inter-op thread, sequential execution) against ``cv2.TrackerNano`` with the same
  upstream ``nanotrack_v2`` backbone and head files (OpenCV dnn with TrackerNano's
  default backend and target, DNN_BACKEND_DEFAULT / DNN_TARGET_CPU — OpenCV 5 runs them
  in its new graph engine, on the CPU — and ``cv2.setNumThreads(1)``), built exactly as
  ``hclt eval``'s ``cv2-nano`` builds it.

Every frame of a sequence is decoded once before the sequence is run, so that no timed
call includes decoding. Within a pair the two sides see each frame back to back, in an
order that alternates from frame to frame (hclt first on odd frames, OpenCV first on
even ones), so that machine load and warm caches hit both alike. A call's time is the
wall time (``perf_counter``) of exactly the call named above; its process CPU time is
taken too, and the ratio of the two tells whether a side ran on more than one core.
``OMP_NUM_THREADS`` and ``OPENBLAS_NUM_THREADS`` are set to 1 (unless already set)
before numpy and OpenCV load, so that no BLAS pool runs either.

The same runs are scored: one-pass success AUC (sequence-mean and frame-pooled) and
precision at 20 px with :mod:`hclt_cli.eval.metrics`, the first frame counting as the
given box, as in ``hclt eval``. ``cv2.TrackerKCF.update`` returns ``(False, (0,0,0,0))``
when its response peak is below ``detect_thresh`` (or its patch has left the image),
and then neither moves nor learns; the box scored for such a frame is the last box it
returned (where the tracker still is), and the JSON also holds the AUC with those
frames scored as "no box". Such a call skips training and so costs less than a normal
one; a second table splits the timings by what OpenCV's ``update`` returned.

    bash benchmarks/run_detectors_vs_opencv.sh [options]    # makes .venv-bench, runs this
    .venv-bench/bin/python benchmarks/detectors_vs_opencv.py [--model-dir DIR] [--data-root DIR]

It needs opencv-contrib-python-headless (``cv2.TrackerKCF``), which must not be installed
beside the project's opencv-python-headless: the shell script keeps it in its own venv.
Model and data directories default to ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import os

# Before numpy and OpenCV load (see above). Spelled out rather than looped: ruff's E402
# accepts an os.environ call between imports, not a loop around one.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import onnxruntime as ort
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from hclt_cli.errors import HcltError
from hclt_cli.eval.datasets import Sequence, discover, read_frame
from hclt_cli.eval.metrics import overall_metrics, sequence_metrics
from hclt_cli.geometry import Box
from hclt_cli.io.json_out import write_json
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import DetectorTracker, TrackerBuilder

RUNTIME = RuntimeConfig(intra_op_threads=1, inter_op_threads=1, opencv_threads=1)
"""One thread everywhere: onnxruntime intra- and inter-op, and OpenCV's parallel_for
(which OpenCV's dnn and every cv2 call of both KCFs use)."""

DEFAULT_OUTPUT = Path(__file__).resolve().parent / "results" / "detectors_vs_opencv.json"

METHOD = {
    "interleaving": "sequence by sequence, the pairs in turn; within a pair both sides on each"
    " frame back to back, hclt first on odd frames, OpenCV first on even frames",
    "timed": "wall time (perf_counter) of the one call named in each side's setup;"
    " process CPU time (process_time) alongside",
    "decoding": "all frames of a sequence decoded with hclt_cli.eval.datasets.read_frame"
    " before the sequence runs",
    "scoring": "hclt_cli.eval.metrics, frame 0 = the given box; a cv2 update() that returns"
    " False is scored with the tracker's last returned box",
}


# --- the four sides -----------------------------------------------------------------------


class Side:
    """One tracker of a pair. ``call`` is exactly what is timed; ``prediction`` turns its
    return value into the box that is scored, outside the timed region."""

    ok: bool = True

    def init(self, frame: np.ndarray, box: Box) -> None:
        raise NotImplementedError

    def call(self, frame: np.ndarray) -> Any:
        raise NotImplementedError

    def prediction(self, out: Any) -> Box:
        raise NotImplementedError


class HcltSide(Side):
    """``DetectorTracker.track``: the detector's ``detect`` around the last box plus its
    ``update`` (KCF re-trains; NanoTrack keeps its first-frame template)."""

    def __init__(self, tracker: DetectorTracker) -> None:
        self._tracker = tracker

    def init(self, frame: np.ndarray, box: Box) -> None:
        self._tracker.init(frame, box)

    def call(self, frame: np.ndarray) -> Any:
        return self._tracker.track(frame)

    def prediction(self, out: Any) -> Box:
        return out.box


class OpenCVSide(Side):
    """A ``cv2.Tracker``: ``init`` with the rounded box (OpenCV takes integer Rects),
    ``update`` timed. A False from ``update`` keeps the last box it returned."""

    def __init__(self, tracker: Any) -> None:
        self._tracker = tracker
        self._last: Box | None = None

    def init(self, frame: np.ndarray, box: Box) -> None:
        self._tracker.init(frame, tuple(round(v) for v in box.as_tuple()))
        self._last = box

    def call(self, frame: np.ndarray) -> Any:
        return self._tracker.update(frame)

    def prediction(self, out: Any) -> Box:
        ok, rect = out
        self.ok = bool(ok)
        if ok:
            self._last = Box(*(float(v) for v in rect))
        assert self._last is not None
        return self._last


def contrib_kcf_gray(detect_thresh: float | None = None) -> Any:
    """``cv2.TrackerKCF`` on gray pixels only, the setting that works in OpenCV 5.1 (the
    default adds colour names and PCA compression). ``detect_thresh``: the response peak
    below which ``update`` returns False and skips training (None: OpenCV's 0.5)."""
    params = cv2.TrackerKCF_Params()
    params.desc_npca = cv2.TrackerKCF_GRAY
    params.desc_pca = cv2.TrackerKCF_GRAY
    params.compress_feature = False
    params.compressed_size = 1
    if detect_thresh is not None:
        params.detect_thresh = detect_thresh
    return cv2.TrackerKCF_create(params)


def cv2_nano(files: dict[str, Path]) -> Any:
    """``cv2.TrackerNano`` on the nanotrack_v2 files, as ``hclt eval``'s ``cv2-nano``."""
    params = cv2.TrackerNano_Params()
    params.backbone = str(files["backbone"])
    params.neckhead = str(files["head"])
    return cv2.TrackerNano.create(params)


@dataclass(frozen=True)
class Pair:
    """hclt's side and OpenCV's, as fresh trackers for each sequence."""

    name: str
    hclt_label: str
    opencv_label: str
    hclt: Callable[[], Side]
    opencv: Callable[[], Side]
    setup: dict[str, str]


def make_pairs(builder: TrackerBuilder, kcf_detect_thresh: float | None = None) -> list[Pair]:
    nano_files = builder.store().files("nanotrack_v2")
    thresh = (
        cv2.TrackerKCF_Params().detect_thresh if kcf_detect_thresh is None else kcf_detect_thresh
    )
    default = " (OpenCV's default)" if kcf_detect_thresh is None else ""
    return [
        Pair(
            "kcf",
            "hclt kcf",
            "cv2.TrackerKCF (gray)",
            lambda: HcltSide(builder.build("kcf", RUNTIME)),
            lambda: OpenCVSide(contrib_kcf_gray(kcf_detect_thresh)),
            {
                "hclt": "DetectorTracker(KCF()).track = KCF.detect + KCF.update, default KCFParams,"
                " cv2.setNumThreads(1)",
                "opencv": "cv2.TrackerKCF.update, desc_npca=desc_pca=GRAY, compress_feature=False,"
                f" compressed_size=1, detect_thresh={thresh:g}{default}, other params default,"
                " cv2.setNumThreads(1)",
            },
        ),
        Pair(
            "nanotrack-v2",
            "hclt nanotrack-v2",
            "cv2.TrackerNano",
            lambda: HcltSide(builder.build("nanotrack-v2", RUNTIME)),
            lambda: OpenCVSide(cv2_nano(nano_files)),
            {
                "hclt": "DetectorTracker(NanoTrack v2).track on onnxruntime CPUExecutionProvider,"
                " intra_op_num_threads=1, inter_op_num_threads=1, ORT_SEQUENTIAL, ORT_ENABLE_ALL;"
                " crops with cv2.setNumThreads(1)",
                "opencv": "cv2.TrackerNano.update, OpenCV dnn with TrackerNano's defaults"
                " (DNN_BACKEND_DEFAULT, DNN_TARGET_CPU; OpenCV 5 loads the nets into its new graph"
                " engine, which ignores the target and runs on the CPU), cv2.setNumThreads(1)",
                "model_files": ", ".join(f"{k}={v}" for k, v in sorted(nano_files.items())),
            },
        ),
    ]


# --- running ------------------------------------------------------------------------------


@dataclass
class SideRun:
    """One side on one sequence: per-call wall and CPU seconds (frames 1..n-1), the
    scored boxes (frame 0 is the given box) and whether each update said ok."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    boxes: list[Box] = field(default_factory=list)
    ok: list[bool] = field(default_factory=list)


def run_pair(
    pair: Pair, seq: Sequence, frames: list[np.ndarray], advance: Callable[[], None]
) -> tuple[SideRun, SideRun]:
    """Both sides of ``pair`` over ``frames``, interleaved frame by frame."""
    sides = (pair.hclt(), pair.opencv())
    runs = (SideRun(), SideRun())
    for side, run in zip(sides, runs, strict=True):
        side.init(frames[0], seq.init_box)
        run.boxes.append(seq.init_box)
        run.ok.append(True)
    clock, cpu_clock = time.perf_counter, time.process_time
    for k in range(1, len(frames)):
        frame = frames[k]
        for i in (0, 1) if k % 2 else (1, 0):
            side = sides[i]
            c0 = cpu_clock()
            t0 = clock()
            out = side.call(frame)
            t1 = clock()
            c1 = cpu_clock()
            run = runs[i]
            run.wall.append(t1 - t0)
            run.cpu.append(c1 - c0)
            run.boxes.append(side.prediction(out))
            run.ok.append(side.ok)
        advance()
    return runs


def warm_up(pairs: list[Pair], seq: Sequence, n: int) -> None:
    """A few untimed calls of every side first, so that the first timed sequence does not
    pay for loading libraries' code and first allocations."""
    frames = [read_frame(p) for p in seq.frames[: n + 1]]
    for pair in pairs:
        run_pair(pair, seq, frames, lambda: None)


# --- statistics ---------------------------------------------------------------------------


def timing(wall: list[float], cpu: list[float]) -> dict[str, float]:
    w = np.asarray(wall) * 1e3
    return {
        "calls": int(w.size),
        "median_ms": float(np.median(w)),
        "p95_ms": float(np.percentile(w, 95)),
        "mean_ms": float(w.mean()),
        "min_ms": float(w.min()),
        "max_ms": float(w.max()),
        "cpu_per_wall": float(np.sum(cpu) / np.sum(wall)),
    }


def scores(
    runs: list[SideRun], seqs: list[Sequence], *, failures_as_no_box: bool = False
) -> dict[str, Any]:
    per_seq = []
    for run, seq in zip(runs, seqs, strict=True):
        preds = [b if (ok or not failures_as_no_box) else None for b, ok in zip(run.boxes, run.ok, strict=True)]
        per_seq.append(sequence_metrics(seq.name, preds, seq.gt))
    overall = overall_metrics(per_seq)
    return {
        "auc_sequence_mean": overall.sequence_mean.auc,
        "auc_frame_pooled": overall.frame_pooled.auc,
        "precision20_sequence_mean": overall.sequence_mean.precision,
        "precision20_frame_pooled": overall.frame_pooled.precision,
        "per_sequence_auc": {m.name: m.auc for m in per_seq},
        "per_sequence_precision20": {m.name: m.precision for m in per_seq},
    }


def machine() -> dict[str, Any]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "nproc": os.cpu_count(),
        "affinity_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu_model": cpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "opencv": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "onnxruntime": ort.__version__,
        "numpy": np.__version__,
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


def cpu_snapshot() -> tuple[float, float, float, float] | None:
    """(wall s, whole machine's busy CPU s, its steal s, this process's CPU s), from
    ``/proc/stat``; None where there is none. Two snapshots tell how much CPU *other*
    processes used while the benchmark ran, and how much the hypervisor took."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    ticks = [int(v) for v in fields]
    hz = os.sysconf("SC_CLK_TCK")
    idle = ticks[3] + ticks[4]  # idle + iowait
    steal = ticks[7] if len(ticks) > 7 else 0
    busy = sum(ticks[:8]) - idle - steal
    own = sum(os.times()[:2])
    return time.perf_counter(), busy / hz, steal / hz, own


def other_load(before: tuple | None, after: tuple | None) -> dict[str, float] | None:
    """CPU used by other processes and stolen by the hypervisor during the run, in cores
    (1.0 = one core busy all the time)."""
    if before is None or after is None:
        return None
    wall = after[0] - before[0]
    return {
        "other_processes_cores": max(0.0, (after[1] - before[1]) - (after[3] - before[3])) / wall,
        "steal_cores": (after[2] - before[2]) / wall,
        "this_process_cores": (after[3] - before[3]) / wall,
    }


# --- output -------------------------------------------------------------------------------


def ms(v: float) -> str:
    return f"{v:.3f}" if v < 10 else f"{v:.2f}"


def print_tables(console: Console, report: dict[str, Any]) -> None:
    m = report["machine"]
    console.print(
        f"[bold]hclt detectors vs OpenCV[/] — {m['date']} — "
        f"{m['nproc']} CPUs ({m['cpu_model']}) — "
        f"OpenCV {m['opencv']} (threads {m['opencv_threads']}), onnxruntime {m['onnxruntime']}, "
        f"numpy {m['numpy']}, Python {m['python']}"
    )
    console.print(
        f"{report['n_sequences']} sequences, {report['n_frames']} frames "
        f"({report['n_frames'] - report['n_sequences']} timed calls per tracker); "
        f"1-min load average {report['loadavg_before'][0]:.2f} before, "
        f"{report['loadavg_after'][0]:.2f} after; run took {report['elapsed_s']:.0f} s"
    )
    if (load := report["cpu_during_run"]) is not None:
        console.print(
            f"CPU during the run, in cores: this process {load['this_process_cores']:.2f}, "
            f"other processes {load['other_processes_cores']:.2f}, "
            f"hypervisor steal {load['steal_cores']:.2f} (of {report['machine']['nproc']})"
        )

    speed = Table(title="Per-call time (ms), interleaved frame by frame on the same frames")
    for col in ("pair", "tracker", "calls", "median", "p95", "mean", "cpu/wall"):
        speed.add_column(col, justify="left" if col in ("pair", "tracker") else "right")
    speed.add_column("OpenCV/hclt median", justify="right")
    speed.add_column("OpenCV/hclt p95", justify="right")
    speed.add_column("paired ratio (median)", justify="right")
    for name, pair in report["pairs"].items():
        h, o = pair["hclt"], pair["opencv"]
        ht, ot = h["timing"], o["timing"]
        speed.add_row(
            name,
            h["label"],
            str(ht["calls"]),
            ms(ht["median_ms"]),
            ms(ht["p95_ms"]),
            ms(ht["mean_ms"]),
            f"{ht['cpu_per_wall']:.2f}",
            f"[bold]{pair['ratio_median']:.2f}×[/]",
            f"{pair['ratio_p95']:.2f}×",
            f"{pair['paired_ratio_median']:.2f}×",
        )
        speed.add_row(
            "",
            o["label"],
            str(ot["calls"]),
            ms(ot["median_ms"]),
            ms(ot["p95_ms"]),
            ms(ot["mean_ms"]),
            f"{ot['cpu_per_wall']:.2f}",
            "",
            "",
            "",
            end_section=True,
        )
    console.print(speed)
    console.print(
        "OpenCV/hclt > 1 means hclt's call is faster. Paired ratio: OpenCV's time over "
        "hclt's on the same frame, median over frames. cpu/wall ≈ 1: one core busy."
    )

    split = Table(title="The same calls split by what OpenCV's update() returned (median ms)")
    for col in ("pair", "OpenCV update()", "frames", "hclt", "OpenCV", "OpenCV/hclt"):
        split.add_column(col, justify="left" if col in ("pair", "OpenCV update()") else "right")
    for name, pair in report["pairs"].items():
        parts = pair["by_opencv_update"]
        for key, what in (("update_true", "True"), ("update_false", "False (no training)")):
            if key in parts:
                part = parts[key]
                split.add_row(
                    name if key == next(iter(parts)) else "",
                    what,
                    str(part["frames"]),
                    ms(part["hclt"]["median_ms"]),
                    ms(part["opencv"]["median_ms"]),
                    f"{part['ratio_median']:.2f}×",
                    end_section=key == list(parts)[-1],
                )
    console.print(split)

    acc = Table(title="One-pass success AUC and precision@20px on the same runs")
    for col in (
        "pair",
        "tracker",
        "AUC seq-mean",
        "AUC pooled",
        "prec@20 seq-mean",
        "prec@20 pooled",
        "update() False",
    ):
        acc.add_column(col, justify="left" if col in ("pair", "tracker") else "right")
    for name, pair in report["pairs"].items():
        for key in ("hclt", "opencv"):
            s = pair[key]
            sc = s["scores"]
            acc.add_row(
                name if key == "hclt" else "",
                s["label"],
                f"{sc['auc_sequence_mean']:.3f}",
                f"{sc['auc_frame_pooled']:.3f}",
                f"{sc['precision20_sequence_mean']:.3f}",
                f"{sc['precision20_frame_pooled']:.3f}",
                f"{s['failed_updates']}" if key == "opencv" else "-",
                end_section=key == "opencv",
            )
    console.print(acc)
    no_box = report["pairs"]["kcf"]["opencv"]["scores_failures_as_no_box"]
    console.print(
        "cv2.TrackerKCF frames whose update() returned False are scored with its last box; "
        f"scored as 'no box' its AUC is {no_box['auc_sequence_mean']:.3f} "
        f"(seq-mean) / {no_box['auc_frame_pooled']:.3f} (pooled)."
    )

    for name, pair in report["pairs"].items():
        t = Table(title=f"{name}: per sequence (median ms per call, AUC)")
        for col in (
            "sequence",
            "frames",
            "size",
            "hclt ms",
            "OpenCV ms",
            "OpenCV/hclt",
            "OpenCV False",
            "hclt AUC",
            "OpenCV AUC",
        ):
            t.add_column(col, justify="left" if col == "sequence" else "right")
        for seq in report["sequences"]:
            sn = seq["name"]
            h, o = pair["hclt"]["per_sequence"][sn], pair["opencv"]["per_sequence"][sn]
            t.add_row(
                sn,
                str(seq["frames"]),
                f"{seq['width']}×{seq['height']}",
                ms(h["median_ms"]),
                ms(o["median_ms"]),
                f"{o['median_ms'] / h['median_ms']:.2f}×",
                f"{100 * o['failed_updates'] / o['calls']:.0f} %",
                f"{pair['hclt']['scores']['per_sequence_auc'][sn]:.3f}",
                f"{pair['opencv']['scores']['per_sequence_auc'][sn]:.3f}",
            )
        console.print(t)


def side_report(side_label: str, runs: list[SideRun], seqs: list[Sequence]) -> dict[str, Any]:
    wall = [t for r in runs for t in r.wall]
    cpu = [t for r in runs for t in r.cpu]
    return {
        "label": side_label,
        "timing": timing(wall, cpu),
        "scores": scores(runs, seqs),
        "scores_failures_as_no_box": scores(runs, seqs, failures_as_no_box=True),
        "failed_updates": int(sum(not ok for r in runs for ok in r.ok[1:])),
        "per_sequence": {
            seq.name: {
                **timing(r.wall, r.cpu),
                "failed_updates": int(sum(not ok for ok in r.ok[1:])),
            }
            for r, seq in zip(runs, seqs, strict=True)
        },
        "frames": {
            seq.name: {
                "call_ms": [round(t * 1e3, 4) for t in r.wall],
                "cpu_ms": [round(t * 1e3, 4) for t in r.cpu],
                "boxes": [[round(v, 2) for v in b.as_tuple()] for b in r.boxes],
                "ok": r.ok,
            }
            for r, seq in zip(runs, seqs, strict=True)
        },
    }


def run_all(
    pairs: list[Pair], seqs: list[Sequence], console: Console
) -> tuple[dict[str, tuple[list[SideRun], list[SideRun]]], list[dict[str, Any]]]:
    """Every pair on every sequence: a sequence's frames are decoded once, then each
    pair runs over them in turn. Returns the runs by pair (hclt's, OpenCV's; one entry
    per sequence) and what each sequence was."""
    n_calls = len(pairs) * sum(len(s.frames) - 1 for s in seqs)
    runs: dict[str, tuple[list[SideRun], list[SideRun]]] = {p.name: ([], []) for p in pairs}
    info = []
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    # No auto-refresh: rich's refresh thread would take the GIL in the middle of timed
    # calls. The display is redrawn between frames instead, outside the timed region.
    with Progress(*columns, console=console, transient=True, auto_refresh=False) as progress:
        task = progress.add_task("frames", total=n_calls)

        def advance() -> None:
            progress.advance(task)
            if progress.tasks[0].completed % 25 == 0:
                progress.refresh()

        for seq in seqs:
            progress.update(task, description=f"decoding {seq.name}", refresh=True)
            frames = [read_frame(p) for p in seq.frames]  # once, before any timed call
            h, w = frames[0].shape[:2]
            scored = sum(g is not None for g in seq.gt)
            info.append({"name": seq.name, "layout": seq.layout, "frames": len(frames),
                         "width": w, "height": h, "scored": scored})  # fmt: skip
            for pair in pairs:
                progress.update(task, description=f"{pair.name:12s} {seq.name}", refresh=True)
                hclt_run, opencv_run = run_pair(pair, seq, frames, advance)
                runs[pair.name][0].append(hclt_run)
                runs[pair.name][1].append(opencv_run)
            del frames
    return runs, info


def pair_report(
    pair: Pair, hclt: list[SideRun], opencv: list[SideRun], seqs: list[Sequence]
) -> dict[str, Any]:
    h = side_report(pair.hclt_label, hclt, seqs)
    o = side_report(pair.opencv_label, opencv, seqs)
    hw, hc = (np.array([t for r in hclt for t in getattr(r, a)]) for a in ("wall", "cpu"))
    ow, oc = (np.array([t for r in opencv for t in getattr(r, a)]) for a in ("wall", "cpu"))
    ok = np.array([flag for r in opencv for flag in r.ok[1:]], dtype=bool)
    # cv2.TrackerKCF skips training when update() is False, so those calls cost less
    # than a normal one: the split compares both sides on the frames of each kind.
    split = {}
    for key, mask in (("update_true", ok), ("update_false", ~ok)):
        if mask.any():
            split[key] = {
                "frames": int(mask.sum()),
                "hclt": timing(hw[mask], hc[mask]),
                "opencv": timing(ow[mask], oc[mask]),
                "ratio_median": float(np.median(ow[mask]) / np.median(hw[mask])),
            }
    return {
        "setup": pair.setup,
        "hclt": h,
        "opencv": o,
        "ratio_median": o["timing"]["median_ms"] / h["timing"]["median_ms"],
        "ratio_p95": o["timing"]["p95_ms"] / h["timing"]["p95_ms"],
        "ratio_mean": o["timing"]["mean_ms"] / h["timing"]["mean_ms"],
        "paired_ratio_median": float(np.median(ow / hw)),
        "by_opencv_update": split,
    }


def print_verdict(console: Console, report: dict[str, Any]) -> None:
    """The issue's two claims, read off the numbers above."""
    for name, pair in report["pairs"].items():
        fast = pair["ratio_median"] >= 1.0 and pair["ratio_p95"] >= 1.0
        console.print(
            f"{name}: hclt {'is' if fast else 'is NOT'} at least as fast as OpenCV "
            f"(median {pair['ratio_median']:.2f}×, p95 {pair['ratio_p95']:.2f}×, "
            f"paired {pair['paired_ratio_median']:.2f}×)"
        )
    kcf = report["pairs"]["kcf"]
    h, o = kcf["hclt"]["scores"], kcf["opencv"]["scores"]
    console.print(
        f"kcf: AUC hclt {h['auc_sequence_mean']:.3f} "
        f"vs cv2.TrackerKCF {o['auc_sequence_mean']:.3f} "
        f"(seq-mean, +{h['auc_sequence_mean'] - o['auc_sequence_mean']:.3f}); "
        f"{h['auc_frame_pooled']:.3f} vs {o['auc_frame_pooled']:.3f} (pooled)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model-dir",
        type=Path,
        default=os.environ.get("HCLT_MODEL_DIR"),
        help="folder laid out like ../shared/models"
        " (default: HCLT_MODEL_DIR, then the model cache)",
    )
    parser.add_argument(
        "--data-root",
        type=Path,
        default=os.environ.get("HCLT_DATA_ROOT"),
        help="dataset root with OTB/VOT sequences (default: HCLT_DATA_ROOT)",
    )
    parser.add_argument(
        "--dataset", default="otb", help="benchmark whose conventions apply (otb, vot; default otb)"
    )
    parser.add_argument("--sequences", help="comma-separated sequence names (default: all)")
    parser.add_argument(
        "--kcf-detect-thresh",
        type=float,
        help="cv2.TrackerKCF's detect_thresh (default: OpenCV's 0.5); 0 makes it train every frame",
    )
    parser.add_argument(
        "--warmup",
        type=int,
        default=10,
        help="untimed frames per pair on the first sequence before the run",
    )
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT,
                        help=f"JSON report (default {DEFAULT_OUTPUT})")  # fmt: skip
    args = parser.parse_args()
    if args.data_root is None:
        parser.error("give --data-root (or set HCLT_DATA_ROOT)")
    if not hasattr(cv2, "TrackerKCF"):
        sys.exit(
            f"cv2 {cv2.__version__} from {cv2.__file__} has no TrackerKCF: run this through "
            "benchmarks/run_detectors_vs_opencv.sh (opencv-contrib-python-headless in .venv-bench)"
        )

    RUNTIME.apply_opencv()
    # OpenCV 5's dnn warns on every TrackerNano that its new graph engine ignores
    # setPreferableTarget (it runs on the CPU regardless); the setup text says so once.
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    console = Console(width=None if sys.stdout.isatty() else 150)
    seqs = discover(args.data_root, args.dataset)
    if args.sequences:
        wanted = [s.strip() for s in args.sequences.split(",") if s.strip()]
        unknown = sorted(set(wanted) - {s.name for s in seqs})
        if unknown:
            parser.error(f"unknown sequence(s) {', '.join(unknown)} below {args.data_root}")
        seqs = [s for s in seqs if s.name in wanted]
    pairs = make_pairs(TrackerBuilder(args.model_dir), args.kcf_detect_thresh)

    load_before = os.getloadavg()
    warm_up(pairs, seqs[0], args.warmup)
    started = time.perf_counter()
    cpu_before = cpu_snapshot()
    runs, seq_info = run_all(pairs, seqs, console)
    cpu_during = other_load(cpu_before, cpu_snapshot())
    report: dict[str, Any] = {
        "benchmark": "detectors_vs_opencv",
        "machine": machine(),
        "data_root": str(args.data_root),
        "model_dir": str(args.model_dir) if args.model_dir else None,
        "dataset": args.dataset,
        "n_sequences": len(seqs),
        "n_frames": sum(s["frames"] for s in seq_info),
        "warmup_frames": args.warmup,
        "elapsed_s": time.perf_counter() - started,
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
        "cpu_during_run": cpu_during,
        "method": METHOD,
        "sequences": seq_info,
        "pairs": {p.name: pair_report(p, *runs[p.name], seqs) for p in pairs},
    }
    print_tables(console, report)
    for name, pair in report["pairs"].items():
        console.print(
            f"[dim]{name}: hclt = {pair['setup']['hclt']}; OpenCV = {pair['setup']['opencv']}[/]"
        )
    print_verdict(console, report)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.output, report)
    console.print(f"wrote {args.output}")


if __name__ == "__main__":
    try:
        main()
    except HcltError as err:  # a missing root or model: one line, as the CLI does
        sys.exit(f"error: {err}")
