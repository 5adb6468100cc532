"""Outputs off the tracking thread (sinks on threads of their own) and files decoded
ahead: nothing lost or reordered for file input, only images dropped (and counted) for
live input, errors raised where the loop sees them."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from hclt_cli.io.read_ahead import ReadAhead
from hclt_cli.io.sink_thread import SinkThread
from hclt_cli.loop.record import FrameRecord


class RecordingSink:
    """A sink that remembers what it was given, optionally slowly or until a gate opens."""

    def __init__(self, name: str = "video", frame_use: str = "required", delay_s: float = 0.0,
                 gate: threading.Event | None = None, fail_at: int | None = None) -> None:
        self.name, self.frame_use, self.delay_s, self.gate, self.fail_at = name, frame_use, delay_s, gate, fail_at
        self.got: list[tuple[int, bool]] = []
        self.closed = False

    def write(self, frame: np.ndarray, record: FrameRecord) -> None:
        self._take(record, frame is not None)

    def write_record(self, record: FrameRecord) -> None:
        self._take(record, False)

    def _take(self, record: FrameRecord, with_image: bool) -> None:
        if self.gate is not None:
            self.gate.wait(10)
        if self.fail_at is not None and record.frame == self.fail_at:
            raise OSError(28, "No space left on device")
        time.sleep(self.delay_s)
        self.got.append((record.frame, with_image))

    def close(self) -> None:
        self.closed = True


FRAME = np.zeros((4, 4, 3), np.uint8)


def feed(sink: SinkThread, n: int) -> None:
    for i in range(n):
        sink.write(FRAME, FrameRecord(frame=i))


@pytest.mark.parametrize("frame_use", ["required", "optional", "none"])
def test_file_input_writes_everything_in_order(frame_use):
    inner = RecordingSink(frame_use=frame_use, delay_s=0.001)
    sink = SinkThread(inner, drop_frames=False, frame_slots=2)
    feed(sink, 50)
    sink.close()
    assert [f for f, _ in inner.got] == list(range(50)) and inner.closed
    assert all(with_image == (frame_use != "none") for _, with_image in inner.got)
    assert sink.report()["written"] == 50 and sink.report()["images_dropped"] == 0


def test_live_input_drops_images_of_a_stalled_video_but_never_waits():
    gate = threading.Event()
    inner = RecordingSink(gate=gate)
    sink = SinkThread(inner, drop_frames=True, frame_slots=3)
    t0 = time.perf_counter()
    feed(sink, 20)
    assert time.perf_counter() - t0 < 1.0  # the stalled sink did not hold the loop up
    gate.set()
    sink.close()
    dropped = sink.report()["images_dropped"]
    assert dropped >= 16 and len(inner.got) == 20 - dropped  # a video frame dropped is not written
    assert [f for f, _ in inner.got] == sorted(f for f, _ in inner.got)


def test_live_input_keeps_every_record_of_a_sink_that_logs_without_images():
    gate = threading.Event()
    inner = RecordingSink("mcap", frame_use="optional", gate=gate)
    sink = SinkThread(inner, drop_frames=True, frame_slots=3)
    feed(sink, 20)
    gate.set()
    sink.close()
    assert [f for f, _ in inner.got] == list(range(20))  # every state message
    images = sum(with_image for _, with_image in inner.got)
    assert images == 20 - sink.report()["images_dropped"] and images >= 3


def test_a_sink_error_reaches_the_loop_once():
    inner = RecordingSink(fail_at=3)
    sink = SinkThread(inner, drop_frames=False)
    with pytest.raises(OSError, match="No space left"):
        feed(sink, 200)  # raised by a later write, on this thread
    sink.close()  # already raised: closing is quiet, and the sink is closed
    assert inner.closed and [f for f, _ in inner.got] == [0, 1, 2]


def test_a_sink_error_on_the_last_frames_is_raised_by_close():
    inner = RecordingSink(fail_at=4)
    sink = SinkThread(inner, drop_frames=False)
    feed(sink, 5)
    with pytest.raises(OSError):
        sink.close()
    assert inner.closed


def test_a_sink_that_cannot_log_without_images_is_refused():
    class VideoOnly:
        name, frame_use = "video", "optional"

        def write(self, frame, record): ...

        def close(self): ...

    with pytest.raises(TypeError, match="write_record"):
        SinkThread(VideoOnly(), drop_frames=True)  # type: ignore[arg-type]


def test_read_ahead_keeps_order_and_raises_where_the_source_failed():
    def frames():
        yield from range(5)
        raise ValueError("frame 5 is corrupt")

    got = []
    with ReadAhead(frames(), depth=2) as ahead, pytest.raises(ValueError, match="frame 5"):
        for item in ahead:
            got.append(item)
    assert got == list(range(5))


def test_closing_read_ahead_early_runs_the_sources_clean_up_on_its_thread():
    released = threading.Event()

    def frames():
        try:
            yield from range(1000)
        finally:
            released.set()

    ahead = ReadAhead(frames(), depth=2)
    assert next(ahead) == 0
    ahead.close()  # the reader was blocked on a full queue
    assert released.is_set()
    with pytest.raises(StopIteration):
        next(ahead)


def test_a_call_runs_on_the_sinks_thread_in_order_with_its_writes_and_not_after_close():
    inner = RecordingSink(frame_use="optional")
    sink = SinkThread(inner, drop_frames=False)
    ran_on: list[str] = []
    sink.write(FRAME, FrameRecord(frame=0))
    sink.call(lambda: (ran_on.append(threading.current_thread().name), inner.got.append((-1, False))))
    sink.write(FRAME, FrameRecord(frame=1))
    sink.close()
    assert [f for f, _ in inner.got] == [0, -1, 1] and ran_on == ["hclt-video-sink"]
    sink.call(lambda: inner.got.append((-2, False)))  # closed: dropped, and nothing waits for it
    assert [f for f, _ in inner.got] == [0, -1, 1]


def test_an_error_in_a_call_is_the_sinks_error():
    inner = RecordingSink()
    sink = SinkThread(inner, drop_frames=False)

    def fail() -> None:
        raise OSError(28, "No space left on device")

    sink.call(fail)
    with pytest.raises(OSError, match="No space"):
        sink.close()


def test_images_a_sink_dropped_further_on_count_among_its_threads():
    class Relaying(RecordingSink):
        def report(self) -> dict:
            return {"images_dropped": 3, "encoder": {"written": 7}}

    sink = SinkThread(Relaying(), drop_frames=True)
    feed(sink, 2)
    sink.close()
    report = sink.report()
    assert report["images_dropped"] == 3 + sink.images_dropped and report["encoder"] == {"written": 7}
