"""The live view: a plain WebSocket client speaking Foxglove's protocol subscribes to a
running hclt and gets the MCAP log's messages, one per tracked frame; a viewer that stops
reading never holds the run up."""

from __future__ import annotations

import base64
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_viewer import Viewer

from hclt_cli.errors import InputError
from hclt_cli.eval.datasets import load_sequence
from hclt_cli.hosts import is_loopback
from hclt_cli.io import live_view
from hclt_cli.io.address import parse_address
from hclt_cli.io.live_view import LiveView
from hclt_cli.io.mcap_log import ANNOTATIONS_TOPIC, IMAGE_TOPIC, STATE_TOPIC, encode_message, frame_messages
from hclt_cli.loop.record import FrameRecord


@pytest.mark.parametrize("text, expected", [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)),
                                            ("[::1]:0", ("::1", 0)), ("localhost:1", ("localhost", 1))])
def test_addresses(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["", "abc", "127.0.0.1:", "1:70000", ":5"])
def test_bad_addresses_are_one_line_errors(text):
    with pytest.raises(InputError, match="--live expects"):
        parse_address(text)


def test_only_loopback_is_loopback():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("camera.local")


def test_a_subscribed_viewer_gets_the_mcap_logs_messages_and_nobody_watching_costs_nothing():
    view = LiveView("127.0.0.1", 0)
    frame = np.full((48, 64, 3), 90, np.uint8)
    try:
        view.write(frame, FrameRecord(frame=0, x=1, y=2, w=10, h=10))
        assert view.sent == 0  # no client: no message was even built
        viewer = Viewer(view.url, (STATE_TOPIC, ANNOTATIONS_TOPIC, IMAGE_TOPIC))
        deadline = time.monotonic() + 10
        while len(view.watched_topics()) < 3 and time.monotonic() < deadline:  # the subscriptions arrive
            time.sleep(0.01)
        reader = threading.Thread(target=viewer.read_until_closed, kwargs={"timeout_s": 20})
        reader.start()
        records = [FrameRecord(frame=i, timestamp=i / 30, x=1 + i, y=2, w=10, h=10, state="NORMAL") for i in (1, 2)]
        for record in records:
            view.write(frame, record)
            time.sleep(1.0 / live_view.IMAGE_FPS)
        view.write_record(FrameRecord(frame=3, timestamp=0.1, state="LOST"))  # its image dropped
        # What is still on its way when the server closes may be dropped: wait for it here.
        deadline = time.monotonic() + 10
        while len(viewer.received) < 3 + 3 + 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        view.close()
    reader.join(timeout=30)
    viewer.close()
    assert [m["frame"] for m in viewer.payloads(STATE_TOPIC)] == [1, 2, 3]
    assert len(viewer.payloads(IMAGE_TOPIC)) == 2 and len(viewer.payloads(ANNOTATIONS_TOPIC)) == 3
    first = frame_messages(records[0], (), None)
    state = next(p for t, _, p in viewer.received if t == STATE_TOPIC)
    assert state == encode_message(first.state)  # byte for byte what the MCAP log holds
    assert next(lt for t, lt, _ in viewer.received if t == STATE_TOPIC) == first.log_time


