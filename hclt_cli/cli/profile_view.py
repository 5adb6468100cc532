"""What ``hclt profile`` shows and saves: the profiles table, the run's header, the
per-stage table and the JSON document.

Presentation only — the numbers come from :mod:`hclt_cli.device.report` and
:mod:`hclt_cli.device.profiling`. Every number printed carries its label: the
``measured`` column says on what it was measured, an estimate cites its factor and
source through a numbered note, and an NPU stage a host cannot estimate says so.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from hclt_cli.device.estimate import Estimate
from hclt_cli.device.mode import ModeDecision
from hclt_cli.device.probe import DeviceInfo
from hclt_cli.device.report import ProfileReport, StageRow, estimated_per_frame
from hclt_cli.io.fps_report import RecordSummary
from hclt_cli.params import HCLTParams, Profile, builtin_profiles
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.version import __version__

NOT_ESTIMATED = (
    "camera/ISP capture latency",
    "MPP hardware decoding and encoding",
    "DDR contention between NPU, CPU and VPU",
    "thermal throttling",
)
"""What a host can neither measure nor estimate for an RK3588: nothing on a host stands in
for them (``docs/rk3588.md``), so a host report lists them as unavailable off-board."""


def profiles_table(profiles: list[Profile]) -> Table:
    """``--list``: each profile's description and the choices that set its speed."""
    builtin = set(builtin_profiles().values())
    table = Table(title="hclt device profiles")
    for column in ("profile", "backend", "RD / FD", "threads ORT/cv2", "NPU cores t/s/h",
                   "f_target", "input scale", "sampler Δf/blur"):
        table.add_column(column, overflow="fold")
    table.add_column("description", overflow="fold")
    for profile in profiles:
        params = profile.params()
        rt = params.runtime
        cores = (f"{rt.npu_core_template}/{rt.npu_core_search}/{rt.npu_core_head}"
                 if rt.backend == "rknn" else "-")
        opencv = str(max(rt.opencv_threads, 1))
        origin = "built-in" if profile.path in builtin else str(profile.path)
        table.add_row(f"{escape(profile.name)}\n[dim]{escape(origin)}[/]", rt.backend,
                      f"{rt.rd} / {rt.fd}", f"{rt.intra_op_threads} / {opencv}", cores,
                      f"{params.switching.f_target:g} FPS", f"{rt.input_scale:g}",
                      f"{params.sampler.delta_f:g} FPS / {params.sampler.blur_ratio:g}",
                      escape(profile.description))
    return table


