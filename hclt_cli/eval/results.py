"""Per-sequence result files: what a tracker output, frame by frame.

Layout (as got10k and pysot lay it out, so runs are resumable and re-analysed without
re-running): ``<results>/<dataset>/<tracker>/<sequence>.txt`` holds one line per frame,
``x,y,w,h,score`` (the first four columns are what OTB-style toolkits read; ``score`` is
the tracker's confidence, 0 where it declares the target lost), and
``<sequence>_time.txt`` holds ``tracker_s,frame_s`` per frame: the time inside the
tracker call, and the whole frame (decode + tracker). Frame 1 is the init frame: its box
is the given one, its times are those of ``init``.

Trackers that emit per-frame records (the hybrid) also get ``<sequence>_records.csv``,
the :class:`hclt_cli.loop.record.FrameRecord` of every frame (detector used, quality
terms, state...) for long-term analysis and the RD share — without its wall-clock stage
times, so that with a modelled scheduling clock every file but ``_time.txt`` is the same
on every run, on a busy machine as on an idle one.

A real-time evaluation (``hclt eval --realtime``) also writes ``<sequence>_realtime.csv``,
one row per frame (:class:`FrameTiming`): when the frame arrived, which frame's box
answered it (its own, or for a *stale* frame, one that arrived while the tracker was
busy, the last frame the tracker took), and the modelled cost of the step that took it.
Its records then hold the frames the tracker took only, each with its frame index.

Files are written to a temporary name of the writer's own and renamed
(:mod:`hclt_cli.io.atomic`), so an interrupted run never leaves a half-written result
that a later run would mistake for a finished one.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hclt_cli.geometry import Box
from hclt_cli.io.atomic import write_atomic, write_text_atomic
from hclt_cli.io.csv_log import CsvRecordWriter, read_records
from hclt_cli.io.json_out import write_json
from hclt_cli.loop.record import CALL_COLUMNS, DECISION_COLUMNS, FrameRecord


@dataclass(frozen=True)
class SequenceResult:
    """One tracker's output on one sequence."""

    boxes: tuple[Box, ...]
    scores: np.ndarray
    tracker_s: np.ndarray
    frame_s: np.ndarray
    rd_frames: int | None = None
    """Frames on which a hybrid ran its RD (from its records); None for other trackers."""
    calls: dict[str, int] | None = None
    """A hybrid's detector calls over the tracked frames (init excluded), from its
    records: ``rd_calls``, ``fd_calls`` and the RD's by cause (``rd_<cause>``)."""
    timeline: tuple[FrameTiming, ...] | None = None
    """A real-time evaluation's arrivals and answers, one per frame; None otherwise."""

    @property
    def processed(self) -> int:
        """Frames the tracker took itself, the init frame included (every frame, outside
        a real-time evaluation); the others were answered with its last box."""
        return len(self.boxes) - self.missed

    @property
    def missed(self) -> int:
        """Frames answered with a stale box (they arrived while the tracker was busy)."""
        return 0 if self.timeline is None else sum(t.stale for t in self.timeline)

    @property
    def tracking_fps(self) -> float:
        """Frames per second of the tracker call alone, over the frames it took, init
        frame excluded (a stale frame costs no call)."""
        total = float(self.tracker_s[1:].sum())
        return (self.processed - 1) / total if total > 0 else math.nan

    @property
    def frame_fps(self) -> float:
        """Frames per second including frame decoding, init frame excluded."""
        total = float(self.frame_s[1:].sum())
        return (self.processed - 1) / total if total > 0 else math.nan


@dataclass(frozen=True)
class FrameTiming:
    """One frame of a real-time evaluation, on the modelled clock (milliseconds from the
    init frame's arrival)."""

    frame: int
    arrival_ms: float
    answer_of: int
    """The frame whose box answers this one: itself when the tracker took it."""
    cost_ms: float
    """The modelled cost of the step that took this frame (0 for a stale frame)."""
    busy_until_ms: float
    """When the tracker is free again after this frame (a forgiven grace step is free at
    once)."""

    @property
    def stale(self) -> bool:
        return self.answer_of != self.frame


TIMELINE_HEADER = "frame,arrival_ms,stale,answer_of,cost_ms,busy_until_ms"


def result_paths(results_dir: Path, dataset: str, tracker: str, sequence: str) -> tuple[Path, Path]:
    folder = results_dir / dataset / safe_name(tracker)
    return folder / f"{sequence}.txt", folder / f"{sequence}_time.txt"


def records_path(results_dir: Path, dataset: str, tracker: str, sequence: str) -> Path:
    return results_dir / dataset / safe_name(tracker) / f"{sequence}_records.csv"


def timeline_path(results_dir: Path, dataset: str, tracker: str, sequence: str) -> Path:
    return results_dir / dataset / safe_name(tracker) / f"{sequence}_realtime.csv"


