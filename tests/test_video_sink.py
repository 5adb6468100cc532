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
from hclt_cli.io.draw import draw_record, draw_targets
from hclt_cli.io.h264 import AccessUnit, EncoderSettings
from hclt_cli.io.video_sink import AnnotatedVideoSink, TargetsVideoSink, resolve_codec
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets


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
    encoder = h264.H264Encoder(25.0, 161, 121, EncoderSettings(), tmp_path / "odd.mp4")
    for i, frame in enumerate(frames(10, 161, 121)):
        encoder.encode(frame, i / 25)
    encoder.close()
    back = decoded(tmp_path / "odd.mp4")
    assert len(back) == 10 and back[0].shape == (122, 162, 3)


def test_a_killed_run_keeps_all_but_the_last_quarter_second_of_video(tmp_path):
    """The file as it is on disk mid-run (the encoder never closed, as after SIGKILL)
    decodes up to its last fragment."""
    fps = 20.0
    encoder = h264.H264Encoder(fps, 160, 120, EncoderSettings(), tmp_path / "live.mp4")
    for i, frame in enumerate(frames(45, 160, 120)):
        encoder.encode(frame, i / fps)
    shutil.copy(tmp_path / "live.mp4", tmp_path / "killed.mp4")
    encoder.close()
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


# -- the H.264 stream for the MCAP log and the live view ----------------------------------


def nal_types(data: bytes) -> list[int]:
    """The NAL unit types of an Annex B byte string."""
    types, start = [], 0
    while (found := data.find(b"\x00\x00\x01", start)) >= 0:
        types.append(data[found + 3] & 0x1F)
        start = found + 3
    return types


def decode_units(units: list[AccessUnit]) -> list[np.ndarray]:
    """Each unit decoded on its own as Foxglove's player takes it: one packet, one picture."""
    import av

    decoder = av.CodecContext.create("h264", "r")
    pictures = []
    for unit in units:
        got = decoder.decode(av.Packet(unit.data))
        assert len(got) == 1  # exactly one picture per message, none held back (no B-frames)
        pictures.append(got[0].to_ndarray(format="bgr24"))
    assert decoder.decode(None) == []
    return pictures


class Collect:
    """A consumer that keeps what it is handed."""

    def __init__(self, wanting: bool = True) -> None:
        self.units: list[AccessUnit] = []
        self.wanting = wanting

    def wants_video(self) -> bool:
        return self.wanting

    def write_video(self, unit: AccessUnit) -> None:
        self.units.append(unit)


@pytest.mark.parametrize("mp4", [True, False])
def test_consumers_get_the_annotated_stream_in_annex_b_with_sps_on_every_keyframe(tmp_path, mp4):
    """With an MP4 the consumers get its own packets (one encode), without one the sink
    encodes for them alone; either way each unit is Annex B, a keyframe carries SPS and
    PPS (Foxglove starts decoding there), keyframes come every half second of frame time,
    and the pictures are the annotated frames."""
    fps = 20.0
    sink = AnnotatedVideoSink(tmp_path / "v.mp4" if mp4 else None, fps)
    collect = Collect()
    sink.consumers.append(collect)
    shots = frames(45, 160, 120)
    for i, frame in enumerate(shots):
        sink.write(frame, FrameRecord(frame=i, timestamp=3.0 + i / fps, x=5 + 2 * i, y=10, w=20, h=20,
                                      state="NORMAL", detector="FD"))
    sink.close()
    units = collect.units
    assert len(units) == 45 and [u.seconds for u in units] == [3.0 + i / fps for i in range(45)]
    assert all(u.data.startswith((b"\x00\x00\x00\x01", b"\x00\x00\x01")) for u in units)
    keys = [i for i, u in enumerate(units) if u.keyframe]
    assert keys == list(range(0, 45, round(h264.KEYFRAME_S * fps)))
    assert all({7, 8, 5} <= set(nal_types(units[i].data)) for i in keys)
    assert not any(7 in nal_types(u.data) for u in units if not u.keyframe)
    pictures = decode_units(units)
    expected = draw_record(shots[30], FrameRecord(frame=30, x=65, y=10, w=20, h=20, state="NORMAL", detector="FD"))
    assert float(np.mean(np.abs(pictures[30].astype(int) - expected.astype(int)))) < 4
    if mp4:
        assert (tmp_path / "v.mp4").exists() and len(decoded(tmp_path / "v.mp4")) == 45
        assert sink.name == "video"
    else:
        assert not (tmp_path / "v.mp4").exists() and sink.name == "h264"