@dataclass(frozen=True)
class ProfileResult:
    """Everything one ``hclt profile`` run found out, ready to print and save."""

    profile: Profile
    params: HCLTParams
    runtime: RuntimeConfig
    """The runtime the loop actually used (``rknn`` becomes onnxruntime on a host)."""
    decision: ModeDecision
    requested_mode: str
    device: DeviceInfo
    cpus: tuple[int, ...]
    """The CPUs this process ran on."""
    load: float
    """The 1-minute load average after the run: above the CPU count, other processes
    competed with the loop, and its tail percentiles show it."""
    source: str
    live: bool
    report: ProfileReport
    not_run: dict[str, str]
    summary: RecordSummary
    end_reason: str
    sampler: dict[str, Any] | None
    estimate_basis: str | None
    """What the estimate column rests on, or None when there is none."""
    outputs: str
    notes: tuple[str, ...] = ()

    @property
    def tracked(self) -> int:
        return self.summary.detectors["RD"] + self.summary.detectors["FD"]

    def share(self, detector: str) -> float:
        return self.summary.detectors[detector] / self.tracked if self.tracked else math.nan

    @property
    def unattributed_ms(self) -> float | None:
        frame = self.report.frame
        return frame.stats.mean_ms - self.report.stage_sum_ms if frame else None

    def as_dict(self) -> dict[str, Any]:
        """The JSON document (``--json``)."""
        rt = self.params.runtime
        return {
            "hclt_version": __version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "profile": {"name": self.profile.name, "path": str(self.profile.path),
                        "description": self.profile.description, "backend": rt.backend,
                        "rd": rt.rd, "fd": rt.fd, "f_target": self.params.switching.f_target},
            "mode": {"mode": self.decision.mode, "requested": self.requested_mode,
                     "reasons": list(self.decision.reasons)},
            "device": self.device.as_dict(),
            "runtime": {"backend": self.runtime.backend,
                        "intra_op_threads": self.runtime.intra_op_threads,
                        "opencv_threads": self.runtime.opencv_threads, "cpus": list(self.cpus),
                        "load_average_1min": self.load},
            "source": {"description": self.source, "live": self.live},
            "frames": self.tracked,
            "end_reason": self.end_reason,
            "rd_share": self.share("RD"),
            "fd_share": self.share("FD"),
            "lost_frames": self.summary.states["LOST"],
            "dropped_frames": dropped_frames(self.sampler),
            "sampler": self.sampler,
            **{k: v for k, v in self.report.as_dict().items() if k != "mode"},
            "unattributed_ms": self.unattributed_ms,
            "not_run": self.not_run,
            "estimate_basis": self.estimate_basis,
            "unavailable_off_board": list(NOT_ESTIMATED) if self.estimate_basis else [],
            "outputs": self.outputs,
            "notes": list(self.notes),
        }

    def header_lines(self) -> list[str]:
        """The mode and why, the machine and its state, and what the loop ran on."""
        rt, d = self.params.runtime, self.device
        used = self.runtime.backend
        backend = (used if used == rt.backend
                   else f"{used} here (the profile's {rt.backend} needs the board)")
        opencv = str(max(self.runtime.opencv_threads, 1))
        lines = [
            f"[bold]hclt profile[/] {escape(self.profile.name)}: RD {rt.rd}, FD {rt.fd} on "
            f"{escape(self.source)}",
            f"[bold]mode: {self.decision.mode}[/] ({escape('; '.join(self.decision.reasons))})",
            f"machine: {d.machine}, {d.cpu_model or 'unknown CPU'}; running on CPUs "
            f"{_cpu_list(self.cpus)}; load average {self.load:.2f} (1 min)"
            + (" — other processes competed for the CPUs" if self.load > len(self.cpus) else ""),
            f"RD backend {backend}; threads: onnxruntime {self.runtime.intra_op_threads}, "
            f"OpenCV {opencv}",
        ]
        if self.decision.mode == "board":
            lines += _board_state(d)
        return lines

    def stage_table(self) -> tuple[Table, list[str]]:
        """The per-stage table, and its numbered estimate notes."""
        notes: list[str] = []
        estimated = self.estimate_basis is not None
        table = Table(title=f"per-stage latency, {self.tracked} frames (ms)")
        for column in ("stage", "on", "measured"):
            table.add_column(column)
        for column in ("calls", "p50", "p95", "p99", "per frame", "share"):
            table.add_column(column, justify="right")
        if estimated:
            table.add_column("RK3588 estimate (p50)", overflow="fold")

        def add(row: StageRow, share: float, style: str | None = None) -> None:
            extra = [_estimate(row.estimate, notes)] if estimated else []
            table.add_row(*_cells(row, share), *extra, style=style)

        frame = self.report.frame
        for row in self.report.stages:
            add(row, row.per_frame_ms / frame.stats.mean_ms if frame else math.nan)
        if frame:
            table.add_section()
            add(frame, 1.0, "bold")
        return table, notes

    def summary_lines(self) -> list[str]:
        """Coverage, FPS, the RD/FD split, drops, and what was not run or not knowable."""
        report, lines = self.report, []
        if report.frame and report.coverage is not None:
            lines.append(
                f"stage sum {report.stage_sum_ms:.3f} ms = {report.coverage:.1%} of the measured "
                f"frame mean {report.frame.stats.mean_ms:.3f} ms; the other "
                f"{self.unattributed_ms:.3f} ms is the loop's glue between the timed calls "
                "(switch decision, record building, call overhead)")
            stats = report.frame.stats
            lines.append(f"end to end: {report.fps:.1f} FPS (mean frame); frame p50 / p95 / p99 "
                         f"{stats.p50_ms:.2f} / {stats.p95_ms:.2f} / {stats.p99_ms:.2f} ms, "
                         f"{MEASURED_ON[self.decision.mode]}")
        lines.append(f"RD / FD share: {_pct(self.share('RD'))} / {_pct(self.share('FD'))} of "
                     f"{self.tracked} frames; LOST frames: {self.summary.states['LOST']}; "
                     f"run ended: {self.end_reason}")
        lines.append(_dropped(self.sampler))
        if self.not_run:
            lines.append("not run: " + "; ".join(f"{k}: {v}" for k, v in self.not_run.items()))
        if self.estimate_basis:
            lines.append(f"estimates: {escape(self.estimate_basis)}")
            lines.append(self._estimate_summary())
            lines.append("unavailable off-board (neither measured nor estimated): "
                         + ", ".join(NOT_ESTIMATED))
        lines.append(f"outputs: {escape(self.outputs)}")
        return lines + [escape(note) for note in self.notes]

    def _estimate_summary(self) -> str:
        """The board's frame time, or what of it can be estimated when an NPU stage
        cannot (a partial sum is labelled as one, never as a frame time)."""
        frame = self.report.frame.estimate if self.report.frame else None
        if frame is not None and frame.available:
            assert frame.low_ms is not None and frame.high_ms is not None
            fps = f"{1000 / frame.high_ms:.0f}–{1000 / frame.low_ms:.0f} FPS"
            return (f"RK3588 estimate: {frame.low_ms:.2f}–{frame.high_ms:.2f} ms per frame "
                    f"({fps}), {frame.provenance}")
        low, high = estimated_per_frame(self.report.stages)
        missing = [row.name for row in self.report.stages
                   if row.estimate is None or not row.estimate.available]
        return (f"RK3588 estimate: no frame time ({', '.join(missing)} unavailable off-board); "
                f"the estimated stages alone take {low:.2f}–{high:.2f} ms per frame")

    def print(self, console: Console) -> None:
        for line in self.header_lines():
            console.print(line)
        table, notes = self.stage_table()
        console.print(table)
        for i, note in enumerate(notes, 1):
            console.print(f"  [{i}] {note}", highlight=False)
        for line in self.summary_lines():
            console.print(line)


