"""A run's outputs, opened together: the CSV, the annotated video, the MCAP log and the
live view, each on its own thread unless asked otherwise (:mod:`hclt_cli.io.sink_thread`).
``hclt track``, ``hclt profile`` and the library's :func:`hclt_cli.api.track` write
through here, so their files are the same."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from pathlib import Path

from hclt_cli.errors import InputError
from hclt_cli.io.csv_log import CsvRecordWriter, TargetsCsvWriter
from hclt_cli.io.earlier_files import EarlierFiles
from hclt_cli.io.h264 import EncoderSettings
from hclt_cli.io.mcap_images import McapImages
from hclt_cli.io.path_guard import Named, same_file
from hclt_cli.io.sink import Sink
from hclt_cli.io.sink_thread import SinkThread
from hclt_cli.io.video_sink import AnnotatedVideoSink, TargetsVideoSink, VideoOnThread
from hclt_cli.params import HCLTParams


def open_outputs(out: Path, fps: float | None, no_video: bool, mcap_path: Path | None, images: McapImages,
                 params: HCLTParams, profile: str, source: str, *, threads: bool = False,
                 drop_frames: bool = False, video_codec: str = "auto",
                 live: tuple[str, int] | None = None, several: bool = False) -> tuple[list[Sink], EarlierFiles]:
    """The run's outputs in ``out``, all opened or none, and the files of before they
    replace, set aside (:mod:`hclt_cli.io.earlier_files`): the caller discards them once
    the run has really started, or puts them back if it fails before. A sink that cannot
    be opened (a live port taken, a folder where the MCAP log should go) removes the files
    the others had created, and ``out`` if it made it, and puts back every file that was
    there before: a failed start loses nothing. The default video and MCAP files a
    previous run left in ``out`` are set aside too when this run does not write them, so
    the folder never mixes two runs.

    ``threads`` puts each sink on its own thread (:mod:`hclt_cli.io.sink_thread`), and the
    video's H.264 encoder on one more, behind its drawing;
    ``drop_frames`` (live input) lets a sink that cannot keep up drop images rather than
    hold up the loop. ``video_codec`` is ``--video-codec``
    (:data:`~hclt_cli.io.video_sink.VIDEO_CODECS`); ``live`` (host, port) adds the live
    view (:mod:`hclt_cli.io.live_view`), always on a thread of its own that drops images
    when it falls behind, whatever ``threads`` says: a viewer must never hold the loop up.

    ``images`` (:mod:`hclt_cli.io.mcap_images`) says how the MCAP log and the live view
    carry images. With ``video`` the annotated video sink draws and encodes each frame once
    and hands the H.264 stream to both; it runs without an MP4 under ``--no-video`` (and
    then, with only a live view to feed, on a dropping thread of its own, encoding only
    while someone watches and at most :data:`~hclt_cli.io.live_view.IMAGE_FPS` frames a
    second). x264's threads are sized to the cores the tracker leaves
    (:func:`~hclt_cli.io.h264.encoder_threads`), with ``zerolatency`` for live input.

    ``several`` opens the sinks of a multi-target run (one target or more), which take
    :class:`~hclt_cli.loop.targets.FrameTargets`: a ``target`` column in the CSV, each
    target in its colour in the video (and so in the H.264 stream the MCAP log carries),
    one annotation per target in the MCAP log. The live view follows one target."""
    if several and live is not None:
        raise InputError("--live follows one target; track several without it (the MCAP log has them all)")
    written, removed = output_files(out, no_video, mcap_path)
    earlier = EarlierFiles.set_aside(path for _, path in (*written, *removed))
    new_folder = not out.exists()
    opened: list[tuple[Sink, Path | None]] = []
    jpegs = None
    settings = EncoderSettings.for_run(live=drop_frames, cores=os.cpu_count() or 1,
                                       tracker_threads=params.runtime.intra_op_threads)
    video_only_live = images.video and no_video and mcap_path is None and live is not None
    try:
        csv = TargetsCsvWriter(out / "track.csv") if several else CsvRecordWriter(out / "track.csv")
        opened.append((csv, out / "track.csv"))
        video = None
        if not no_video or (images.video and (mcap_path is not None or live is not None)):
            max_fps: float | None = None
            if video_only_live:
                from hclt_cli.io.live_view import IMAGE_FPS

                max_fps = IMAGE_FPS
            video_sink = TargetsVideoSink if several else AnnotatedVideoSink
            video = video_sink(None if no_video else out / "track.mp4", fps or 30.0, video_codec, settings,
                               max_fps=max_fps, encode_thread=threads, drop_frames=drop_frames)
            if not video_only_live:
                opened.append((video, video.path))
        if mcap_path is not None and live is not None and images.kind == "jpeg":
            from hclt_cli.io.jpeg import JpegOnce

            jpegs = JpegOnce()  # the two send the same JPEG: encode it once
        if mcap_path is not None:
            from hclt_cli.io.mcap_log import McapSink, McapTargetsSink

            mcap_sink = McapTargetsSink if several else McapSink
            mcap = mcap_sink(mcap_path, params=params, profile=profile, source=source, image_every=images.jpeg_every,
                             jpegs=jpegs, video=images.video)
            opened.append((mcap, mcap_path))
            if images.video and video is not None:
                video.consumers.append(mcap)
        if threads:
            threaded = {id(sink): SinkThread(sink, drop_frames=drop_frames) for sink, _ in opened}
            opened = [(threaded[id(sink)], created) for sink, created in opened]
            if video is not None:  # the MCAP log writes the stream on its own thread
                video.consumers[:] = [VideoOnThread(c, threaded[id(c)]) if id(c) in threaded else c
                                      for c in video.consumers]
        if live is not None:
            from hclt_cli.io.live_view import LiveView

            view = LiveView(*live, jpegs=jpegs, video=images.video)
            if video is not None and images.video:
                video.consumers.append(view)
            if video is not None and video_only_live:  # a viewer must never hold the loop up
                opened.append((SinkThread(video, drop_frames=True), None))
            opened.append((SinkThread(view, drop_frames=True), None))
    except BaseException:
        for sink, created in opened:
            sink.close()
            if created is not None:
                created.unlink(missing_ok=True)
        if new_folder:
            with contextlib.suppress(OSError):  # not empty: something else wrote there meanwhile
                out.rmdir()
        earlier.restore()
        raise
    return [sink for sink, _ in opened], earlier


def output_files(out: Path, no_video: bool, mcap_path: Path | None) -> tuple[list[Named], list[Named]]:
    """``(written, removed)``: the files :func:`open_outputs` writes in ``out`` (and the
    MCAP log wherever ``mcap_path`` puts it), and those of an earlier run it removes, each
    named for a message (:func:`hclt_cli.io.path_guard.refuse_collisions` checks them)."""
    written: list[Named] = [("the CSV", out / "track.csv")]
    removed: list[Named] = []
    (removed if no_video else written).append(("the video", out / "track.mp4"))
    if mcap_path is not None:
        written.append(("the MCAP log", mcap_path))
    if mcap_path is None or not same_file(mcap_path, out / "track.mcap"):
        removed.append(("an earlier run's MCAP log", out / "track.mcap"))
    return written, removed


def close_all(sinks: Sequence[Sink]) -> BaseException | None:
    """Close every sink (each writes what it still has queued), whatever the others do;
    return the first error, for the caller to raise once it has recorded the end."""
    first: BaseException | None = None
    for sink in sinks:
        try:
            sink.close()
        except Exception as err:
            first = first or err
    return first
