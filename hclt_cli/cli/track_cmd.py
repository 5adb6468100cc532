"""``hclt track SOURCE``: run HCLT on a video, an image folder, a camera or a stream.

Parsing and presenting only: the options become a :class:`~hclt_cli.runner.RunPlan`,
the run (:mod:`hclt_cli.runner`: source, sampler, closed loop, sinks, report) is the one
the library's :func:`hclt_cli.api.track` runs too, and this command adds what a terminal
needs — notes, a progress bar, the selection page, Ctrl-C and SIGTERM, a summary and an
exit status. Whatever ends the run — the end of the input, Ctrl-C, SIGTERM, a stream
that died, an error — every sink is closed and the report says why it ended.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, closing, contextmanager, suppress
from pathlib import Path
from typing import Any

import click
import numpy as np
from rich.console import Console
from rich.table import Table

from hclt_cli.cli import run_setup
from hclt_cli.cli.options import model_dir_option
from hclt_cli.cli.signals import SIGNAL_EXIT, GracefulStop
from hclt_cli.errors import HcltError, InputError, OutputError, RunFailed
from hclt_cli.eval.datasets import read_ground_truth
from hclt_cli.eval.realtime_report import live_score
from hclt_cli.geometry import Box
from hclt_cli.hosts import is_loopback
from hclt_cli.io.address import address_family, parse_address, shown_host
from hclt_cli.io.frames import check_boxes
from hclt_cli.io.live_view import LiveView
from hclt_cli.io.mcap_images import HELP as MCAP_IMAGES_HELP
from hclt_cli.io.mcap_images import parse_mcap_images
from hclt_cli.io.sink import Sink
from hclt_cli.io.sink_thread import SinkThread
from hclt_cli.io.sources import END_OF_INPUT, SourceFrame, check_names_something, ended_as_asked
from hclt_cli.io.video_sink import VIDEO_CODECS
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.params import load_profile, parse_assignments
from hclt_cli.runner import Outputs, Record, Run, RunHooks, RunPlan
from hclt_cli.select.server import SelectionServer
from hclt_cli.trackers import TrackerBuilder
from hclt_cli.tracking import TrackResult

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
@click.option("--out", "out_dir", type=click.Path(path_type=Path, file_okay=False), default=None,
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
    check_names_something(source)  # a missing file is the first thing to say
    boxes = run_setup.init_boxes(init_boxes, init_from, select_address is not None)
    select = parse_address(select_address, "--select") if select_address is not None else None
    overrides = parse_assignments(params)
    overrides.update(_ablations(rd, fd, no_feedforward, no_feedback, rd_only, fd_only, rd_share))
    profile = load_profile(device)
    images = parse_mcap_images(mcap_images)
    if no_mcap and mcap_path is not None:
        raise InputError("--mcap and --no-mcap exclude each other")
    live = parse_address(live_address) if live_address is not None else None
    if live is not None and len(boxes) > 1:
        raise InputError("--live follows one target; track several without it (the MCAP log has them all)")
    if live is not None and select is not None and live[1] == select[1] != 0:
        raise InputError(f"--live and --select both ask for port {live[1]}: the page and the viewer need one each")
    out = out_dir or _claim_default_out(source)
    with _kept_unless_empty(out, claimed=out_dir is None):
        mcap = None if no_mcap else mcap_path or out / "track.mcap"
        plan = RunPlan(source, profile.params(overrides), TrackerBuilder(model_dir, device,
                       calibration=calibration), profile.name, boxes,
                       explicit=frozenset(overrides) | frozenset(profile.overrides), chosen=frozenset(overrides),
                       outputs=Outputs(out, video=not no_video, mcap=mcap, images=images, threads=not inline_io,
                                       video_codec=video_codec, live=live, report=True),
                       realtime=realtime, read_ahead=not inline_io, limit=max_frames - 1 if max_frames else None,
                       limit_text=f"--max-frames {max_frames}")
        plan.refuse_collisions([(what, path) for what, path in (
            ("the --device profile", profile.path), ("the --init-from file", init_from),
            ("the --calibration file", calibration)) if path is not None])

        with ExitStack() as stack:
            hooks = _TrackHooks(console, stack, select, realtime and init_from is not None, init_from)
            run = Run(plan, hooks)
            records = stack.enter_context(closing(iter(run)))
            hooks.frame(*next(records), init=True)
            targets = f", {len(run.boxes)} targets" if run.several else ""
            assert run.source is not None
            console.print(f"[bold]hclt track[/] {run.source.description} → {out}/  "
                          f"(profile {profile.name}, RD {run.params.runtime.rd}, FD {run.params.runtime.fd}{targets})")
            try:
                for image, record in run_setup.progress(console, run, records):
                    hooks.frame(image, record)
            except HcltError as err:
                raise RunFailed(str(err)) from err
            finally:
                if hooks.page is not None and run.report is not None:
                    hooks.page.finish(run.report)
        assert run.report is not None and run.stopper is not None and run.source is not None
        _print_summary(console, run.report, out)
        if run.stopper.cause is not None:
            raise click.exceptions.Exit(SIGNAL_EXIT.get(run.stopper.cause, 1))
        if run.source.end_reason is not None and not ended_as_asked(run.source.end_reason):
            console.print(f"hclt: warning: {run.source.end_reason}", style="yellow", highlight=False)
            raise click.exceptions.Exit(EARLY_END_EXIT)


class _TrackHooks(RunHooks):
    """What ``hclt track`` adds to the run: notes on the terminal, the selection page and
    its progress, Ctrl-C and SIGTERM, the live view's URL, a real-time replay's score."""

    def __init__(self, console: Console, stack: ExitStack, select: tuple[str, int] | None, scored: bool,
                 init_from: Path | None) -> None:
        self.console = console
        self.stack = stack
        self.select = select
        self.page: _PageProgress | None = None
        self.answered: list[tuple[int, Box, float]] | None = [] if scored else None
        """Every frame's ``(index, box, confidence)``, for scoring a real-time replay of a
        ground truth (``--realtime`` with ``--init-from``, one target)."""
        self.init_from = init_from

    def frame(self, image: np.ndarray, record: Record, init: bool = False) -> None:
        """A frame the run tracked: its answer kept for the score, the page told."""
        assert not isinstance(record, TrackResult), "hclt track runs the hybrid"
        if self.answered is not None:
            assert isinstance(record, FrameRecord), "a scored run has one target"
            self.answered.append((record.frame, record.box, 1.0 if init else record.confidence))
        if self.page is not None:
            self.page(image, record)

    def opened(self, run: Run, note: str | None) -> None:
        if note:
            self.console.print(f"[yellow]note:[/] {note}")

    def choose(self, run: Run, first: SourceFrame, frames: Iterator[SourceFrame]) -> tuple[SourceFrame, list[Box]]:
        if self.select is None:
            return super().choose(run, first, frames)
        assert run.source is not None
        outputs = run.plan.outputs
        if outputs is not None and outputs.live is not None:
            _check_port_free(outputs.live)  # before the user draws boxes, not after
        scale = run.params.runtime.input_scale if run.hybrid else 1.0
        page = _serve_selection(self.console, self.stack, self.select, first, frames if run.source.live else None,
                                outputs is not None and outputs.live is not None, scale)
        self.page = _PageProgress(page)
        selection = page.wait_for_selection()
        return selection.frame, list(selection.boxes)

    def stopper(self, run: Run) -> GracefulStop:
        assert run.source is not None
        return GracefulStop(on_stop=run.source.stop)

    def ready(self, run: Run) -> None:
        outputs = run.plan.outputs
        assert outputs is not None
        if outputs.images.note and (outputs.mcap is not None or outputs.live is not None):
            self.console.print(f"[yellow]note:[/] {outputs.images.note}", highlight=False)
        run_setup.announce_replaced(self.console, run.replaced)
        _announce_live(self.console, run.sinks, outputs.live)

    def report(self, run: Run) -> dict[str, Any]:
        if self.answered is None or self.init_from is None:
            return {}
        assert run.source is not None
        return {"realtime_score": _live_score(self.answered, self.init_from, run.source, run.stats.end_reason)}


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


def _check_port_free(address: tuple[str, int]) -> None:
    """An :class:`OutputError` now if ``--live`` could not serve at ``address`` (a port
    in use): with ``--select`` the viewer starts only after the boxes are drawn."""
    host, port = address
    if port == 0:
        return
    with socket.socket(address_family(host), socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as err:
            raise OutputError(f"--live {shown_host(host)}:{port}: cannot serve there: {err.strerror or err}") from None


def _serve_selection(console: Console, stack: ExitStack, address: tuple[str, int], first: Any,
                     live_frames: Iterator[Any] | None, live_view: bool, scale: float) -> SelectionServer:
    """The selection page for ``first`` (with newer frames from ``live_frames`` for a
    camera or stream), its URL printed; ``scale`` is the hybrid's input scale, at which
    the boxes drawn must still be trackable (the run checks them again)."""
    def check(boxes: Sequence[Box], image: np.ndarray) -> None:
        if live_view and len(boxes) > 1:
            raise InputError("--live follows one target: draw one box")
        check_boxes(list(boxes), image, scale)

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


def _claim_default_out(source: str) -> Path:
    """``runs/<source>-<date>-<time>``, made now, with ``-2``, ``-3``… where a run started
    in the same second has that folder already: made at once (not only tested for), so
    that two runs without ``--out`` started together never write into one folder."""
    base = Path("runs") / f"{_stem(source)}-{time.strftime('%Y%m%d-%H%M%S')}"
    out, n = base, 1
    while True:
        try:
            out.mkdir(parents=True)
            return out
        except FileExistsError:
            n += 1
            out = base.with_name(f"{base.name}-{n}")
        except OSError as err:
            raise OutputError(f"cannot make {out}: {err.strerror or err}") from None


@contextmanager
def _kept_unless_empty(out: Path, claimed: bool) -> Iterator[None]:
    """A folder made for the run (``claimed``) is removed again if the run leaves nothing
    in it (refused, or failed before its first frame)."""
    try:
        yield
    finally:
        if claimed:
            with suppress(OSError):  # not empty: the run wrote there
                out.rmdir()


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
        ("tracker FPS", _number(fps['tracker'], 1)),
        ("pipeline FPS", _number(fps['pipeline'], 1)),
        ("RD / FD share", f"{_pct(report['rd_share'])} / {_pct(report['fd_share'])}"),
        ("frames LOST", f"{report['lost_frames']}"),
        ("recoveries / sweep hand-overs", f"{report['recoveries']} / {report['sweep_handovers']}"),
        ("step p50 / p95 ms", f"{_number(stages['step']['p50'], 2)} / {_number(stages['step']['p95'], 2)}"),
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
        rows.append(("real time: AUC / LT F (every frame)", f"{_score(score['auc'])} / {_score(score['lt_f_score'])}"))
    for k, v in rows:
        table.add_row(k, v)
    console.print(table)
    console.print(f"outputs in {out}/")


def _number(v: float | None, digits: int) -> str:
    """A figure of the report, or "-" where it is undefined (a run of its init frame alone)."""
    return "-" if v is None or math.isnan(v) else f"{v:.{digits}f}"


def _pct(v: float) -> str:
    return "-" if math.isnan(v) else f"{v:.0%}"


def _score(v: float | None) -> str:
    """A score of the report, or "-" where it is undefined (no frame to score it on)."""
    return "-" if v is None or math.isnan(v) else f"{v:.3f}"