def test_keyframes_follow_frame_time_so_a_live_run_that_drops_frames_keeps_the_spacing(tmp_path):
    """Frames 0.2 s apart (a slow camera, or frames the sink dropped): a keyframe every
    third frame, the first one at or past half a second."""
    encoder = h264.H264Encoder(30.0, 160, 120, EncoderSettings(tune=h264.LIVE_TUNE))
    units = []
    for i, frame in enumerate(frames(10, 160, 120)):
        units += encoder.encode(frame, i * 0.2)
    units += encoder.close()
    assert [i for i, u in enumerate(units) if u.keyframe] == [0, 3, 6, 9]


def test_a_live_only_stream_is_encoded_only_while_someone_watches(tmp_path):
    """No MP4, and the one consumer a live view with nobody subscribed: nothing is drawn or
    encoded; once a viewer subscribes, the first unit it gets is a keyframe."""
    sink = AnnotatedVideoSink(None, 30.0)
    viewer = Collect(wanting=False)
    sink.consumers.append(viewer)
    shots = frames(12, 160, 120)
    for i in range(6):
        sink.write(shots[i], record(i))
    assert viewer.units == [] and sink.frames == 0
    viewer.wanting = True
    for i in range(6, 12):
        sink.write(shots[i], record(i))
    sink.close()
    assert len(viewer.units) == 6 and viewer.units[0].keyframe
    assert len(decode_units(viewer.units)) == 6


def test_encoder_threads_are_the_cores_the_tracker_and_decoder_leave():
    assert h264.encoder_threads(2, 1) == 1  # this 2-core host at the pc profile
    assert h264.encoder_threads(4, 1) == 2
    assert h264.encoder_threads(8, 2) == h264.MAX_THREADS
    assert h264.encoder_threads(1, 2) == 1
    files = EncoderSettings.for_run(live=False, cores=8, tracker_threads=1)
    live = EncoderSettings.for_run(live=True, cores=8, tracker_threads=1)
    assert files.tune is None and live.tune == "zerolatency" and files.preset == live.preset == "ultrafast"


def test_a_stream_for_a_live_view_alone_is_encoded_at_most_max_fps(monkeypatch):
    """A file tracked faster than a viewer needs: with no MP4 behind the stream, frames
    come closer than ``1 / max_fps`` apart on the clock are not encoded at all."""
    now = [0.0]
    monkeypatch.setattr(video_sink.time, "monotonic", lambda: now[0])
    sink = AnnotatedVideoSink(None, 30.0, max_fps=10.0)
    viewer = Collect()
    sink.consumers.append(viewer)
    for i, frame in enumerate(frames(9, 160, 120)):
        now[0] = i * 0.05  # 20 frames a second
        sink.write(frame, record(i))
    sink.close()
    assert len(viewer.units) == 5 and sink.frames == 5
    assert len(decode_units(viewer.units)) == 5


def two_targets(i: int, fps: float) -> FrameTargets:
    one = FrameRecord(frame=i, timestamp=i / fps, x=5 + 2 * i, y=10, w=20, h=20, state="NORMAL", detector="FD")
    two = FrameRecord(frame=i, timestamp=i / fps, x=100, y=60, w=40, h=40, state="NORMAL", detector="RD")
    return FrameTargets((one, two), 1.0)


@pytest.mark.parametrize("mp4", [True, False])
def test_several_targets_are_drawn_into_the_one_encode_each_in_its_colour(tmp_path, mp4):
    """A multi-target run's video sink draws every target (its colour, its number) into
    the frame it encodes once: the stream its consumers (the MCAP log) get is those
    pictures at the frames' times, and the MP4 holds the same pictures."""
    fps = 20.0
    sink = TargetsVideoSink(tmp_path / "v.mp4" if mp4 else None, fps)
    collect = Collect()
    sink.consumers.append(collect)
    shots = frames(12, 160, 120)
    for i, frame in enumerate(shots):
        sink.write(frame, two_targets(i, fps))
    sink.close()
    assert [u.seconds for u in collect.units] == [i / fps for i in range(12)]
    pictures = decode_units(collect.units)
    records = two_targets(9, fps).records

    def diff(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.mean(np.abs(a.astype(int) - b.astype(int))))

    both, first_only = draw_targets(shots[9], records), draw_targets(shots[9], records[:1])
    around_two = (slice(45, 110), slice(90, 150))  # target 2's box and label
    assert diff(pictures[9], both) < 4
    assert diff(pictures[9][around_two], both[around_two]) < diff(pictures[9][around_two], first_only[around_two]) / 3
    if mp4:
        from_file = decoded(tmp_path / "v.mp4")
        assert len(from_file) == 12 and diff(from_file[9], pictures[9]) < 1  # one encode: the same pictures


# -- the encoder on a thread of its own ----------------------------------------------------


class RecordingThread:
    """A consumer's sink thread stand-in: runs each call when told, and says from where."""

    def __init__(self) -> None:
        self.calls: list = []

    def call(self, fn) -> None:
        self.calls.append(fn)


