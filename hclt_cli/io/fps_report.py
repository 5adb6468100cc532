"""The FPS report of a run: how fast, where the time went, how tracking went, and why
the run ended — written as JSON next to the video and CSV (:mod:`hclt_cli.io.json_out`).

Two rates are reported because they answer different questions: the *tracker* FPS
(frames / time inside the loop step) is what the hybrid controls; the *pipeline* FPS
(frames / wall time) includes capture, decoding, drawing and writing, and is what a user
sees. ``cpu_ms_per_frame`` is the process's CPU time (every thread: capture, sampler,
tracker, recovery, sinks) per tracked frame: what the run costs a machine that has other
work to do, which a paced live run does not show in its FPS.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from hclt_cli.geometry import Box
from hclt_cli.loop.record import CALL_COLUMNS, FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.run_stats import RunStats
from hclt_cli.timings import Timings

CONFIDENT = "NORMAL without sweep"
"""The ``step_ms_by_state`` key of NORMAL frames on which the global sweep did not run."""

STAGES = ("t_camera_ms", "t_predict_ms", "t_detect_ms", "t_feedforward_ms", "t_quality_ms", "t_update_ms", "t_sweep_ms",
          "t_step_ms")


@dataclass
class RecordSummary:
    """Running totals over the records of a run (kept small: counts and stage times)."""

    detectors: Counter[str] = field(default_factory=Counter)
    states: Counter[str] = field(default_factory=Counter)
    recoveries: int = 0
    sweeps: int = 0
    """Frames whose box came from the global sweep."""
    drift_guards: int = 0
    calls: Counter[str] = field(default_factory=Counter)
    """Detector calls over the tracked frames (:data:`~hclt_cli.loop.record.CALL_COLUMNS`)."""
    stage_ms: dict[str, Timings] = field(default_factory=lambda: {s: Timings() for s in STAGES})
    stage_ms_by_state: dict[str, Timings] = field(default_factory=lambda: {"NORMAL": Timings(), "LOST": Timings()})

    def add(self, record: FrameRecord) -> None:
        self.detectors[record.detector] += 1
        self.states[record.state] += 1
        self.recoveries += record.recovered
        self.sweeps += record.swept
        self.drift_guards += record.drift_guard
        for column in CALL_COLUMNS:
            self.calls[column] += getattr(record, column)
        for stage in STAGES:
            self.stage_ms[stage].append(getattr(record, stage))
        self._by_state(record.state).append(record.t_step_ms)
        if record.state == "NORMAL" and not record.sweep_active:
            self._by_state(CONFIDENT).append(record.t_step_ms)

    def _by_state(self, state: str) -> Timings:
        """The step times of ``state``, made on its first frame (a Timings reserves its
        buffer when made, so not one per call)."""
        if state not in self.stage_ms_by_state:
            self.stage_ms_by_state[state] = Timings()
        return self.stage_ms_by_state[state]


class TargetsSummary:
    """Running totals of a run with several targets: one :class:`RecordSummary` per
    target and one over every target's records (``total``)."""

    def __init__(self, targets: int) -> None:
        self.total = RecordSummary()
        self.targets = [RecordSummary() for _ in range(targets)]
        self.last: tuple[FrameRecord, ...] = ()
        """The last frame's records, for progress displays."""

    def add(self, frame: FrameTargets) -> None:
        for summary, record in zip(self.targets, frame.records, strict=True):
            summary.add(record)
            self.total.add(record)
        self.last = frame.records

    def report(self, starts: Sequence[Box], frames: int) -> dict[str, Any]:
        """What ``report.json`` says of each target, and the RD calls of all together per
        frame (``frames``: tracked frames)."""
        rd_calls = self.total.calls["rd_calls"]
        return {
            "targets": [{"target": n, "init": list(box.as_tuple()), **_tracking(summary)}
                        for n, (summary, box) in enumerate(zip(self.targets, starts, strict=True), start=1)],
            "rd_calls_per_frame_all_targets": rd_calls / frames if frames else math.nan,
        }


def _tracking(summary: RecordSummary) -> dict[str, Any]:
    """How one target's tracking went."""
    tracked = summary.detectors["RD"] + summary.detectors["FD"]
    return {
        "rd_share": summary.detectors["RD"] / tracked if tracked else math.nan,
        "fd_share": summary.detectors["FD"] / tracked if tracked else math.nan,
        "calls_per_frame": {c: summary.calls[c] / tracked if tracked else math.nan for c in CALL_COLUMNS},
        "lost_frames": summary.states["LOST"],
        "recoveries": summary.recoveries,
        "sweep_handovers": summary.sweeps,
        "drift_guard_frames": summary.drift_guards,
        "step_ms": summary.stage_ms["t_step_ms"].summary(),
    }


def build_report(stats: RunStats, summary: RecordSummary, *, source: str, profile: str,
                 params: dict[str, Any], extra: dict[str, Any] | None = None, init_frames: int = 0) -> dict[str, Any]:
    """The report as a JSON-ready dict. ``frames`` counts every frame in the outputs
    (``init_frames`` of them initialised the tracker); the rates use tracked frames."""
    frames = stats.frames
    track_s = stats.track_ms.total / 1000.0
    tracked = summary.detectors["RD"] + summary.detectors["FD"]
    return {
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "source": source,
        "profile": profile,
        "end_reason": stats.end_reason,
        "frames": frames + init_frames,
        "tracked_frames": frames,
        "fps": {
            "tracker": frames / track_s if track_s > 0 else math.nan,
            "pipeline": frames / stats.wall_s if stats.wall_s > 0 else math.nan,
        },
        "cpu_ms_per_frame": stats.cpu_s * 1000.0 / frames if frames else math.nan,
        "rd_share": summary.detectors["RD"] / tracked if tracked else math.nan,
        "fd_share": summary.detectors["FD"] / tracked if tracked else math.nan,
        "calls_per_frame": {c: summary.calls[c] / tracked if tracked else math.nan for c in CALL_COLUMNS},
        "lost_frames": summary.states["LOST"],
        "recoveries": summary.recoveries,
        "sweep_handovers": summary.sweeps,
        "drift_guard_frames": summary.drift_guards,
        "stages_ms": {
            "capture": stats.capture_ms.summary(),
            **{s[2:-3]: v.summary() for s, v in summary.stage_ms.items()},
            **{f"sink_{name}": v.summary() for name, v in stats.sink_ms.items()},
            "frame": stats.frame_ms.summary(),
        },
        "step_ms_by_state": {state: v.summary() for state, v in summary.stage_ms_by_state.items()},
        "recovery_p95_ratio": _p95_ratio(summary.stage_ms_by_state),
        **(extra or {}),
        "params": params,
    }


def _p95_ratio(by_state: dict[str, Timings]) -> float:
    """p95 of the loop step while LOST (the recovery search running beside it) over its
    p95 while tracking normally and confidently (NORMAL frames without a sweep tile, whose
    extra RD call would flatter the ratio): the cost the search puts on the loop (NaN
    without both)."""
    lost, normal = by_state.get("LOST"), by_state.get(CONFIDENT)
    if not lost or not normal:
        return math.nan
    return lost.percentile(95) / normal.percentile(95)