def safe_name(tracker: str) -> str:
    """A tracker name as a folder name (``hclt:nanotrack-v3`` → ``hclt_nanotrack-v3``)."""
    return tracker.replace(":", "_").replace("/", "_")


def write_result(results_dir: Path, dataset: str, tracker: str, sequence: str, result: SequenceResult,
                 records: list[FrameRecord] | None = None) -> None:
    """Store a result; the boxes file is written last, so its presence means complete."""
    boxes_path, time_path = result_paths(results_dir, dataset, tracker, sequence)
    boxes_path.parent.mkdir(parents=True, exist_ok=True)
    if records:
        def write_records(tmp: Path) -> None:
            with CsvRecordWriter(tmp, DECISION_COLUMNS) as writer:
                for record in records:
                    writer.log(record)

        write_atomic(records_path(results_dir, dataset, tracker, sequence), write_records)
    if result.timeline is not None:
        rows = [f"{t.frame},{t.arrival_ms:.6f},{int(t.stale)},{t.answer_of},{t.cost_ms:.6f},{t.busy_until_ms:.6f}"
                for t in result.timeline]
        write_text_atomic(timeline_path(results_dir, dataset, tracker, sequence),
                          "\n".join([TIMELINE_HEADER, *rows]) + "\n")
    box_lines = [
        f"{b.x:.3f},{b.y:.3f},{b.w:.3f},{b.h:.3f},{s:.5f}" for b, s in zip(result.boxes, result.scores, strict=True)
    ]
    time_lines = [f"{t:.6f},{f:.6f}" for t, f in zip(result.tracker_s, result.frame_s, strict=True)]
    write_text_atomic(time_path, "\n".join(time_lines) + "\n")
    write_text_atomic(boxes_path, "\n".join(box_lines) + "\n")


def read_result(results_dir: Path, dataset: str, tracker: str, sequence: str) -> SequenceResult | None:
    """The stored result, or None when it is absent, incomplete or unreadable (a file
    that is not the rows this module writes is as good as none: the run is made again)."""
    boxes_path, time_path = result_paths(results_dir, dataset, tracker, sequence)
    if not (boxes_path.is_file() and time_path.is_file()):
        return None
    try:
        rows = np.loadtxt(boxes_path, delimiter=",", ndmin=2)
        times = np.loadtxt(time_path, delimiter=",", ndmin=2)
    except (OSError, ValueError):
        return None
    if rows.ndim != 2 or rows.shape[1] != 5 or times.shape != (rows.shape[0], 2):
        return None
    boxes = tuple(Box(*map(float, r[:4])) for r in rows)
    rec_path = records_path(results_dir, dataset, tracker, sequence)
    rd_frames, calls = None, None
    try:
        if rec_path.is_file():
            tracked = read_records(rec_path)[1:]
            rd_frames = sum(r["detector"] == "RD" for r in tracked)
            calls = {c: sum(int(r[c]) for r in tracked) for c in CALL_COLUMNS}
    except (OSError, ValueError, KeyError):
        return None
    timeline = None
    timing_path = timeline_path(results_dir, dataset, tracker, sequence)
    if timing_path.is_file():
        timeline = _read_timeline(timing_path, len(boxes))
        if timeline is None:
            return None
    return SequenceResult(boxes, rows[:, 4].copy(), times[:, 0].copy(), times[:, 1].copy(), rd_frames, calls,
                          timeline)


def _read_timeline(path: Path, frames: int) -> tuple[FrameTiming, ...] | None:
    """The rows of a ``_realtime.csv``; None unless it is one row per frame, in order."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
        if not lines or lines[0] != TIMELINE_HEADER:
            return None
        timeline = []
        for i, line in enumerate(lines[1:]):
            frame, arrival, _, answer_of, cost, busy = line.split(",")
            timeline.append(FrameTiming(int(frame), float(arrival), int(answer_of), float(cost), float(busy)))
            if timeline[-1].frame != i:
                return None
    except (OSError, ValueError):
        return None
    return tuple(timeline) if len(timeline) == frames else None


def config_path(results_dir: Path, dataset: str, tracker: str) -> Path:
    return results_dir / dataset / safe_name(tracker) / "config.json"


def read_config(results_dir: Path, dataset: str, tracker: str) -> dict[str, Any] | None:
    """The configuration a tracker's stored results were made with (None if unknown)."""
    path = config_path(results_dir, dataset, tracker)
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def write_config(results_dir: Path, dataset: str, tracker: str, config: dict[str, Any]) -> None:
    """Record the configuration; a different one first clears the stale results."""
    path = config_path(results_dir, dataset, tracker)
    if path.parent.is_dir() and read_config(results_dir, dataset, tracker) != config:
        for old in path.parent.glob("*.txt"):
            old.unlink()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, config, sort_keys=True)
