"""Sources: video files, image folders, bad input, cameras that are not there, GStreamer
where OpenCV lacks it, and real-time replay, on clocks of the tests' own (``io_clocks``)
so that none sleeps. Live streams over HTTP are in ``test_sampler.py``."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from io_clocks import RushedClock, VirtualClock

from hclt_cli.errors import InputError
from hclt_cli.io.sources import END_OF_INPUT, RealtimeReplay, Source, SourceFrame, has_gstreamer, open_source


def write_images(folder: Path, names: list[str], size: tuple[int, int] = (48, 32)) -> None:
    """Images whose gray level is their position in ``names`` × 20, so order is visible."""
    folder.mkdir(parents=True, exist_ok=True)
    w, h = size
    for k, name in enumerate(names):
        assert cv2.imwrite(str(folder / name), np.full((h, w, 3), 20 * k, np.uint8))


def levels(frames: list[SourceFrame]) -> list[int]:
    return [int(f.image[0, 0, 0]) for f in frames]


# -- files and folders ------------------------------------------------------------------------


def test_video_file_yields_every_frame_at_media_time(sample_dir: Path):
    with open_source(str(sample_dir / "synthetic" / "clip.mp4")) as source:
        assert (source.kind, source.live, source.fps, source.frame_count) == ("video", False, 30.0, 160)
        assert source.description == "video clip.mp4 (320x240, 30.0 fps, 160 frames)"
        frames = list(source.frames())
    assert [f.index for f in frames] == list(range(160))
    assert frames[45].timestamp == pytest.approx(45 / 30)
    assert frames[0].image.shape == (240, 320, 3) and frames[0].image.dtype == np.uint8
    assert source.counters["delivered"] == 160
    assert source.end_reason == "end of input"


def test_folder_in_natural_order_with_mixed_formats(tmp_path: Path):
    write_images(tmp_path, ["1.jpg", "2.png", "10.bmp", "3.JPG"])
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / ".hidden.jpg").write_bytes(b"")
    source = open_source(str(tmp_path), folder_fps=25.0)
    frames = list(source.frames())
    assert (source.kind, source.live, source.frame_count, source.fps) == ("folder", False, 4, 25.0)
    assert [p.name for p in source.files] == ["1.jpg", "2.png", "3.JPG", "10.bmp"]
    assert levels(frames) == pytest.approx([0, 20, 60, 40], abs=2)  # JPEG is lossy
    assert [f.timestamp for f in frames] == pytest.approx([0, 0.04, 0.08, 0.12])
    assert source.end_reason == "end of input"


def test_benchmark_folder_reads_its_img_subfolder(tmp_path: Path):
    write_images(tmp_path / "Biker" / "img", ["0001.jpg", "0002.jpg"])
    (tmp_path / "Biker" / "groundtruth_rect.txt").write_text("1,2,3,4\n1,2,3,4\n")
    assert len(list(open_source(str(tmp_path / "Biker")).frames())) == 2


def test_gray_16_bit_and_alpha_images_become_bgr8(tmp_path: Path):
    cv2.imwrite(str(tmp_path / "1.png"), np.full((8, 8), 65535, np.uint16))
    cv2.imwrite(str(tmp_path / "2.png"), np.full((8, 8, 4), 200, np.uint8))
    cv2.imwrite(str(tmp_path / "3.png"), np.full((8, 8), 100, np.uint8))
    frames = list(open_source(str(tmp_path)).frames())
    assert all(f.image.shape == (8, 8, 3) and f.image.dtype == np.uint8 for f in frames)
    assert levels(frames) == [255, 200, 100]


def test_images_of_different_sizes_name_the_file_and_both_sizes(tmp_path: Path):
    write_images(tmp_path, ["1.jpg", "2.jpg"], size=(48, 32))
    write_images(tmp_path / "x", ["3.jpg"], size=(64, 40))
    (tmp_path / "x" / "3.jpg").rename(tmp_path / "3.jpg")
    source = open_source(str(tmp_path))
    frames = source.frames()
    assert [f.index for f in (next(frames), next(frames))] == [0, 1]
    with pytest.raises(InputError, match=r"3\.jpg is 64x40 but .*\(1\.jpg\) is 48x32"):
        next(frames)


def test_stop_ends_a_file_source_and_it_reads_once(sample_dir: Path):
    source = open_source(str(sample_dir / "synthetic" / "clip.mp4"))
    for frame in source.frames():
        if frame.index == 3:
            source.stop()
    assert source.counters["delivered"] == 4 and source.end_reason == "stopped"
    with pytest.raises(RuntimeError, match="only once"):
        next(source.frames())
    source.close()
    source.close()


# -- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda d: d / "missing.mp4", "no such file or directory"),
        (lambda d: _text(d / "notes.mp4"), "not a video OpenCV can read"),
        (lambda d: _boxes(d / "groundtruth_rect.txt"), "is a text file, not a video"),
        (lambda d: _mkdir(d / "empty"), "no images"),
        (lambda d: _text(_mkdir(d / "broken") / "1.jpg").parent, "cannot decode frame"),
        (lambda d: "/dev/video-hclt-test", "no camera at /dev/video-hclt-test"),
        (lambda d: "97", "cannot open camera 97"),
        (lambda d: "ftp://example.invalid/x", "unsupported URL scheme ftp://"),
    ],
    ids=["missing", "text-as-mp4", "text-file", "empty-folder", "bad-image", "no-device", "no-camera-index", "scheme"],
)
def test_bad_input_is_a_one_line_input_error(tmp_path: Path, make, message):
    with pytest.raises(InputError, match=message) as err:
        list(open_source(str(make(tmp_path))).frames())
    assert "\n" not in str(err.value)


def _text(path: Path) -> Path:
    path.write_text("this is not a video\n")
    return path


def _boxes(path: Path) -> Path:
    """A ground-truth file, which FFmpeg opens as a video of its rendered text."""
    path.write_text("".join(f"{10 + k},20,30,40\n" for k in range(200)))
    return path


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def test_gstreamer_pipeline_needs_an_opencv_built_with_it():
    pipeline = "videotestsrc num-buffers=3 ! videoconvert ! appsink"
    if has_gstreamer():
        assert len(list(open_source(pipeline).frames())) == 3
    else:
        with pytest.raises(InputError, match="without GStreamer.*V4L2 device"):
            open_source(pipeline)


# -- real-time replay ----------------------------------------------------------------------------


def test_realtime_replay_paces_frames_at_the_file_rate(tmp_path: Path):
    write_images(tmp_path, [f"{i}.png" for i in range(12)])
    with RealtimeReplay(open_source(str(tmp_path), folder_fps=40.0), VirtualClock()) as source:
        assert source.live and source.kind == "folder"
        frames = list(source.frames())
    assert [f.index for f in frames] == list(range(12))
    assert [f.timestamp for f in frames] == pytest.approx([i / 40 for i in range(12)])
    assert source.end_reason == "end of input"


class Recording(Source):
    """A file of ``n`` frames at 30 fps that holds back all but its first until
    ``release`` is set, and sets ``read`` once a reader has taken every frame."""

    kind = "video"
    live = False
    description = "recording"
    fps = 30.0

    def __init__(self, n: int) -> None:
        super().__init__()
        self.frame_count = n
        self.release = threading.Event()
        self.read = threading.Event()

    def frames(self) -> Iterator[SourceFrame]:
        for i in range(self.frame_count):
            if i == 1:
                assert self.release.wait(5)
            yield SourceFrame(np.full((8, 8, 3), i, np.uint8), i, i / self.fps)
        self.read.set()
        self.end_reason = END_OF_INPUT


def test_realtime_replay_overwrites_frames_a_slow_consumer_misses():
    # The reader takes the first frame, then none until the replay has handed out all ten:
    # of the nine after the first, the replay's one-frame slot keeps the newest.
    recording = Recording(10)
    with RealtimeReplay(recording, RushedClock()) as source:
        frames = source.frames()
        assert next(frames).index == 0
        recording.release.set()
        assert recording.read.wait(5)
        assert [f.index for f in frames] == [9]
    assert source.counters["overwritten"] == 8 and source.counters["grabbed"] == 10
    assert source.end_reason == "end of input"


def test_realtime_replay_hands_on_a_folder_error(tmp_path: Path):
    write_images(tmp_path, ["1.png", "2.png"])
    write_images(tmp_path / "x", ["3.png"], size=(10, 10))
    (tmp_path / "x" / "3.png").rename(tmp_path / "3.png")
    with RealtimeReplay(open_source(str(tmp_path)), VirtualClock()) as source:
        with pytest.raises(InputError, match="3.png is 10x10"):
            list(source.frames())


def test_a_video_whose_name_is_not_utf8_is_refused_not_crashed_on(tmp_path, sample_dir):
    """OpenCV's video reader takes the name as UTF-8 and crashes the process (SIGSEGV)
    on one that is not; such a name is refused first, naming the file."""
    import os

    folder = Path(os.fsdecode(bytes(tmp_path) + b"/bad\xffname"))
    folder.mkdir()
    video = folder / "clip.mp4"
    video.write_bytes((sample_dir / "synthetic" / "clip.mp4").read_bytes())
    with pytest.raises(InputError, match=r"bad\\udcffname/clip.mp4: the name is not valid UTF-8") as err:
        open_source(str(video))
    assert "\n" not in str(err.value)


def test_an_unreadable_video_says_why_not_that_it_is_no_video(tmp_path, sample_dir, monkeypatch):
    """A file the user may not read is "permission denied", not "not a video OpenCV can
    read". Root reads everything, so where the tests run as root the denial is the one
    the operating system would give, raised by the open itself."""
    import errno
    import os

    from hclt_cli.io import sources

    video = tmp_path / "clip.mp4"
    video.write_bytes((sample_dir / "synthetic" / "clip.mp4").read_bytes())
    video.chmod(0)
    real_open = os.open

    def denying_open(path, flags, *args):
        if Path(path) == video and os.geteuid() == 0:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(sources.os, "open", denying_open)
    with pytest.raises(InputError, match=r"cannot read .*clip\.mp4: permission denied"):
        sources.open_source(str(video))
