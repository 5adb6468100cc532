"""The annotated video: H.264 in fragmented MP4 where PyAV provides it, OpenCV's MPEG-4
Part 2 otherwise, and a file that stays readable when the process is killed."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from hclt_cli.errors import OutputError
from hclt_cli.io import h264, video_sink
from hclt_cli.io.draw import draw_record
from hclt_cli.io.video_sink import AnnotatedVideoSink, resolve_codec
from hclt_cli.loop.record import FrameRecord


def frames(n: int, width: int, height: int) -> list[np.ndarray]:
    """A bright square moving on a smooth textured background (as camera images are)."""
    rng = np.random.default_rng(0)
    background = cv2.GaussianBlur(rng.integers(0, 255, (height, width, 3), dtype=np.uint8), (0, 0), 3)
    out = []
    for i in range(n):
        frame = background.copy()
        cv2.rectangle(frame, (5 + 2 * i, 10), (25 + 2 * i, 30), (255, 255, 255), -1)
        out.append(frame)
    return out


def decoded(path: Path) -> list[np.ndarray]:
    capture, out = cv2.VideoCapture(str(path)), []
    while (frame := capture.read()[1]) is not None:
        out.append(frame)
    return out


def record(i: int) -> FrameRecord:
    return FrameRecord(frame=i, x=5 + 2 * i, y=10, w=20, h=20, state="NORMAL", detector="FD")


def test_h264_is_the_default_where_pyav_has_it_and_plays_back(tmp_path):
    assert h264.available()  # the test extra installs PyAV
    sink = AnnotatedVideoSink(tmp_path / "v.mp4", 30.0)
    assert sink.codec == "h264"
    shots = frames(40, 160, 120)
    for i, frame in enumerate(shots):
        sink.write(frame, record(i))
    sink.close()
    back = decoded(tmp_path / "v.mp4")
    assert len(back) == 40 and back[0].shape == (120, 160, 3)
    # lossy, but the picture is the annotated frame
    expected = draw_record(shots[20], record(20))
    assert float(np.mean(np.abs(back[20].astype(int) - expected.astype(int)))) < 4


def test_odd_frame_sizes_are_padded_to_what_h264_needs(tmp_path):
    writer = h264.H264Writer(tmp_path / "odd.mp4", 25.0, 161, 121)
    for frame in frames(10, 161, 121):
        writer.write(frame)
    writer.close()
    back = decoded(tmp_path / "odd.mp4")
    assert len(back) == 10 and back[0].shape == (122, 162, 3)


def test_a_killed_run_keeps_all_but_the_last_quarter_second_of_video(tmp_path):
    """The file as it is on disk mid-run (the encoder never closed, as after SIGKILL)
    decodes up to its last fragment."""
    fps = 20.0
    writer = h264.H264Writer(tmp_path / "live.mp4", fps, 160, 120)
    for frame in frames(45, 160, 120):
        writer.write(frame)
    shutil.copy(tmp_path / "live.mp4", tmp_path / "killed.mp4")
    writer.close()
    kept = len(decoded(tmp_path / "killed.mp4"))
    assert 45 - h264.FRAGMENT_S * fps - 1 <= kept < 45


def test_mp4v_on_request_and_mjpeg_for_avi(tmp_path):
    assert resolve_codec("mp4v", tmp_path / "v.mp4") == "mp4v"
    assert resolve_codec("auto", tmp_path / "v.avi") == "mjpg"
    sink = AnnotatedVideoSink(tmp_path / "v.mp4", 30.0, "mp4v")
    for i, frame in enumerate(frames(5, 160, 120)):
        sink.write(frame, record(i))
    sink.close()
    assert len(decoded(tmp_path / "v.mp4")) == 5


def test_without_pyav_auto_falls_back_and_h264_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setattr(video_sink.h264, "available", lambda: False)
    assert resolve_codec("auto", tmp_path / "v.mp4") == "mp4v"
    with pytest.raises(OutputError, match=r"pip install 'hclt\[h264\]'"):
        resolve_codec("h264", tmp_path / "v.mp4")


def test_an_unwritable_video_path_is_a_one_line_output_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    sink = AnnotatedVideoSink(blocker / "v.mp4", 30.0)
    with pytest.raises(OutputError, match="cannot"):
        sink.write(frames(1, 160, 120)[0], record(0))