MEASURED_ON = {"host": "measured on this host", "board": "measured on this board"}


def _cells(row: StageRow, share: float) -> list[str]:
    s = row.stats
    return [row.name, row.where, row.measured, str(s.count), f"{s.p50_ms:.3f}", f"{s.p95_ms:.3f}",
            f"{s.p99_ms:.3f}", f"{row.per_frame_ms:.3f}", _pct(share)]


def _estimate(estimate: Estimate | None, notes: list[str]) -> str:
    """``low–high [n]``, or the reason there is none; ``[n]`` numbers the provenance."""
    if estimate is None:
        return "-"
    if not estimate.available:
        return estimate.provenance
    if estimate.provenance not in notes:
        notes.append(estimate.provenance)
    marker = notes.index(estimate.provenance) + 1
    low, high = estimate.low_ms, estimate.high_ms
    value = f"{low:.3f}" if low == high else f"{low:.3f}–{high:.3f}"
    return f"{value} \\[{marker}]"


def _board_state(d: DeviceInfo) -> list[str]:
    """SDK, governors, clocks and temperatures: what a board number depends on."""
    policies = ", ".join(
        f"{p.name} (CPUs {_cpu_list(p.cpus)}) {p.governor or '?'} {_mhz(p.cur_khz, 1e3)}"
        f"/{_mhz(p.max_khz, 1e3)} MHz" for p in d.cpufreq) or "unknown"
    npu = ", ".join(f"{n.name} {n.governor or '?'} {_mhz(n.cur_hz, 1e6)} MHz"
                    for n in d.npu) or "unknown"
    temps = ", ".join(f"{z.type or z.zone} {z.temp_c:.1f} °C" for z in d.thermal
                      if z.temp_c is not None) or "unknown"
    return [f"board: {d.board_model or 'unknown'} ({d.soc}); RKNN SDK {d.rknn_sdk or 'unknown'}, "
            f"rknn-toolkit-lite2 {d.rknnlite_version or '?'}, NPU driver {d.npu_driver or '?'}",
            f"CPU frequency: {policies}", f"NPU frequency: {npu}", f"temperatures: {temps}"]


def dropped_frames(sampler: dict[str, Any] | None) -> int:
    """Frames a live input delivered that were never tracked (0 for a file or folder):
    the sampler's rate, blur and lateness drops and the frames the grabber overwrote."""
    return sum(int(v or 0) for k, v in _drops(sampler).items())


def _drops(sampler: dict[str, Any] | None) -> dict[str, Any]:
    return {k: v for k, v in (sampler or {}).items()
            if k.startswith("dropped") or k == "overwritten"}


def _dropped(sampler: dict[str, Any] | None) -> str:
    if sampler is None:
        return "dropped frames: none (file input: every frame is tracked)"
    counts = ", ".join(f"{k} {v}" for k, v in _drops(sampler).items())
    return (f"dropped frames (live sampler): {dropped_frames(sampler)} ({counts}) of "
            f"{sampler.get('received', '?')} received")


def _cpu_list(cpus: tuple[int, ...]) -> str:
    return ",".join(str(c) for c in cpus) if cpus else "?"


def _mhz(value: int | None, per_mhz: float) -> str:
    return "?" if value is None else f"{value / per_mhz:.0f}"


def _pct(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.0%}"