def test_the_encoder_on_its_own_thread_writes_the_same_mp4_and_stream_as_inline(tmp_path):
    """Drawing on the caller's thread and x264 on another changes where the work runs,
    not what comes out: the MP4 bytes and the consumers' access units are those of the
    inline encoder, and the encoder thread's counters are in the sink's report."""
    fps = 20.0
    shots = frames(30, 160, 120)
    outputs = {}
    for threaded in (False, True):
        sink = AnnotatedVideoSink(tmp_path / f"{threaded}.mp4", fps, encode_thread=threaded)
        collect = Collect()
        sink.consumers.append(collect)
        for i, frame in enumerate(shots):
            sink.write(frame, FrameRecord(frame=i, timestamp=i / fps, x=5 + 2 * i, y=10, w=20, h=20,
                                          state="NORMAL", detector="FD"))
        report = sink.report()
        sink.close()
        outputs[threaded] = ((tmp_path / f"{threaded}.mp4").read_bytes(), collect.units, report)
    assert outputs[True][0] == outputs[False][0]
    assert [u.data for u in outputs[True][1]] == [u.data for u in outputs[False][1]] and len(outputs[True][1]) == 30
    assert outputs[False][2] == {} and outputs[True][2]["encoder"]["images_dropped"] == 0


def test_an_encoder_error_on_its_thread_reaches_the_writer(tmp_path, monkeypatch):
    """x264 failing on the encoder's thread is raised by a later write or by close, as
    the inline encoder would have raised it."""
    sink = AnnotatedVideoSink(tmp_path / "v.mp4", 20.0, encode_thread=True)
    shots = frames(20, 160, 120)
    sink.write(shots[0], record(0))

    def fail(*_args, **_kwargs):
        raise OutputError("cannot write video v.mp4: No space left on device")

    assert sink._encoder is not None
    monkeypatch.setattr(sink._encoder, "encode_picture", fail)
    with pytest.raises(OutputError, match="No space left"):
        for i in range(1, 20):
            sink.write(shots[i], record(i))
        sink.close()


def test_a_keyframe_asked_for_is_the_first_picture_from_the_frame_that_asked():
    """A request names the time of the frame that asked (a viewer joined there): the
    first picture of that time or later is the keyframe — not one queued before the
    request — and two requests before it give one keyframe, not two."""
    encoder = h264.H264Encoder(30.0, 160, 120, EncoderSettings())
    collect = Collect()
    stage = video_sink.H264Stage(encoder, [collect])
    shots = frames(8, 160, 120)
    for i, frame in enumerate(shots):
        if i == 2:
            stage.request_keyframe(4 / 30.0)  # asked while pictures 2 and 3 were queued
        if i == 6:
            stage.request_keyframe(6 / 30.0)
            stage.request_keyframe(6 / 30.0)
        stage.write(encoder.picture(frame), FrameRecord(frame=i, timestamp=i / 30.0))
    stage.close()
    assert [i for i, u in enumerate(collect.units) if u.keyframe] == [0, 4, 6]


def test_a_consumer_on_a_thread_gets_each_unit_through_its_threads_queue():
    collect = Collect()
    thread = RecordingThread()
    relayed = video_sink.VideoOnThread(collect, thread)  # type: ignore[arg-type]
    unit = AccessUnit(b"\x00\x00\x01\x65", True, 0.0, (160, 120))
    relayed.write_video(unit)
    assert relayed.wants_video() and collect.units == [] and len(thread.calls) == 1
    thread.calls[0]()
    assert collect.units == [unit]


def test_live_frames_the_encoder_thread_drops_count_as_the_videos_dropped_images(tmp_path, monkeypatch):
    """Live input, x264 stalled: drawing never waits for the encoder, whose queue drops
    pictures, and the video's ``images_dropped`` counts them, so the CSV's rows are the
    MP4's frames plus the dropped images (its sink thread adds its own drops to these)."""
    import threading

    sink = AnnotatedVideoSink(tmp_path / "v.mp4", 20.0, encode_thread=True, drop_frames=True)
    gate = threading.Event()
    shots = frames(40, 160, 120)
    sink.write(shots[0], record(0))
    assert sink._encoder is not None
    real = sink._encoder.encode_picture

    def stalled(*args, **kwargs):
        gate.wait(30)
        return real(*args, **kwargs)

    monkeypatch.setattr(sink._encoder, "encode_picture", stalled)
    for i in range(1, 40):
        sink.write(shots[i], record(i))
    gate.set()
    sink.close()
    report = sink.report()
    kept = len(decoded(tmp_path / "v.mp4"))
    assert report["images_dropped"] == report["encoder"]["images_dropped"] > 0
    assert kept + report["images_dropped"] == 40