def test_with_video_a_viewer_gets_the_h264_stream_from_a_keyframe_on():
    """``video=True``: the image topic is ``foxglove.CompressedVideo``; the access units
    before the first keyframe a viewer could decode on are not sent, every one after is,
    and the record's frame gets no JPEG."""
    import av

    from hclt_cli.io.h264 import EncoderSettings, H264Encoder

    view = LiveView("127.0.0.1", 0, video=True)
    encoder = H264Encoder(30.0, 64, 48, EncoderSettings(tune="zerolatency"))
    frames = [np.full((48, 64, 3), 10 * i, np.uint8) for i in range(20)]
    units = [unit for i, frame in enumerate(frames) for unit in encoder.encode(frame, i / 30)]
    units += encoder.close()
    try:
        assert not view.wants_video()
        viewer = Viewer(view.url, (IMAGE_TOPIC, STATE_TOPIC))
        deadline = time.monotonic() + 10
        while not view.wants_video() and time.monotonic() < deadline:
            time.sleep(0.01)
        reader = threading.Thread(target=viewer.read_until_closed, kwargs={"timeout_s": 20})
        reader.start()
        view.write(frames[0], FrameRecord(frame=0, x=1, y=2, w=10, h=10))
        for unit in units[3:]:  # joins mid-GOP: frames 3..14 are P-frames, 15 a keyframe
            view.write_video(unit)
        deadline = time.monotonic() + 10
        while len(viewer.received) < 1 + 5 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        view.close()
    reader.join(timeout=30)
    viewer.close()
    images = viewer.payloads(IMAGE_TOPIC)
    assert len(images) == 5 and all(m["format"] == "h264" for m in images)  # frames 15..19
    assert [lt for t, lt, _ in viewer.received if t == IMAGE_TOPIC][0] == round(15 / 30 * 1e9)
    decoder = av.CodecContext.create("h264", "r")
    assert [len(decoder.decode(av.Packet(base64.b64decode(m["data"])))) for m in images] == [1] * 5


@pytest.mark.slow
def test_hclt_track_serves_every_frame_live_and_a_stalled_viewer_does_not_hold_it_up(tmp_path, data_root,
                                                                                     model_dir):
    seq = load_sequence(data_root / "vot" / "yamaha", dataset="vot")
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "track", str(seq.path), "--init-from",
                             str(seq.path / "groundtruth.txt"), "--out", str(out), "--model-dir", str(model_dir),
                             "--live", "127.0.0.1:0", "--no-video", "--max-frames", "300", "--rd", "vittrack"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COLUMNS": "200"})
    assert proc.stderr is not None
    url = None
    for line in proc.stderr:
        if line.startswith("live view: "):
            url = line.split()[2]
            break
    assert url is not None, "hclt track never announced its live view"
    stderr_rest: list[str] = []
    drain = threading.Thread(target=lambda: stderr_rest.extend(proc.stderr), daemon=True)  # type: ignore[arg-type]
    drain.start()
    stalled = Viewer(url, (IMAGE_TOPIC, STATE_TOPIC))  # subscribes, then never reads
    viewer = Viewer(url, (STATE_TOPIC, IMAGE_TOPIC, ANNOTATIONS_TOPIC))
    viewer.read_until_closed()  # until the run's end closes the live view
    # The stalled viewer does not hold the exit up: when the server's stop waited for it,
    # the exit came 45 s after the close; the stop gives it one second now. A timeout on
    # the wait, not a bound on how fast the run went, which the machine's load decides.
    try:
        assert proc.wait(timeout=30) == 0, "".join(stderr_rest)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("hclt track did not exit within 30 s of closing its live view")
    viewer.close()
    stalled.close()
    rows = (out / "track.csv").read_text().splitlines()[1:]
    frames = [m["frame"] for m in viewer.payloads(STATE_TOPIC)]
    assert len(frames) > 100 and frames == list(range(frames[0], len(rows)))  # every frame since it subscribed
    assert len(viewer.payloads(ANNOTATIONS_TOPIC)) == len(frames)
    report = json.loads(Path(out / "report.json").read_text())
    live = report["sinks"]["live"]
    assert live["written"] == len(rows)  # the sink took every record
    images = viewer.payloads(IMAGE_TOPIC)
    # The MCAP log wants the H.264 stream, so every frame is encoded and each access unit
    # goes out as the video sink's thread gets to it: later than its frame's state, and
    # on a busy host far enough behind that units of frames from before the state
    # subscription still arrive. So at most one unit per frame of the run.
    assert 1 <= len(images) <= len(rows)


def test_a_port_in_use_is_a_one_line_output_error():
    import socket

    from hclt_cli.errors import OutputError

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(OutputError, match=f"--live 127.0.0.1:{port}: cannot serve there: .*in use"):
            LiveView("127.0.0.1", port)
