"""``hclt track SOURCE``: run HCLT on a video, an image folder, a camera or a stream.

Wiring only: the source (:mod:`hclt_cli.io.sources`, and the sampler for live input),
the closed loop (:mod:`hclt_cli.loop.tracker`), the sinks (annotated video, CSV, MCAP)
and the FPS report are built here and handed to :func:`hclt_cli.pipeline.track_frames`.
Whatever ends the run — the end of the input, Ctrl-C, SIGTERM, a stream that died, an
error — every sink is closed in ``finally`` and the report says why it ended.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import click
import numpy as np
from rich.console import Console
from rich.table import Table

from hclt_cli.cli import run_setup
from hclt_cli.cli.options import model_dir_option
from hclt_cli.cli.signals import SIGNAL_EXIT, GracefulStop
from hclt_cli.device.here import runtime_for_here
from hclt_cli.errors import InputError, first_line
from hclt_cli.eval.datasets import read_ground_truth
from hclt_cli.eval.realtime_report import live_score
from hclt_cli.geometry import Box
from hclt_cli.hosts import is_loopback
from hclt_cli.io.address import parse_address
from hclt_cli.io.fps_report import RecordSummary, TargetsSummary, build_report
from hclt_cli.io.frames import check_boxes, open_input, start_frames
from hclt_cli.io.json_out import write_json
from hclt_cli.io.live_view import LiveView
from hclt_cli.io.mcap_images import HELP as MCAP_IMAGES_HELP
from hclt_cli.io.mcap_images import parse_mcap_images
from hclt_cli.io.outputs import close_all, open_outputs, output_files
from hclt_cli.io.path_guard import refuse_collisions
from hclt_cli.io.sink_thread import SinkThread
from hclt_cli.io.sources import END_OF_INPUT, ended_as_asked, files_read
from hclt_cli.io.video_sink import VIDEO_CODECS, AnnotatedVideoSink
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.params import HCLTParams, load_profile, parse_assignments
from hclt_cli.pipeline import RunStats, Sink
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.select.server import SelectionServer
from hclt_cli.trackers import TrackerBuilder

EARLY_END_EXIT = 3
"""Exit status of a run whose input ended without being asked to (a stream that died, a
truncated file): its outputs are complete, but scripts must not take it for a full run."""


@click.command()
@click.argument("source")
@click.option("--init", "init_boxes", metavar="X,Y,W,H", multiple=True,
              help="Target box on the first frame (pixels, top-left + size); repeat it to track several targets.")
@click.option("--select", "select_address", metavar="[HOST:]PORT", default=None,
              help="Draw the target box(es) in a browser instead: serves the first frame on this port (loopback "
                   "unless HOST says otherwise; 0 takes a free port) and prints the URL.")
@click.option("--init-from", type=click.Path(path_type=Path),
              help="Take the box from the first line of an OTB/VOT ground-truth file.")
@click.option("--device", default="pc", show_default=True, help="Device profile: pc, rk3588, or a .toml file.")
@click.option("--rd", default=None, help="Reliable detector (default: the profile's).")
@click.option("--fd", default=None, help="Fast detector (default: the profile's).")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="Override a parameter (repeatable; see `hclt params`).")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=None,
              help="Output folder (default runs/<source>-<time>): track.mp4, track.csv, track.mcap, report.json.")
@click.option("--no-video", is_flag=True, help="Do not write the annotated video.")
@click.option("--video-codec", type=click.Choice(VIDEO_CODECS), default="auto", show_default=True,
              help="Annotated video codec: h264 (fragmented MP4, plays in browsers; needs hclt[h264]) or mp4v "
                   "(MPEG-4 Part 2, OpenCV); auto takes h264 where it is installed.")
@click.option("--mcap", "mcap_path", type=click.Path(path_type=Path), default=None,
              help="Write the MCAP log here instead of <out>/track.mcap.")
@click.option("--no-mcap", is_flag=True, help="Do not write the MCAP log.")
@click.option("--mcap-images", default=None, metavar="video|jpeg|N|off", help=MCAP_IMAGES_HELP)
@click.option("--live", "live_address", metavar="[HOST:]PORT", default=None,
              help="Serve the run live to Foxglove (WebSocket, the MCAP log's topics) on this port; loopback unless "
                   "HOST says otherwise. Needs hclt[live].")
@click.option("--realtime", is_flag=True,
              help="Replay a file at its native rate through the live sampler; with --init-from, report.json "
                   "scores the run as `hclt eval --realtime` does (frames not taken answered with the last box).")
@click.option("--inline-io", is_flag=True,
              help="Decode and write outputs on the tracking thread, one after the other (as `hclt profile` "
                   "measures), instead of on reader and writer threads.")
@click.option("--calibration", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="A board's calibration file: its detector costs drive the modelled scheduling clock.")
@click.option("--max-frames", type=click.IntRange(min=1), default=None, help="Stop after this many frames.")
@click.option("--no-feedforward", is_flag=True, help="Ablation: no feature points (r_f = 1, no FD correction).")
@click.option("--no-feedback", is_flag=True, help="Ablation: no observer (search at the last box).")
@click.option("--rd-only", is_flag=True, help="Ablation: RD on every frame.")
@click.option("--fd-only", is_flag=True, help="Ablation: FD on every frame.")
@click.option("--rd-share", type=click.FloatRange(0.0, 1.0, min_open=True), default=None,
              help="Ablation: RD on this share of frames (fixed schedule).")
@model_dir_option
def track(source: str, init_boxes: tuple[str, ...], select_address: str | None, init_from: Path | None, device: str,
          rd: str | None, fd: str | None,
          params: tuple[str, ...], out_dir: Path | None, no_video: bool, video_codec: str,
          mcap_path: Path | None, no_mcap: bool, mcap_images: str | None, live_address: str | None, realtime: bool,
          inline_io: bool, calibration: Path | None, max_frames: int | None, no_feedforward: bool, no_feedback: bool,
          rd_only: bool, fd_only: bool, rd_share: float | None, model_dir: Path | None) -> None:
    """Track one target, or several on one RD budget, in SOURCE: a video file, an image
    folder, a camera index or /dev/video device, an rtsp:// or http:// stream, or a
    GStreamer pipeline."""
    console = Console(stderr=True)
    boxes = run_setup.init_boxes(init_boxes, init_from, select_address is not None)
    select = parse_address(select_address, "--select") if select_address is not None else None
    overrides = parse_assignments(params)
    overrides.update(_ablations(rd, fd, no_feedforward, no_feedback, rd_only, fd_only, rd_share))
    profile = load_profile(device)
    hclt_params = profile.params().with_values(overrides)
    images = parse_mcap_images(mcap_images)
    if no_mcap and mcap_path is not None:
        raise InputError("--mcap and --no-mcap exclude each other")
    live = parse_address(live_address) if live_address is not None else None
    if live is not None and len(boxes) > 1:
        raise InputError("--live follows one target; track several without it (the MCAP log has them all)")
    out = out_dir or Path("runs") / f"{_stem(source)}-{time.strftime('%Y%m%d-%H%M%S')}"
    mcap = None if no_mcap else mcap_path or out / "track.mcap"
    written, removed = output_files(out, no_video, mcap)
    inputs = [*files_read(source), *((what, path) for what, path in (
        ("the --device profile", profile.path), ("the --init-from file", init_from),
        ("the --calibration file", calibration)) if path is not None)]
    refuse_collisions(inputs, [*written, ("the report", out / "report.json")], removed)

    with ExitStack() as stack:
        explicit = set(overrides) | set(profile.overrides)
        src, hclt_params = open_input(stack, source, hclt_params, explicit, realtime)
        builder = TrackerBuilder(model_dir, device, calibration=calibration)
        runtime = _runtime(hclt_params, console)
        rd_detector = builder.rd(hclt_params, runtime)  # the models load while a live source starts (or a page waits)
        frames, sampler, first = start_frames(stack, source, src, hclt_params, realtime, read_ahead=not inline_io)
        page = None
        if select is not None:
            page = _serve_selection(console, stack, select, first, frames if src.live else None, live is not None)
            selection = page.wait_for_selection()
            first, boxes = selection.frame, list(selection.boxes)
        check_boxes(boxes, first.image)
        several = len(boxes) > 1
        tracker = (builder.multi(hclt_params, runtime, len(boxes), rd=rd_detector) if several
                   else builder.hybrid(hclt_params, runtime, rd=rd_detector))
        stack.callback(tracker.close)
        # Entered before the sinks so that it is still in force while they close.
        stopper = stack.enter_context(GracefulStop(on_stop=src.stop))
        if images.note and (mcap is not None or live is not None):
            console.print(f"[yellow]note:[/] {images.note}", highlight=False)
        sinks = open_outputs(out, src.fps, no_video, mcap, images, hclt_params, profile.name, src.description,
                             threads=not inline_io, drop_frames=src.live or realtime, video_codec=video_codec,
                             live=live, targets=len(boxes))
        for sink in sinks:
            stack.callback(sink.close)
        stack.callback(stopper.hold)  # the sinks close unaborted even if init fails (the run's own finally holds too)

        _announce_live(console, sinks, live)
        summary: Any = TargetsSummary(len(boxes)) if several else RecordSummary()
        stats = RunStats()
        progress = _PageProgress(page) if page is not None else None
        init_record = tracker.init(first.image, boxes if several else boxes[0], first.index, first.timestamp)
        scored = realtime and init_from is not None  # --init-from gives one target
        answered = [(init_record.frame, init_record.box, 1.0)] if scored else None
        for sink in sinks:
            sink.write(first.image, init_record)
        if progress is not None:
            progress(first.image, init_record)
        remaining = run_setup.limited(frames, max_frames - 1 if max_frames else None)
        targets = f", {len(boxes)} targets" if several else ""
        console.print(f"[bold]hclt track[/] {src.description} → {out}/  "
                      f"(profile {profile.name}, RD {hclt_params.runtime.rd}, FD {hclt_params.runtime.fd}{targets})")
        try:
            run_setup.run(console, remaining, tracker, sinks, stats, summary, stopper, src, sampler, watch=progress,
                          answered=answered)
        except KeyboardInterrupt:
            stats.end_reason = "interrupted (Ctrl-C pressed twice)"
            raise
        except Exception as err:
            # The outputs are closed and kept, but must not pass for a finished run.
            stats.end_reason = f"failed after {stats.frames + 1} frames: {first_line(err)}"
            raise
        finally:
            stopper.hold()
            drain_start, drain_cpu = time.perf_counter(), time.process_time()
            sink_error = close_all(sinks)  # before the report, which counts what they wrote
            # what the sinks still had queued is part of the run's time
            stats.wall_s += time.perf_counter() - drain_start
            stats.cpu_s += time.process_time() - drain_cpu
            failed = stats.end_reason.startswith(("failed", "interrupted"))  # and propagating
            if sink_error is not None and not failed:
                stats.end_reason = f"failed after {stats.frames + 1} frames: {first_line(sink_error)}"
            if not stats.end_reason:
                stats.end_reason = src.end_reason or (f"--max-frames {max_frames} reached" if max_frames
                                                      else END_OF_INPUT)
            elif stats.end_reason == "stopped":
                stats.end_reason = f"stopped by {stopper.cause}" if stopper.cause else "stopped"
            extra: dict[str, Any] = {"output": {s.name: str(getattr(s, "path", "")) for s in sinks},
                                     "video_codec": next((_codec(s) for s in sinks if s.name == "video"), None),
                                     "clock": tracker.clock.describe()}
            if sampler is not None:
                extra["sampler"] = sampler.report()
            if answered is not None and init_from is not None:
                extra["realtime_score"] = _live_score(answered, init_from, src, stats.end_reason)
            threaded = {s.name: s.report() for s in sinks if isinstance(s, SinkThread)}
            if threaded:
                extra["sinks"] = threaded
            if several:
                extra.update(summary.report(boxes, stats.frames))
            report = build_report(stats, summary.total if several else summary, source=src.description,
                                  profile=profile.name, params=hclt_params.as_dict(), extra=extra, init_frames=1)
            write_json(out / "report.json", report)
            if progress is not None:
                progress.finish(report)
            if sink_error is not None and not failed:
                raise sink_error
    _print_summary(console, report, out)
    if stopper.cause is not None:
        raise click.exceptions.Exit(SIGNAL_EXIT.get(stopper.cause, 1))
    if src.end_reason is not None and not ended_as_asked(src.end_reason):
        console.print(f"hclt: warning: {src.end_reason}", style="yellow", highlight=False)
        raise click.exceptions.Exit(EARLY_END_EXIT)


def _live_score(answered: list[tuple[int, Box, float]], init_from: Path, src: Any, end_reason: str) -> dict[str, Any]:
    """The run scored on the ground truth as a real-time evaluation scores it: every
    frame of the file (up to the last one reached, when the run stopped early), those the
    tracker did not take answered with its last box. Were the first frame not the file's
    first (a replay that lost it before the tracker started), the file's first frames
    are answered with the init box, as an evaluation answers its first frame."""
    gt = read_ground_truth(init_from)
    if answered[0][0] > 0:
        answered = [(0, *answered[0][1:]), *answered]
    reached = answered[-1][0] + 1
    frames = src.frame_count if end_reason == END_OF_INPUT and src.frame_count else reached
    return live_score(answered, gt, max(frames, reached))


def _announce_live(console: Console, sinks: list[Sink], live: tuple[str, int] | None) -> None:
    if live is None:
        return
    url = next(s.sink.url for s in sinks if isinstance(s, SinkThread) and isinstance(s.sink, LiveView))
    console.print(f"live view: {url} (Foxglove: Open connection → Foxglove WebSocket)", highlight=False)
    if not is_loopback(live[0]):
        console.print(f"hclt: warning: --live on {live[0]} serves the camera's images to anyone who can reach "
                      f"this port; use 127.0.0.1 unless that is meant", style="yellow", highlight=False)


def _codec(sink: Sink) -> str:
    inner = sink.sink if isinstance(sink, SinkThread) else sink
    return inner.codec if isinstance(inner, AnnotatedVideoSink) else "?"



def _runtime(params: HCLTParams, console: Console) -> RuntimeConfig:
    runtime, note = runtime_for_here(params)
    if note:
        console.print(f"[yellow]note:[/] {note}")
    runtime.apply_opencv()
    return runtime


def _serve_selection(console: Console, stack: ExitStack, address: tuple[str, int], first: Any,
                     live_frames: Iterator[Any] | None, live_view: bool) -> SelectionServer:
    """The selection page for ``first`` (with newer frames from ``live_frames`` for a
    camera or stream), its URL printed."""
    def check(boxes: Sequence[Box], image: np.ndarray) -> None:
        if live_view and len(boxes) > 1:
            raise InputError("--live follows one target: draw one box")
        check_boxes(list(boxes), image)

    newer = (lambda: next(live_frames, None)) if live_frames is not None else None
    page = SelectionServer(*address, first, check=check, newer=newer)
    stack.callback(page.close)
    console.print(f"select the target(s): {page.url}", highlight=False)
    if not is_loopback(address[0]):
        console.print(f"hclt: warning: --select on {address[0]} serves the camera's images to anyone who can reach "
                      f"this port; use 127.0.0.1 unless that is meant", style="yellow", highlight=False)
    return page


class _PageProgress:
    """Feeds the selection page the run's state: frames, FPS, each target's state."""

    def __init__(self, page: SelectionServer) -> None:
        self.page = page
        self.frames = 0
        self._ema: float | None = None
        self._last: FrameRecord | FrameTargets | None = None

    def __call__(self, image: np.ndarray, record: FrameRecord | FrameTargets) -> None:
        self.frames += 1
        step = record.t_step_ms / 1000.0
        if self.frames > 1 and step > 0:
            self._ema = step if self._ema is None else 0.9 * self._ema + 0.1 * step
        self._last = record
        self.page.publish(self._state(), image, _records(record))

    def _state(self) -> dict[str, Any]:
        fps = 1.0 / self._ema if self._ema else None
        return {"frames": self.frames, "fps": fps, "targets": _targets_state(self._last)}

    def finish(self, report: dict[str, Any]) -> None:
        fps = report["fps"]["tracker"]
        self.page.finish(report["end_reason"], {**self._state(), "fps": fps if math.isfinite(fps) else None})


def _records(record: FrameRecord | FrameTargets) -> tuple[FrameRecord, ...]:
    return record.records if isinstance(record, FrameTargets) else (record,)


def _targets_state(record: FrameRecord | FrameTargets | None) -> list[dict[str, Any]]:
    if record is None:
        return []
    records = _records(record)
    return [{"target": n, "state": r.state, "detector": r.detector, "q_t": r.q_t if math.isfinite(r.q_t) else None,
             "box": [v for v in r.box.as_tuple()] if r.box.is_finite() else None}
            for n, r in enumerate(records, start=1)]


def _ablations(rd: str | None, fd: str | None, no_ff: bool, no_fb: bool, rd_only: bool, fd_only: bool,
               rd_share: float | None) -> dict[str, Any]:
    if rd_only and fd_only:
        raise InputError("--rd-only and --fd-only exclude each other")
    values: dict[str, Any] = {}
    if rd:
        values["runtime.rd"] = rd
    if fd:
        values["runtime.fd"] = fd
    if no_ff:
        values["use_feedforward"] = False
    if no_fb:
        values["use_feedback"] = False
    if rd_only:
        values["mode"] = "rd-only"
    if fd_only:
        values["mode"] = "fd-only"
    if rd_share is not None:
        values["rd_share"] = rd_share
    return values


def _stem(source: str) -> str:
    name = Path(source.rstrip("/")).name or "source"
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:40]


def _print_summary(console: Console, report: dict[str, Any], out: Path) -> None:
    table = Table(title=f"hclt track — {report['end_reason']}", show_header=False)
    table.add_column(style="bold")
    table.add_column(justify="right")
    fps = report["fps"]
    stages = report["stages_ms"]
    rows = [
        ("frames", f"{report['frames']}"),
        ("tracker FPS", f"{fps['tracker']:.1f}"),
        ("pipeline FPS", f"{fps['pipeline']:.1f}"),
        ("RD / FD share", f"{_pct(report['rd_share'])} / {_pct(report['fd_share'])}"),
        ("frames LOST", f"{report['lost_frames']}"),
        ("recoveries / sweep hand-overs", f"{report['recoveries']} / {report['sweep_handovers']}"),
        ("step p50 / p95 ms", f"{stages['step']['p50']:.2f} / {stages['step']['p95']:.2f}"),
    ]
    for target in report.get("targets", ()):
        rows.append((f"target {target['target']}: RD share, LOST",
                     f"{_pct(target['rd_share'])}, {target['lost_frames']} frames"))
    if "sampler" in report:
        counters = report["sampler"]
        rows.append(("sampled / received", f"{counters.get('sampled', 0)} / {counters.get('received', 0)}"))
    if "realtime_score" in report:
        score = report["realtime_score"]
        rows.append(("real time: frames taken / missed", f"{score['frames_processed']} / {score['frames_missed']}"))
        rows.append(("real time: AUC / LT F (every frame)", f"{score['auc']:.3f} / {score['lt_f_score']:.3f}"))
    for k, v in rows:
        table.add_row(k, v)
    console.print(table)
    console.print(f"outputs in {out}/")


def _pct(v: float) -> str:
    return "-" if math.isnan(v) else f"{v:.0%}"
