"""What ``hclt track`` and ``hclt profile`` build a run from, in one place, so that a
profile measures exactly the run a user gets: the init box, the frame source (with the
sampler for live input), the sinks, and the progress-reporting run loop."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from hclt_cli.cli.signals import GracefulStop
from hclt_cli.errors import InputError
from hclt_cli.eval.datasets import read_ground_truth
from hclt_cli.geometry import Box, parse_box
from hclt_cli.io.csv_log import CsvRecordWriter
from hclt_cli.io.fps_report import RecordSummary
from hclt_cli.io.video_sink import AnnotatedVideoSink
from hclt_cli.params import HCLTParams
from hclt_cli.pipeline import RunStats, Sink, Stepper, run_frames

MIN_INSIDE = 0.5
"""Share of the init box that must lie inside the first frame."""


def init_box(text: str | None, path: Path | None) -> Box:
    if (text is None) == (path is None):
        raise InputError("give the target box with --init X,Y,W,H or --init-from GROUNDTRUTH_FILE")
    if text is not None:
        try:
            return parse_box(text)
        except ValueError as err:
            raise InputError(f"--init: {err}") from None
    assert path is not None
    if path.is_dir():
        raise InputError(f"--init-from: {path} is a folder; give its ground-truth file "
                         "(groundtruth_rect.txt or groundtruth.txt)")
    if not path.is_file():
        raise InputError(f"--init-from: no such file {path}")
    first = read_ground_truth(path)[0]
    if first is None:
        raise InputError(f"--init-from: the first line of {path} has no box (target absent)")
    return first


def check_box(box: Box, frame: Any) -> None:
    h, w = frame.shape[:2]
    text = ",".join(f"{v:g}" for v in box.as_tuple())
    if not box.is_finite() or box.w <= 0 or box.h <= 0:
        raise InputError(f"init box {text} has no area (width and height must be > 0)")
    if box.clipped(w, h).area < MIN_INSIDE * box.area:
        raise InputError(f"init box {text} lies outside the {w}x{h} frame")


def open_frames(stack: ExitStack, spec: str, params: HCLTParams, explicit: set[str],
                realtime: bool, read_ahead: bool = False) -> tuple[Any, Iterator[Any], Any, Any, HCLTParams]:
    """Open ``spec`` and read its first frame: ``(source, frames, sampler, first, params)``.

    ``read_ahead`` decodes a file or folder on a reader thread (:mod:`hclt_cli.io.read_ahead`).

    Live input (or ``realtime``) turns camera-motion compensation on unless the profile
    or ``--param`` set it (``explicit`` holds the names they set): a live camera moves, a
    dataset's frames carry no camera motion the paper compensates. It also makes the
    ``auto`` scheduling clock the measured one: live, the tracker must keep up with the
    frames it really gets; a file tracked as fast as possible schedules on the modelled
    clock, so that it gives the same boxes on every machine load.
    """
    from hclt_cli.io.sources import open_source

    src = stack.enter_context(open_source(spec, params=params.sampler))
    if (src.live or realtime) and not explicit & {"camera_motion", "observer.camera_motion"}:
        params = params.with_values({"observer.camera_motion": True})
    if (src.live or realtime) and params.switching.clock == "auto":
        params = params.with_values({"switching.clock": "measured"})
    stream, sampler = frames(src, params, realtime, stack, read_ahead)
    first = next(stream, None)
    if first is None:
        raise InputError(f"{spec}: no frame could be read")
    return src, stream, sampler, first, params


def frames(src: Any, params: HCLTParams, realtime: bool, stack: ExitStack,
           read_ahead: bool = False) -> tuple[Iterator[Any], Any]:
    """Every frame of a file or folder (decoded ahead on a thread when ``read_ahead``);
    live input (or ``--realtime``) through the sampler."""
    if not (src.live or realtime):
        if not read_ahead:
            return src.frames(), None
        from hclt_cli.io.read_ahead import ReadAhead

        return stack.enter_context(ReadAhead(src.frames())), None
    from hclt_cli.io.sampler import RealtimeReplay, Sampler

    live = src if src.live else stack.enter_context(RealtimeReplay(src))
    sampler = stack.enter_context(Sampler(live, params.sampler))
    return sampler.frames(), sampler


def sinks(out: Path, fps: float | None, no_video: bool, mcap_path: Path | None, image_every: int | None,
          params: HCLTParams, profile: str, source: str, *, threads: bool = False,
          drop_frames: bool = False, video_codec: str = "auto", live: tuple[str, int] | None = None) -> list[Sink]:
    """The run's outputs in ``out``, all opened or none: a sink that cannot be opened
    removes the files the others had created. The default video and MCAP files a previous
    run left in ``out`` are removed when this run does not write them, so the folder never
    mixes two runs.

    ``threads`` puts each sink on its own thread (:mod:`hclt_cli.io.sink_thread`);
    ``drop_frames`` (live input) lets a sink that cannot keep up drop images rather than
    hold up the loop. ``video_codec`` is ``--video-codec``
    (:data:`~hclt_cli.io.video_sink.VIDEO_CODECS`); ``live`` (host, port) adds the live
    view (:mod:`hclt_cli.io.live_view`)."""
    for path, kept in ((out / "track.mp4", not no_video), (out / "track.mcap", mcap_path == out / "track.mcap")):
        if not kept:
            path.unlink(missing_ok=True)
    opened: list[tuple[Sink, Path | None]] = []
    jpegs = None
    try:
        opened.append((CsvRecordWriter(out / "track.csv"), out / "track.csv"))
        if not no_video:
            opened.append((AnnotatedVideoSink(out / "track.mp4", fps or 30.0, video_codec), out / "track.mp4"))
        if mcap_path is not None and live is not None:
            from hclt_cli.io.jpeg import JpegOnce

            jpegs = JpegOnce()  # the two send the same JPEG: encode it once
        if mcap_path is not None:
            from hclt_cli.io.mcap_log import McapSink

            mcap = McapSink(mcap_path, params=params, profile=profile, source=source, image_every=image_every,
                            jpegs=jpegs)
            opened.append((mcap, mcap_path))
        if live is not None:
            from hclt_cli.io.live_view import LiveView

            opened.append((LiveView(*live, jpegs=jpegs), None))
    except BaseException:
        for sink, created in opened:
            sink.close()
            if created is not None:
                created.unlink(missing_ok=True)
        raise
    from hclt_cli.io.sink_thread import SinkThread

    # A viewer must never hold the loop up: the live view is always on a thread, dropping images.
    return [SinkThread(sink, drop_frames=drop_frames or sink.name == "live") if threads or sink.name == "live"
            else sink for sink, _ in opened]


def run(console: Console, frames: Iterator[Any], tracker: Stepper, sinks: list[Sink], stats: RunStats,
         summary: RecordSummary, stopper: GracefulStop, src: Any, sampler: Any) -> None:
    columns = [TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[fps]} FPS  {task.fields[state]}"), TimeElapsedColumn()]
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("tracking", total=src.frame_count - 1 if src.frame_count else None, fps="-", state="")
        ema: list[float] = []

        def on_record(record: Any) -> None:
            summary.add(record)
            step = record.t_step_ms / 1000.0
            ema.append(step if not ema else 0.9 * ema[-1] + 0.1 * step)
            ema[:] = ema[-1:]
            if sampler is not None and ema[0] > 0:
                sampler.report_tracking_rate(1.0 / ema[0])
            if stats.frames % 5 == 0:
                bar.update(task, advance=5, fps=f"{1.0 / ema[0]:.0f}" if ema[0] > 0 else "-",
                           state=f"{record.state} Q={record.q_t:.2f}")

        run_frames(frames, tracker, sinks, stats, stop=stopper.event, on_record=on_record, whole=stopper.deferred)
        bar.update(task, completed=stats.frames)


def limited(frames: Iterator[Any], n: int | None) -> Iterator[Any]:
    for i, item in enumerate(frames):
        if n is not None and i >= n:
            return
        yield item
