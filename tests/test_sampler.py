"""The sampler (paper §3.1, Stage 1): exact behaviour on a scripted live source, then
end-to-end on an MJPEG stream served over loopback HTTP as a stand-in camera.

The stream tests go through OpenCV's FFMPEG backend exactly as ``hclt track
http://…/stream.mjpg`` would: ``multipart/x-mixed-replace`` parts of JPEG frames made
from the project's sample clip, some blurred on purpose. They read it on a camera clock
of their own (``io_clocks``), so none sleeps and none depends on the machine's load.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from io_clocks import CameraClock
from mjpeg_server import MjpegServer, jpegs_of

from hclt_cli.errors import InputError
from hclt_cli.io.sampler import BlurGate, Sampler
from hclt_cli.io.sources import Source, SourceFrame, open_source
from hclt_cli.params import SamplerParams


def balanced(sampler: Sampler) -> None:
    c = sampler.counters
    assert c["received"] == c["sampled"] + c["dropped_rate"], c
    assert c["sampled"] == c["delivered"] + c["dropped_blur"] + c["dropped_late"] + sampler.queued, c


# -- a scripted live source -----------------------------------------------------------------


class ScriptedLive(Source):
    """A live source whose frames and capture times are given, delivered at once."""

    kind = "camera"
    live = True
    description = "scripted camera"
    fps = None
    frame_count = None

    def __init__(self, frames: list[SourceFrame], error: Exception | None = None,
                 hold_after_first: threading.Event | None = None) -> None:
        super().__init__()
        self._frames = frames
        self._error = error
        self._hold = hold_after_first
        """Set: the frames after the first wait for it."""
        self.exhausted = threading.Event()

    def frames(self) -> Iterator[SourceFrame]:
        for i, frame in enumerate(self._frames):
            if self._stop.is_set():
                self.end_reason = "stopped"
                return
            if i == 1 and self._hold is not None:
                assert self._hold.wait(5)
            self.counters["delivered"] += 1
            yield frame
        self.exhausted.set()
        if self._error is not None:
            raise self._error
        self.end_reason = "camera disconnected after 3 reconnection attempts"


SHARP = np.random.default_rng(1).integers(0, 255, (96, 128, 3), dtype=np.uint8)
BLURRED = np.full((96, 128, 3), 128, np.uint8)  # no detail at all: B_fft = 1


def scripted(n: int, fps: float = 30.0, step: int = 1, blurred: frozenset[int] = frozenset()) -> list[SourceFrame]:
    return [
        SourceFrame(BLURRED if i in blurred else SHARP, i, i / fps)
        for i in range(0, n * step, step)
    ]


def test_samples_at_the_fed_back_rate_plus_margin_evenly_spread():
    # f_C = 30, f_T = 10, Δf = 2: f_S = 12, so 40 % of the frames, one every 2.5.
    sampler = Sampler(ScriptedLive(scripted(101)), SamplerParams(queue_size=1000))
    sampler.report_tracking_rate(10.0)
    taken = [f.index for f in sampler.frames()]
    assert sampler.f_c == pytest.approx(30.0)
    assert sampler.f_s == pytest.approx(12.0)
    assert sampler.last is not None and sampler.last.f_s == pytest.approx(12.0)
    assert abs((len(taken) - 1) - 40) <= 1  # the first frame (no rate yet) + 40 % of 100
    assert set(np.diff(taken[2:])) == {2, 3}
    assert sampler.counters["dropped_rate"] == 101 - len(taken)
    assert sampler.end_reason == "camera disconnected after 3 reconnection attempts"
    balanced(sampler)


def test_passes_every_frame_until_a_rate_is_reported_and_never_more_than_the_camera():
    sampler = Sampler(ScriptedLive(scripted(50)), SamplerParams(queue_size=1000))
    assert len(list(sampler.frames())) == 50
    assert sampler.f_s is None
    fast = Sampler(ScriptedLive(scripted(50)), SamplerParams(queue_size=1000))
    fast.report_tracking_rate(500.0)  # f_T + Δf above f_C: f_S = f_C, every frame
    assert len(list(fast.frames())) == 50
    assert fast.f_s == pytest.approx(30.0)


def test_camera_rate_counts_the_frames_the_grabber_replaced():
    # Every other device frame was overwritten before the sampler saw it: the device
    # still runs at 30 fps, though the sampler receives 15.
    sampler = Sampler(ScriptedLive(scripted(40, step=2)), SamplerParams(queue_size=1000))
    list(sampler.frames())
    assert sampler.f_c == pytest.approx(30.0)


def test_blurred_frames_are_dropped_and_counted_sharp_ones_pass():
    blurred = frozenset(range(10, 40, 3))
    sampler = Sampler(ScriptedLive(scripted(60, blurred=blurred)), SamplerParams(queue_size=1000))
    taken = [f.index for f in sampler.frames()]
    assert taken == [i for i in range(60) if i not in blurred]
    assert sampler.counters["dropped_blur"] == len(blurred)
    assert sampler.last is not None and sampler.last.blur < 0.5
    assert sampler.last.blur_reference == pytest.approx(sampler.last.blur)  # one sharp image
    balanced(sampler)


def test_a_view_that_stays_plain_is_taken_after_a_window_of_drops_unless_below_the_ceiling():
    # The camera turns to a blank wall at frame 20 for good: B_fft jumps to 1.
    wall = frozenset(range(20, 50))
    window = SamplerParams().blur_window
    sampler = Sampler(ScriptedLive(scripted(50, blurred=wall)), SamplerParams(queue_size=1000))
    taken = [f.index for f in sampler.frames()]
    assert taken == list(range(20)) + list(range(20 + window, 50))
    assert sampler.counters["dropped_blur"] == window
    # An absolute ceiling below 1 drops such frames whatever the stream has seen.
    strict = SamplerParams(queue_size=1000, blur_threshold=0.9)
    ceiling = Sampler(ScriptedLive(scripted(50, blurred=wall)), strict)
    assert [f.index for f in ceiling.frames()] == list(range(20))
    assert ceiling.counters["dropped_blur"] == 30


def test_blur_gate_judges_against_the_median_of_kept_frames():
    gate = BlurGate(SamplerParams())  # ratio 1.2, window 9, warm-up 5
    assert SamplerParams().blur_warmup == 5 and SamplerParams().blur_window == 9
    # Warm-up: nothing is dropped by the ratio until 5 frames are kept.
    assert [gate.admit(b) for b in (0.30, 0.80, 0.31, 0.29)] == [True] * 4
    assert gate.reference is None
    assert gate.admit(0.30) and gate.reference == pytest.approx(0.30)
    assert not gate.admit(0.37) and gate.admit(0.35)  # 0.37 > 1.2 × 0.30 ≥ 0.35
    # A burst shorter than the window does not move the median: its frames never enter.
    before = gate.reference
    assert [gate.admit(0.6) for _ in range(8)] == [False] * 8
    assert gate.reference == before == pytest.approx(0.305)
    assert gate.admit(0.30) and not gate.admit(0.6) and gate.admit(0.31)
    # A change that lasts the whole window is adopted: the view has changed.
    assert [gate.admit(0.5) for _ in range(9)] == [False] * 9
    assert gate.reference == pytest.approx(0.5)
    assert gate.admit(0.55) and gate.admit(0.30)  # and sharper frames always pass
    # The absolute ceiling drops without touching the window or the run of drops.
    ceiling = BlurGate(SamplerParams(blur_threshold=0.7))
    assert not ceiling.admit(0.8) and ceiling.reference is None
    assert [ceiling.admit(b) for b in (0.3,) * 5] == [True] * 5
    assert [ceiling.admit(b) for b in (0.45,) * 8 + (0.9,) + (0.45,)] == [False] * 10
    assert ceiling.reference == pytest.approx(0.45)  # 9 ratio drops in a row, 0.9 aside


def test_a_full_queue_drops_the_oldest_frame():
    # the rest of the stream waits until the consumer has its first frame: on a busy host
    # its first pop could otherwise come after the whole stream, and take frame 98
    release = threading.Event()
    source = ScriptedLive(scripted(100), hold_after_first=release)
    sampler = Sampler(source, SamplerParams(queue_size=2))
    frames = sampler.frames()
    first = next(frames)
    release.set()
    assert source.exhausted.wait(5)  # the sampler has taken every frame
    rest = [f.index for f in frames]
    assert rest == [98, 99]
    assert sampler.counters["dropped_late"] == 100 - 1 - 2
    assert first.index == 0
    balanced(sampler)


def test_frames_lost_while_the_tracker_starts_do_not_count_against_keeping_up():
    # all 99 frames after the first arrive while the "tracker" is still loading: 97 are
    # lost to the start (the rest wait until the consumer has the first, as above)
    held = threading.Event()
    source = ScriptedLive(scripted(100), hold_after_first=held)
    sampler = Sampler(source, SamplerParams(queue_size=2))
    frames = sampler.frames()
    next(frames)
    held.set()
    assert source.exhausted.wait(5)
    sampler.tracking_started()
    assert [f.index for f in frames] == [98, 99]
    report = sampler.report()
    assert report["lost_at_start"] == 97 and report["kept_up"] is True
    sampler.close()
    # the same stream held after its first frame until the loop is tracking: the losses
    # are now the tracker's
    release = threading.Event()
    source = ScriptedLive(scripted(100), hold_after_first=release)
    sampler = Sampler(source, SamplerParams(queue_size=2))
    frames = sampler.frames()
    next(frames)
    sampler.tracking_started()
    release.set()
    assert source.exhausted.wait(5)
    assert [f.index for f in frames] == [98, 99]
    report = sampler.report()
    assert report["lost_at_start"] == 0 and report["dropped_late"] == 97 and report["kept_up"] is False
    sampler.close()


def test_stop_ends_the_frames_and_errors_of_the_source_reach_the_consumer():
    sampler = Sampler(ScriptedLive(scripted(1000)), SamplerParams(queue_size=1000))
    for frame in sampler.frames():
        if frame.index == 5:
            sampler.stop()
    assert sampler.end_reason == "stopped"
    sampler.close()

    broken = Sampler(ScriptedLive(scripted(5), error=InputError("mixed sizes")), SamplerParams())
    with pytest.raises(InputError, match="mixed sizes"):
        list(broken.frames())


def test_a_file_source_must_be_replayed_in_real_time_first(sample_dir: Path):
    with open_source(str(sample_dir / "synthetic" / "clip.mp4")) as source:
        with pytest.raises(ValueError, match="RealtimeReplay"):
            Sampler(source)


# -- an MJPEG camera over loopback HTTP -----------------------------------------------------


@pytest.fixture(scope="module")
def clip_frames(sample_dir: Path) -> list[np.ndarray]:
    """The first 100 frames of the sample clip (its occluding bar and camera shake come
    later: from frame 72 the bar covers much of the view and lowers its detail, from 109
    the frames are motion-blurred)."""
    capture = cv2.VideoCapture(str(sample_dir / "synthetic" / "clip.mp4"))
    frames = []
    while len(frames) < 100:
        ok, frame = capture.read()
        assert ok, "the sample clip has fewer than 100 frames"
        frames.append(frame)
    capture.release()
    return frames


def test_mjpeg_stream_is_sampled_blur_filtered_and_ends_cleanly(clip_frames):
    blurred = frozenset(range(25, 33)) | frozenset(range(50, 58))
    frames = [cv2.GaussianBlur(f, (0, 0), 3) if i in blurred else f for i, f in enumerate(clip_frames[:70])]
    jpegs = jpegs_of(frames)
    params = SamplerParams(reconnect_attempts=2, reconnect_delay_s=0.05)
    # What the stream holds, as the sampler will measure it: the default gate, shown
    # every frame, drops exactly the blurred ones.
    gate = BlurGate(params)
    decoded = [cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR) for j in jpegs]
    kept = [gate.admit(gate.measure(image)) for image in decoded]
    assert [i for i, k in enumerate(kept) if not k] == sorted(blurred)

    server = MjpegServer(jpegs)
    source = open_source(server.url, params=params, clock=CameraClock(60.0))
    assert source.kind == "stream" and source.live
    delivered: list[tuple[int, float]] = []
    with Sampler(source, params) as sampler:
        for frame in sampler.frames():
            assert sampler.last is not None
            delivered.append((frame.index, sampler.last.blur, sampler.last.blur_reference))
            sampler.report_tracking_rate(15.0)  # a tracker at 15 fps, below the camera's 60
        balanced(sampler)
        c = sampler.counters
        assert sampler.end_reason == "stream ended after 2 reconnection attempts"
        assert source.counters["reconnects"] == 2
        assert c["received"] == source.counters["delivered"] > 0
        assert source.counters["grabbed"] == len(jpegs)
        assert c["dropped_rate"] > 0  # f_S = 17 on a 60 fps camera
        assert c["dropped_blur"] > 0
        assert c["delivered"] == len(delivered) > 5
        assert sampler.f_c == pytest.approx(60.0)
        assert sampler.f_s == pytest.approx(17.0)
        report = sampler.report()
        assert report["reconnects"] == 2 and report["grabbed"] == len(jpegs)
        assert report["dropped_blur"] == c["dropped_blur"] and report["f_s"] == pytest.approx(17.0)
    assert all(index not in blurred for index, _, _ in delivered), delivered
    assert all(ref is None or b <= params.blur_ratio * ref for _, b, ref in delivered)
    assert all(ref is not None for index, _, ref in delivered if index >= 25)  # warmed up
    indices = [index for index, _, _ in delivered]
    assert indices == sorted(indices) and len(set(indices)) == len(indices)


def test_a_stream_hands_on_frames_read_after_it_starts_not_the_one_read_when_it_opened(clip_frames):
    """Opening reads a frame to check the device; the caller then builds its tracker
    (about a second) before it streams. The track must start on a frame read since, not
    on that one: it is counted as replaced."""
    server = MjpegServer(jpegs_of(clip_frames[:40]))
    try:
        with open_source(server.url, params=SamplerParams(reconnect_attempts=0), clock=CameraClock(60.0)) as source:
            first = next(source.frames())
            assert first.index >= 1 and first.timestamp > 0.0  # the opening frame's stamp: the clock's first
            assert source.counters["grabbed"] >= 2 and source.counters["overwritten"] >= 1
    finally:
        server.close()


def test_a_dropped_connection_is_reopened_and_the_stream_carries_on(clip_frames):
    jpegs = jpegs_of(clip_frames[:40])
    server = MjpegServer(jpegs, drop_after=15)
    params = SamplerParams(reconnect_attempts=2, reconnect_delay_s=0.05)
    with open_source(server.url, params=params, clock=CameraClock(80.0)) as source:
        indices = [f.index for f in source.frames()]
    assert server.connections == 2
    assert source.counters["grabbed"] == 40
    assert indices == sorted(indices) and indices[-1] == 39
    assert source.counters["reconnects"] == 3  # one that worked, two refused at the end
    assert source.end_reason == "stream ended after 2 reconnection attempts"


def test_a_stream_that_cannot_be_opened_is_an_input_error():
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(InputError, match="cannot open stream"):
        open_source(f"http://127.0.0.1:{port}/stream.mjpg")
