"""The opt-in per-thread accounting (``HCLT_TRACE``): off it hands out a clock that records
nothing; on, each pipeline thread counts its states once per item, and the loop's waits
for a full sink are put on that sink's account. Counts and structure only: durations
depend on the machine."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from hclt_cli.io import stage_trace
from hclt_cli.io.read_ahead import ReadAhead
from hclt_cli.io.sink_thread import SinkThread
from hclt_cli.io.sources import SourceFrame
from hclt_cli.loop.record import FrameRecord
from hclt_cli.pipeline import track_frames
from hclt_cli.run_stats import RunStats

FRAME = np.zeros((4, 4, 3), np.uint8)


class GatedSink:
    """Writes nothing; waits for ``gate`` before each write when one is given."""

    name = "video"
    frame_use = "required"

    def __init__(self, gate: threading.Event | None = None) -> None:
        self.gate = gate
        self.frames: list[int] = []

    def write(self, frame: np.ndarray, record: FrameRecord) -> None:
        if self.gate is not None:
            self.gate.wait(10)
        self.frames.append(record.frame)

    def close(self) -> None:
        """Nothing to close."""


@pytest.fixture
def tracing(monkeypatch):
    monkeypatch.setenv(stage_trace.ENV, "1")
    stage_trace.reset()
    yield
    stage_trace.reset()


def test_off_records_nothing(monkeypatch):
    monkeypatch.delenv(stage_trace.ENV, raising=False)
    clock = stage_trace.stage("anything")
    assert clock is stage_trace.OFF
    clock.enter("work")
    clock.finish()
    assert clock.entries == dict.fromkeys(stage_trace.STATES, 0)
    assert stage_trace.report() is None


def test_sink_thread_counts_one_work_state_per_write(tracing):
    inner = GatedSink()
    sink = SinkThread(inner, drop_frames=False)
    for i in range(7):
        sink.write(FRAME, FrameRecord(frame=i))
    sink.close()
    report = stage_trace.report()
    assert report is not None
    stage = report["stages"]["video sink"]
    assert stage["entries"] == {"in": 8, "work": 7, "out": 0}  # the 8th item is the close
    assert set(stage["seconds"]["work"]) == {"wall", "cpu", "runqueue"}
    assert "caller" not in stage  # the loop never waited: 7 frames, 8 slots


class SignallingSlots(threading.BoundedSemaphore):
    """Frame slots that say when a caller is about to wait for one, so that a test can
    open the gate only once the loop is waiting (no timer, whatever the host's load)."""

    def __init__(self, value: int, waiting: threading.Event) -> None:
        super().__init__(value)
        self.waiting = waiting

    def acquire(self, blocking: bool = True, timeout: float | None = None) -> bool:
        if blocking:
            self.waiting.set()
        return super().acquire(blocking) if timeout is None else super().acquire(blocking, timeout)


def test_the_loop_waiting_for_a_full_sink_goes_on_its_account(tracing):
    gate, waiting = threading.Event(), threading.Event()
    sink = SinkThread(GatedSink(gate), drop_frames=False, frame_slots=1)
    sink._slots = SignallingSlots(1, waiting)  # before any write: the sink's only slot
    sink.write(FRAME, FrameRecord(frame=0))  # its slot is held until the gate opens
    opener = threading.Thread(target=lambda: (waiting.wait(), gate.set()))
    opener.start()
    sink.write(FRAME, FrameRecord(frame=1))  # no slot free: waits until the opener saw it wait
    sink.close()
    opener.join()
    caller = stage_trace.report()["stages"]["video sink"]["caller"]  # type: ignore[index]
    assert caller["loop blocked on full slots"]["count"] == 1


def test_read_ahead_counts_each_decode_and_hand_over(tracing):
    with ReadAhead(iter(range(5)), depth=2) as items:
        assert list(items) == list(range(5))
    stage = stage_trace.report()["stages"]["read-ahead"]  # type: ignore[index]
    assert stage["entries"] == {"in": 0, "work": 6, "out": 5}  # the 6th next() ends the input


def test_track_loop_and_names(tracing):
    class Stepper:
        def step(self, image, index, timestamp):
            return FrameRecord(frame=index)

    frames = iter([SourceFrame(FRAME, i, i / 30) for i in range(1, 4)])
    sinks = [SinkThread(GatedSink(), drop_frames=False), SinkThread(GatedSink(), drop_frames=False)]
    loop = track_frames(frames, Stepper(), sinks, RunStats(), stop=threading.Event())  # type: ignore[arg-type]
    assert [record.frame for _, record in loop] == [1, 2, 3]
    for sink in sinks:
        sink.close()
    report = stage_trace.report()
    assert report is not None
    assert set(report["stages"]) == {"track loop", "video sink", "video sink#2"}  # a second one is numbered
    assert report["stages"]["track loop"]["entries"] == {"in": 4, "work": 3, "out": 3}
    assert report["other_threads"]["threads"] >= 0 and report["process_cpu_s"] >= 0
