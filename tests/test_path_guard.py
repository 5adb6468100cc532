"""An output is never an input and two outputs are never one file: ``hclt track`` and
the library's ``track(out=...)`` refuse such paths with one line before anything is
opened for writing, so the source, the ground truth, a profile or a calibration file
survive a mistyped ``--out`` or ``--mcap`` byte for byte."""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path

import pytest

import hclt_cli
from hclt_cli.cli import main
from hclt_cli.errors import InputError
from hclt_cli.io.path_guard import refuse_collisions


def hclt_here(*args: str) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            main(list(args))
            status = 0
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else 1
    return status, err.getvalue()


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture()
def work(tmp_path, sample_dir) -> Path:
    """A folder ``X`` holding the sample clip as ``X/track.mp4`` (the name ``hclt track``
    gives its own video), its ground truth, a profile and a calibration file, and an
    image folder of two frames."""
    import cv2

    folder = tmp_path / "X"
    folder.mkdir()
    shutil.copy(sample_dir / "synthetic" / "clip.mp4", folder / "track.mp4")
    shutil.copy(sample_dir / "synthetic" / "groundtruth_rect.txt", folder / "gt.txt")
    (folder / "mine.toml").write_text("[quality]\nbeta = 0.7\n")
    (folder / "board.json").write_text("{}")
    frames = folder / "frames"
    frames.mkdir()
    capture = cv2.VideoCapture(str(folder / "track.mp4"))
    for index in range(2):
        cv2.imwrite(str(frames / f"{index:04d}.jpg"), capture.read()[1])
    (folder / "link.mp4").symlink_to(folder / "track.mp4")
    return folder


CASES = {
    "the source is the default video": (["{X}/track.mp4", "--out", "{X}"], "is the source"),
    "the source is removed by --no-video": (["{X}/track.mp4", "--out", "{X}", "--no-video"], "would be removed"),
    "--mcap is the source": (["{X}/track.mp4", "--mcap", "{X}/track.mp4", "--out", "{X}/run"], "is the source"),
    "--mcap is the source by a symlink": (["{X}/link.mp4", "--mcap", "{X}/track.mp4", "--out", "{X}/run"],
                                          "is the source"),
    "--mcap is the source spelled with ..": (["{X}/track.mp4", "--mcap", "{X}/frames/../track.mp4", "--out",
                                              "{X}/run"], "is the source"),
    "--mcap is an image of the source folder": (["{X}/frames", "--mcap", "{X}/frames/0001.jpg", "--out", "{X}/run"],
                                                "an image of the source folder"),
    "--mcap is the ground truth": (["{X}/track.mp4", "--init-from", "{X}/gt.txt", "--mcap", "{X}/gt.txt", "--out",
                                    "{X}/run"], "the --init-from file"),
    "--mcap is the profile": (["{X}/track.mp4", "--device", "{X}/mine.toml", "--mcap", "{X}/mine.toml", "--out",
                               "{X}/run"], "the --device profile"),
    "--mcap is the calibration": (["{X}/track.mp4", "--calibration", "{X}/board.json", "--mcap", "{X}/board.json",
                                   "--out", "{X}/run"], "the --calibration file"),
    "the report is the ground truth": (["{X}/track.mp4", "--init-from", "{X}/run/report.json", "--out", "{X}/run"],
                                       "the --init-from file"),
    "--mcap is the CSV": (["{X}/track.mp4", "--mcap", "{X}/run/track.csv", "--out", "{X}/run"], "are one file"),
    "--mcap is the video": (["{X}/track.mp4", "--mcap", "{X}/run/track.mp4", "--out", "{X}/run"], "are one file"),
    "--mcap is the report": (["{X}/track.mp4", "--mcap", "{X}/run/./report.json", "--out", "{X}/run"],
                             "are one file"),
}


@pytest.mark.parametrize("case", CASES)
def test_hclt_track_refuses_an_output_that_is_an_input_or_another_output(case, work, model_dir):
    args, message = CASES[case]
    args = [a.replace("{X}", str(work)) for a in args]
    if "--init-from" not in args:
        args += ["--init", "166,153,44,32"]
    if case == "the report is the ground truth":
        (work / "run").mkdir()
        shutil.copy(work / "gt.txt", work / "run" / "report.json")
    before = snapshot(work)
    status, stderr = hclt_here("track", *args, "--model-dir", str(model_dir))
    lines = stderr.strip().splitlines()
    assert status == 2 and len(lines) == 1 and message in lines[0], stderr
    assert snapshot(work) == before  # nothing written, nothing removed, nothing created


@pytest.mark.parametrize("case", ["the source is the default video", "the source is removed by --no-video",
                                  "--mcap is the source by a symlink", "--mcap is the CSV", "--mcap is the report"])
def test_several_targets_are_refused_the_same(case, work, model_dir):
    """A run of several targets (``--init`` repeated) writes the same files, so the same
    collisions are refused before anything is opened."""
    args, message = CASES[case]
    args = [a.replace("{X}", str(work)) for a in args] + ["--init", "166,153,44,32", "--init", "20,20,40,40"]
    before = snapshot(work)
    status, stderr = hclt_here("track", *args, "--model-dir", str(model_dir))
    lines = stderr.strip().splitlines()
    assert status == 2 and len(lines) == 1 and message in lines[0], stderr
    assert snapshot(work) == before


def test_the_library_refuses_the_same_outputs(work, model_dir):
    before = snapshot(work)
    with pytest.raises(InputError, match="is the source"):
        next(hclt_cli.track(work / "track.mp4", (166, 153, 44, 32), model_dir=model_dir, out=work))
    with pytest.raises(InputError, match="would be removed"):
        next(hclt_cli.track(work / "link.mp4", (166, 153, 44, 32), model_dir=model_dir, out=work, video=False))
    with pytest.raises(InputError, match="is the source"):  # several targets write the same files
        next(hclt_cli.track_targets(work / "track.mp4", [(166, 153, 44, 32), (20, 20, 40, 40)], model_dir=model_dir,
                                    out=work))
    (work / "run").mkdir()
    (work / "run" / "track.csv").symlink_to(work / "mine.toml")  # a CSV written through it would be the profile
    with pytest.raises(InputError, match="the device profile"):
        next(hclt_cli.track(work / "track.mp4", (166, 153, 44, 32), device=str(work / "mine.toml"),
                            model_dir=model_dir, out=work / "run"))
    (work / "run" / "track.csv").unlink()
    (work / "run").rmdir()
    assert snapshot(work) == before


def test_hard_links_are_one_file_and_distinct_files_pass(tmp_path):
    (tmp_path / "a").write_text("a")
    (tmp_path / "b").hardlink_to(tmp_path / "a")
    with pytest.raises(InputError, match="an output may never overwrite an input"):
        refuse_collisions([("the source", tmp_path / "a")], [("the CSV", tmp_path / "b")])
    refuse_collisions([("the source", tmp_path / "a")], [("the CSV", tmp_path / "c"), ("the MCAP log",
                                                                                         tmp_path / "d")])


def test_hclt_profile_refuses_them_too(work, model_dir):
    before = snapshot(work)
    for extra, message in ((["--json", str(work / "track.mp4")], "is the source"),
                           (["--out", str(work / "run"), "--json", str(work / "run" / "track.csv")], "are one file")):
        status, stderr = hclt_here("profile", "--device", "pc", str(work / "track.mp4"), "--init", "166,153,44,32",
                                   *extra, "--model-dir", str(model_dir))
        assert status == 2 and stderr.count("\n") == 1 and message in stderr, stderr
    assert snapshot(work) == before
