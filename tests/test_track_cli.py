"""``hclt track`` end to end, as a user runs it: a real OTB sequence folder, an mp4 made
from one, bad input, and a run interrupted by SIGINT."""

from __future__ import annotations

import base64
import contextlib
import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import hclt_process
import numpy as np
import pytest
from mcap.reader import make_reader
from strict_json import load_strict

from hclt_cli.cli import main
from hclt_cli.eval.datasets import load_sequence, read_frame
from hclt_cli.geometry import Box

pytestmark = pytest.mark.slow


def hclt(*args: str, env: dict[str, str] | None = None, **kw) -> subprocess.CompletedProcess[str]:
    return hclt_process.hclt(*args, env=env, **kw)


here = hclt_process.hclt_here
"""``hclt ARGS`` in this process (``hclt_process``): for every run whose exit is not a signal's."""


def hclt_here(*args: str) -> tuple[int, str]:
    """(exit status, stderr) of ``hclt ARGS`` run in this process, through the same entry
    point: for input refused before tracking starts, where a process per case would
    only add its start-up."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            main(list(args))
            status = 0
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else 1
    return status, err.getvalue()


def video_frames(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    return n


def csv_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def mean_iou(rows: list[dict[str, str]], gt: tuple[Box | None, ...]) -> float:
    ious = [Box(float(r["x"]), float(r["y"]), float(r["w"]), float(r["h"])).iou(g)
            for r, g in zip(rows, gt, strict=True) if g is not None]
    return float(np.mean(ious))


def test_tracks_an_otb_folder_with_every_output(tmp_path, data_root, model_dir):
    seq = load_sequence(data_root / "otb" / "Crossing")
    out = tmp_path / "run"
    result = here("track", str(seq.path), "--init-from", str(seq.path / "groundtruth_rect.txt"),
                  "--out", str(out), "--model-dir", str(model_dir))
    assert result.returncode == 0, result.stderr
    rows = csv_rows(out / "track.csv")
    assert len(rows) == len(seq.frames) == video_frames(out / "track.mp4")
    report = load_strict(out / "report.json")  # no LOST frame here: no NaN either
    assert report["frames"] == len(seq.frames) and report["end_reason"] == "end of input"
    assert report["fps"]["tracker"] > 0 and 0 <= report["rd_share"] <= 1
    assert {"detect", "feedforward", "step", "capture"} <= set(report["stages_ms"])
    assert report["profile"] == "pc" and "quality" in report["params"]
    # a folder is tracked as fast as it goes: the schedule reads the modelled clock
    assert report["clock"]["kind"] == "modelled" and report["clock"]["sources"]["rd"] == "profile pc"
    assert report["cpu_ms_per_frame"] > 0
    # the stated end-to-end accuracy on this real sequence (RD alone scores about 0.7)
    assert mean_iou(rows, seq.gt) > 0.6
    # the MCAP log is written by default, beside the rest, one state message per frame and
    # the video's own H.264 stream
    with (out / "track.mcap").open("rb") as f:
        messages = [(schema.name, channel.topic) for schema, channel, _ in make_reader(f).iter_messages()]
    assert messages.count(("hclt.FrameRecord", "/hclt/state")) == len(seq.frames)
    assert messages.count(("foxglove.CompressedVideo", "/camera/image")) == len(seq.frames)


def _outputs(out: Path) -> tuple[list[dict[str, str]], list[tuple[str, int, object]], list[np.ndarray]]:
    """A run's CSV rows, MCAP messages and decoded video frames, without the timings
    (which no two runs share)."""
    rows = [{k: v for k, v in row.items() if not k.startswith("t_")} for row in csv_rows(out / "track.csv")]
    messages: list[tuple[str, int, object]] = []
    with (out / "track.mcap").open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            data: object = message.data
            if channel.topic == "/hclt/state":
                data = {k: v for k, v in json.loads(message.data).items() if not k.startswith("t_")}
            messages.append((channel.topic, message.log_time, data))
    # Each topic in time order: the video's access units and the records reach the log
    # from different threads' queues, so how the topics interleave in the file is the
    # threads' timing, not what was written.
    messages.sort(key=lambda m: (m[0], m[1]))
    capture, frames = cv2.VideoCapture(str(out / "track.mp4")), []
    while (frame := capture.read()[1]) is not None:
        frames.append(frame)
    return rows, messages, frames


def test_outputs_written_on_threads_are_those_written_inline(tmp_path, data_root, model_dir):
    """Sinks on their own threads and the file decoded ahead change when things happen,
    never what is written: same rows, same MCAP messages on every topic in the same order,
    same video."""
    seq = load_sequence(data_root / "otb" / "Crossing")
    runs = {}
    for mode in ("threads", "inline"):
        out = tmp_path / mode
        result = here("track", str(seq.path), "--init-from", str(seq.path / "groundtruth_rect.txt"),
                      "--out", str(out), "--model-dir", str(model_dir), *(["--inline-io"] if mode == "inline" else []))
        assert result.returncode == 0, result.stderr
        runs[mode] = _outputs(out)
    (rows, messages, frames), (rows_inline, messages_inline, frames_inline) = runs["threads"], runs["inline"]
    assert len(rows) == len(seq.frames) and rows == rows_inline
    assert len(messages) == 3 * len(seq.frames) and messages == messages_inline
    assert len(frames) == len(frames_inline) == len(seq.frames)
    assert all(np.array_equal(a, b) for a, b in zip(frames, frames_inline, strict=True))
    report = load_strict(tmp_path / "threads" / "report.json")
    assert {name: counts["written"] for name, counts in report["sinks"].items()} == dict.fromkeys(
        ("csv", "video", "mcap"), len(seq.frames))
    assert all(counts["images_dropped"] == 0 for counts in report["sinks"].values())  # file input: none


def test_tracks_an_mp4_made_from_a_sequence(tmp_path, data_root, model_dir):
    seq = load_sequence(data_root / "otb" / "Biker")
    clip = tmp_path / "biker.mp4"
    first = read_frame(seq.frames[0])
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (first.shape[1], first.shape[0]))
    for path in seq.frames:
        writer.write(read_frame(path))
    writer.release()
    box = seq.init_box
    out = tmp_path / "run"
    result = here("track", str(clip), "--init", f"{box.x},{box.y},{box.w},{box.h}", "--out", str(out),
                  "--model-dir", str(model_dir), "--rd-share", "0.33", "--no-mcap")
    assert result.returncode == 0, result.stderr
    assert not (out / "track.mcap").exists()
    rows = csv_rows(out / "track.csv")
    assert len(rows) == len(seq.frames) == video_frames(out / "track.mp4")
    detectors = {r["detector"] for r in rows[1:]}
    assert detectors == {"RD", "FD"}
    assert mean_iou(rows, seq.gt) > 0.5


def test_a_realtime_run_from_a_ground_truth_is_scored_with_its_missed_frames(tmp_path, sample_dir, model_dir):
    """The frames the replay's sampler did not hand the tracker (which ones depends on the
    machine) are answered with its last box: the report's score is the one the CSV's rows
    give under that rule, over every frame reached."""
    from hclt_cli.eval.datasets import read_ground_truth
    from hclt_cli.eval.metrics import sequence_metrics

    out, gt_file = tmp_path / "run", sample_dir / "synthetic" / "groundtruth_rect.txt"
    result = here("track", str(sample_dir / "synthetic" / "clip.mp4"), "--init-from", str(gt_file), "--realtime",
                  "--out", str(out), "--model-dir", str(model_dir), "--no-video", "--no-mcap", "--max-frames", "45")
    assert result.returncode == 0, result.stderr
    rows = csv_rows(out / "track.csv")
    score = load_strict(out / "report.json")["realtime_score"]
    frames = int(rows[-1]["frame"]) + 1
    assert score["frames"] == frames and score["frames_processed"] == len(rows)
    assert score["frames_missed"] == frames - len(rows) and "real time: frames taken" in result.stderr
    held, by_frame = [], {int(r["frame"]): r for r in rows}
    for i in range(frames):
        r = by_frame.get(i, None)
        held.append(Box(float(r["x"]), float(r["y"]), float(r["w"]), float(r["h"])) if r else held[-1])
    assert score["auc"] == pytest.approx(sequence_metrics("clip", held, read_ground_truth(gt_file)[:frames]).auc)


@pytest.mark.parametrize("args, message", [
    (["--init", "1000,10,20,20"], "outside"),
    (["--init", "10,10,0,20"], "no area"),
    (["--init", "10,10,20"], "4 numbers"),
    (["--init", "nan,10,20,20"], "finite number"),
    (["--init", "a,b,c,d"], "4 numbers"),
    (["--init-from", "/tmp"], "is a folder"),
    (["--init", "10,10,20,20", "--device", "/nonexistent/mine.toml"], "does not exist"),
    (["--init", "10,10,20,20", "--param", "quality.theta_p=0"], "out of range"),
    (["--init", "10,10,20,20", "--param", "quality.hist_bins=0,0,0"], "hist_bins"),
    (["--init", "10,10,20,20", "--param", "tau_low=0.9", "--param", "tau_high=0.1"], "must not exceed"),
    (["--init", "10,10,20,20", "--device", "nosuch"], "unknown profile"),
    (["--init", "10,10,20,20", "--param", "nosuch=1"], "unknown parameter"),
    (["--init", "10,10,20,20", "--param", "beta=high"], "bad value"),
    (["--init", "10,10,20,20", "--rd", "kcf"], "not a reliable"),
    (["--init", "10,10,20,20", "--mcap", "/tmp/x.mcap", "--no-mcap"], "exclude each other"),
    (["--init", "10,10,20,20", "--live", "nowhere"], "--live expects [HOST:]PORT"),
    (["--init", "10,10,20,20", "--video-codec", "vp9"], "'vp9' is not one of"),
    (["--init", "10,10,20,20", "--mcap-images", "often"], "--mcap-images expects video, jpeg, N ≥ 1"),
    (["--init", "10,10,20,20", "--mcap-images", "-2"], "or 0 or 'off' for none, got '-2'"),
    ([], "--init"),
    (["--init", "10,10,20,20", "--init", "30,30,20,20", "--live", "0"], "--live follows one target"),
    (["--init", "10,10,20,20", "--init", "30,30,0,20"], "box 2: init box 30,30,0,20 has no area"),
    (["--init", "10,10,20,20", "--init", "900,30,20,20"], "box 2: init box 900,30,20,20 lies outside"),
    (["--init", "10,10,1e-9,1e-9"], "is 1e-09x1e-09 px: under a pixel wide or high"),
    (["--init", "100,100,40,30", "--param", "runtime.input_scale=0.02"],
     "is 0.8x0.6 px at runtime.input_scale 0.02: under a pixel"),
    (["--init", "100,100,40,30", "--param", "runtime.input_scale=0.001"],
     "frames are 1x1 px at runtime.input_scale 0.001: too small to track"),
    (["--init", "10,10,20,20", "--select", "0"], "--select draws the boxes in the browser"),
    (["--select", "nowhere"], "--select expects [HOST:]PORT"),
    (["--select", "45871", "--live", "45871"], "--live and --select both ask for port 45871"),
    (["--init", "10,10,20,20", "--init-from", "groundtruth_rect.txt"], "--init or --init-from, not both"),
])
def test_bad_arguments_give_one_line(args, message, sample_dir, model_dir, tmp_path):
    status, stderr = hclt_here("track", str(sample_dir / "synthetic" / "clip.mp4"), *args,
                               "--model-dir", str(model_dir), "--out", str(tmp_path / "run"))
    assert status != 0
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in stderr, stderr
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_what_is_wrong_first_is_said_first_and_once(tmp_path, sample_dir, model_dir):
    """A missing source is said before the missing box; an --out that is a file is said
    as such (not "track.csv: File exists"); an empty --init-from file is named once."""
    clip = str(sample_dir / "synthetic" / "clip.mp4")
    a_file = tmp_path / "zero.mp4"
    a_file.write_bytes(b"")
    for args, message in ((["missing.mp4"], "missing.mp4: no such file or directory"),
                          ([clip, "--init", "1,1,5,5", "--out", str(a_file)], "is a file"),
                          ([clip, "--init-from", str(a_file), "--out", str(tmp_path / "r")],
                           f"ground truth: {a_file} is empty")):
        status, stderr = hclt_here("track", *args, "--model-dir", str(model_dir))
        lines = stderr.strip().splitlines()
        assert status == 2 and len(lines) == 1 and message in lines[0], stderr
    assert a_file.read_bytes() == b"" and not (tmp_path / "r").exists()


def test_bad_sources_give_one_line(tmp_path, model_dir):
    (tmp_path / "empty").mkdir()
    (tmp_path / "fake.mp4").write_text("not a video")
    for source in (tmp_path / "missing.mp4", tmp_path / "empty", tmp_path / "fake.mp4", ""):
        status, stderr = hclt_here("track", str(source), "--init", "1,1,5,5", "--model-dir", str(model_dir))
        lines = stderr.strip().splitlines()
        assert status != 0 and len(lines) == 1, stderr
        assert lines[0].startswith("hclt: error:")


def test_a_corrupt_frame_part_way_ends_the_run_labelled_failed(tmp_path, data_root, model_dir):
    """The run stops with one line and exit status 1 (2 is for a refusal before anything
    is written), and its outputs say it failed: nothing passes for a finished short run."""
    seq = load_sequence(data_root / "otb" / "Crossing")
    folder = tmp_path / "frames"
    folder.mkdir()
    for index, frame in enumerate(seq.frames[:12]):
        (folder / f"{index:04d}.jpg").write_bytes(frame.read_bytes())
    (folder / "0007.jpg").write_bytes(b"\xff\xd8 not really a jpeg")
    out = tmp_path / "run"
    init = ",".join(f"{v:g}" for v in seq.init_box.as_tuple())
    result = here("track", str(folder), "--init", init, "--out", str(out), "--model-dir", str(model_dir))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and lines[-1].startswith("hclt: error:"), result.stderr
    assert "Traceback" not in result.stderr
    report = load_strict(out / "report.json")
    assert report["end_reason"].startswith("failed after 7 frames"), report["end_reason"]
    assert len(csv_rows(out / "track.csv")) == 7 == video_frames(out / "track.mp4")


def test_outputs_never_mix_runs_or_outlive_a_failed_start(tmp_path, sample_dir, model_dir):
    """A run into an earlier run's folder replaces its files and names them; one that
    fails to open its outputs (a folder where the MCAP log should go) leaves the earlier
    run's files as they were, and a new folder as it found it."""
    clip = sample_dir / "synthetic"
    args = ("track", str(clip / "clip.mp4"), "--init-from", str(clip / "groundtruth_rect.txt"),
            "--max-frames", "5", "--model-dir", str(model_dir))
    out = tmp_path / "run"
    assert hclt_here(*args, "--out", str(out))[0] == 0
    assert {p.name for p in out.iterdir()} == {"track.csv", "track.mp4", "track.mcap", "report.json"}
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    (tmp_path / "a-folder").mkdir()
    status, stderr = hclt_here(*args, "--out", str(out), "--mcap", str(tmp_path / "a-folder"))
    assert status == 2 and stderr.strip() == f"hclt: error: cannot write {tmp_path / 'a-folder'}: it is a folder"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing lost, nothing left aside
    with pytest.MonkeyPatch.context() as patch:  # the tracker fails on the first frame, after the sinks opened
        from hclt_cli.errors import InputError
        from hclt_cli.loop.tracker import HCLTracker

        def failing_init(*_args, **_kwargs):
            raise InputError("the tracker could not start")

        patch.setattr(HCLTracker, "init", failing_init)
        status, stderr = hclt_here(*args, "--out", str(out), "--no-video")
        assert status == 2 and stderr.strip().endswith("the tracker could not start"), stderr
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
        status, _ = hclt_here(*args, "--out", str(tmp_path / "new"))
        assert status == 2 and not (tmp_path / "new").exists()
    status, stderr = hclt_here(*args, "--out", str(out), "--no-video", "--no-mcap")
    assert status == 0, stderr
    assert {p.name for p in out.iterdir()} == {"track.csv", "report.json"}
    note = next(line for line in stderr.splitlines() if "replaces what was there before" in line)
    earlier = ("track.csv", "track.mp4", "track.mcap", "report.json")
    assert all(str(out / name) in note for name in earlier), note
    assert load_strict(out / "report.json")["replaced"] == [str(out / name) for name in earlier]
    failed = tmp_path / "failed"
    (tmp_path / "a-file").write_text("")
    status, stderr = hclt_here(*args, "--out", str(failed), "--mcap", str(tmp_path / "a-file" / "x.mcap"))
    assert status == 2 and "Traceback" not in stderr
    assert f"{tmp_path / 'a-file'} is a file, not a folder" in stderr
    assert not failed.exists()


def test_runs_without_out_never_share_a_folder(tmp_path, sample_dir, model_dir, monkeypatch):
    """The default ``runs/<source>-<time>`` of runs started in the same second: each claims
    its folder as it takes the name (so two at once cannot both take it), and one refused
    before it wrote anything leaves no empty folder behind."""
    from hclt_cli.cli import track_cmd

    model_dir = Path(model_dir).resolve()
    monkeypatch.setenv("HCLT_MODEL_DIR", str(model_dir))  # a relative one would name nothing from tmp_path
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(track_cmd.time, "strftime", lambda _fmt: "20261225-120000")
    claimed = [track_cmd._claim_default_out("clip.mp4") for _ in range(3)]
    assert claimed == [Path("runs/clip.mp4-20261225-120000"), Path("runs/clip.mp4-20261225-120000-2"),
                       Path("runs/clip.mp4-20261225-120000-3")]
    assert all(folder.is_dir() for folder in claimed)
    for folder in claimed:
        folder.rmdir()
    clip = sample_dir / "synthetic" / "clip.mp4"
    status, _ = hclt_here("track", str(clip), "--init", "1,1,5,5", "--param", "nosuch=1", "--model-dir",
                          str(model_dir))
    assert status == 2 and not list((tmp_path / "runs").iterdir())
    status, stderr = hclt_here("track", str(clip), "--init", "166,153,44,32", "--max-frames", "3", "--no-video",
                               "--no-mcap", "--model-dir", str(model_dir))
    assert status == 0, stderr
    assert {p.name for p in (tmp_path / "runs" / "clip.mp4-20261225-120000").iterdir()} == {"track.csv",
                                                                                          "report.json"}


def test_a_truncated_video_is_reported_as_ended_early(tmp_path, sample_dir, model_dir):
    """OpenCV's read fails alike at the end of a file and at its cut: the container's
    frame count tells them apart, and the run says so in its report and exit status."""
    capture = cv2.VideoCapture(str(sample_dir / "synthetic" / "clip.mp4"))
    whole = tmp_path / "whole.avi"
    writer = None
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        if writer is None:
            writer = cv2.VideoWriter(str(whole), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, frame.shape[1::-1])
        writer.write(frame)
    assert writer is not None
    writer.release()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    gt = (sample_dir / "synthetic" / "groundtruth_rect.txt").read_text().splitlines()[0]
    runs = {}
    for video in (whole, cut):
        out = tmp_path / video.stem
        runs[video.stem] = hclt_here("track", str(video), "--init", gt, "--out", str(out), "--no-mcap",
                                     "--model-dir", str(model_dir))
    assert runs["whole"][0] == 0, runs["whole"][1]
    assert load_strict(tmp_path / "whole" / "report.json")["end_reason"] == "end of input"
    assert runs["cut"][0] == 3 and "hclt: warning: input ended early" in runs["cut"][1], runs["cut"][1]
    report = load_strict(tmp_path / "cut" / "report.json")
    assert report["end_reason"].startswith("input ended early:"), report["end_reason"]
    assert f"of the {video_frames(whole)} frames" in report["end_reason"]
    assert report["frames"] == len(csv_rows(tmp_path / "cut" / "track.csv")) < video_frames(whole)


@pytest.mark.parametrize("second_after_s", [None, 0.005])
def test_sigint_mid_run_leaves_complete_outputs(second_after_s, tmp_path, data_root, model_dir):
    """One Ctrl-C stops after the current frame; a second one, wherever it lands, aborts
    without leaving one output a frame ahead of another."""
    seq = load_sequence(data_root / "vot" / "yamaha", dataset="vot")
    out = tmp_path / "run"
    mcap_path = out / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "track", str(seq.path), "--init-from",
                             str(seq.path / "groundtruth.txt"), "--out", str(out), "--mcap", str(mcap_path),
                             "--mcap-images", "5", "--model-dir", str(model_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv_path = out / "track.csv"
    seen = 0  # rows written before the first Ctrl-C
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        seen = len(csv_path.read_text().splitlines()) - 1 if csv_path.exists() else 0
        if seen >= 60:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    if second_after_s is not None:
        time.sleep(second_after_s)
        proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 or (second_after_s and proc.returncode == -signal.SIGINT), stderr
    assert "Traceback" not in stderr
    report = load_strict(out / "report.json")
    rows = csv_rows(csv_path)
    expected = {"stopped by SIGINT"} | ({"interrupted (Ctrl-C pressed twice)"} if second_after_s else set())
    assert report["end_reason"] in expected
    assert 60 <= seen <= len(rows) < len(seq.frames)  # nothing written is lost; the run did not finish
    assert len(rows) == report["frames"] == video_frames(out / "track.mp4")
    with mcap_path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        states = [m for _, _, m in reader.iter_messages(topics=["/hclt/state"])]
        summary = reader.get_summary()
    assert len(states) == len(rows)
    assert summary is not None and summary.statistics.message_count >= len(rows)
    assert json.loads(states[-1].data)["frame"] == int(rows[-1]["frame"])


@pytest.mark.parametrize("full", ["track.csv", "track.mp4", "track.mcap"])
def test_a_full_disk_is_one_line_and_the_run_is_labelled_failed(full, tmp_path, sample_dir, model_dir):
    """An output whose writes fail with ENOSPC (a link to /dev/full, which is what a full
    disk returns): one line naming the file, exit 1 (a run stopped part-way), the other
    outputs closed, and a report that says the run failed."""
    out = tmp_path / "run"
    out.mkdir()
    (out / full).symlink_to("/dev/full")
    clip = sample_dir / "synthetic"
    result = here("track", str(clip / "clip.mp4"), "--init-from", str(clip / "groundtruth_rect.txt"),
                  "--out", str(out), "--model-dir", str(model_dir))
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert f"hclt: error: cannot write video {out / full}" in result.stderr if full == "track.mp4" else \
        f"hclt: error: cannot write {out / full}: No space left on device" in result.stderr
    report = load_strict(out / "report.json")
    assert report["end_reason"].startswith("failed after") and "No space left on device" in report["end_reason"]
    if full != "track.csv":
        rows = csv_rows(out / "track.csv")
        assert [int(r["frame"]) for r in rows] == list(range(len(rows)))


@pytest.mark.parametrize("kill_after_rows", [40, 150])
def test_a_killed_run_leaves_every_output_readable_up_to_its_last_second(kill_after_rows, tmp_path, data_root,
                                                                         model_dir):
    """SIGKILL gives no chance to close anything: the CSV keeps every row (flushed per
    row), the fragmented H.264 video and the MCAP log all but their last fraction of a
    second (the fragment and the chunk in progress, and what was queued for them); all of
    them are readable without repair, and PyAV decodes every CompressedVideo message of
    the log's whole chunks."""
    import av
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    seq = load_sequence(data_root / "vot" / "yamaha", dataset="vot")
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "track", str(seq.path), "--init-from",
                             str(seq.path / "groundtruth.txt"), "--out", str(out), "--model-dir", str(model_dir)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    csv_path = out / "track.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) > kill_after_rows:
            break
        time.sleep(0.05)
    proc.kill()
    proc.wait(timeout=30)
    rows = csv_rows(csv_path)
    assert kill_after_rows <= len(rows) < len(seq.frames)
    assert [int(r["frame"]) for r in rows] == list(range(len(rows)))
    second = 30  # frames: a folder's nominal rate
    assert len(rows) - second <= video_frames(out / "track.mp4") <= len(rows)
    states, topics, video = [], {}, []
    with (out / "track.mcap").open("rb") as f:
        with contextlib.suppress(EndOfFile):  # the chunk in progress was lost with the process
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message) and topics[record.channel_id] == "/hclt/state":
                    states.append(json.loads(record.data)["frame"])
                elif isinstance(record, Message) and topics[record.channel_id] == "/camera/image":
                    video.append(base64.b64decode(json.loads(record.data)["data"]))
    assert states == list(range(len(states))) and len(states) >= len(rows) - second
    # the H.264 stream up to the last whole chunk: every access unit decodes, from the first
    decoder = av.CodecContext.create("h264", "r")
    assert [len(decoder.decode(av.Packet(unit))) for unit in video] == [1] * len(video)
    assert len(video) >= len(rows) - second


@pytest.mark.parametrize(("choice", "jpegs"), [("jpeg", 12), ("4", 3), ("off", 0)])
def test_mcap_images_as_jpeg_every_nth_or_none(choice, jpegs, tmp_path, sample_dir, model_dir):
    """``--mcap-images jpeg`` logs the decoded frames as JPEG CompressedImage, ``N`` every
    N-th of them, ``off`` none; annotations and state are logged for every frame."""
    clip = sample_dir / "synthetic"
    out = tmp_path / "run"
    result = here("track", str(clip / "clip.mp4"), "--init-from", str(clip / "groundtruth_rect.txt"), "--out",
                  str(out), "--model-dir", str(model_dir), "--max-frames", "12", "--mcap-images", choice)
    assert result.returncode == 0, result.stderr
    with (out / "track.mcap").open("rb") as f:
        messages = [(schema.name, channel.topic, message) for schema, channel, message in
                    make_reader(f).iter_messages()]
    images = [m for name, topic, m in messages if topic == "/camera/image"]
    assert len(images) == jpegs and {name for name, topic, _ in messages if topic == "/camera/image"} <= {
        "foxglove.CompressedImage"}
    assert all(json.loads(m.data)["format"] == "jpeg" for m in images)
    assert sum(topic == "/hclt/state" for _, topic, _ in messages) == 12


def test_without_pyav_the_log_falls_back_to_jpeg_and_says_so(tmp_path, sample_dir, model_dir, monkeypatch):
    """No PyAV: the video is MPEG-4 Part 2, the MCAP log carries JPEG images, and one
    note says why; asking for ``--mcap-images video`` then is a one-line error."""
    from hclt_cli.io import h264

    monkeypatch.setattr(h264, "available", lambda: False)
    clip = sample_dir / "synthetic"
    out = tmp_path / "run"
    args = ("track", str(clip / "clip.mp4"), "--init-from", str(clip / "groundtruth_rect.txt"), "--out", str(out),
            "--model-dir", str(model_dir), "--max-frames", "6")
    status, stderr = hclt_here(*args)
    assert status == 0, stderr
    assert "note: MCAP images as JPEG: the H.264 stream needs PyAV" in stderr
    with (out / "track.mcap").open("rb") as f:
        names = [schema.name for schema, channel, _ in make_reader(f).iter_messages()
                 if channel.topic == "/camera/image"]
    assert names == ["foxglove.CompressedImage"] * 6
    assert load_strict(out / "report.json")["video_codec"] == "mp4v"
    status, stderr = hclt_here(*args, "--mcap-images", "video")
    assert status == 2 and stderr.strip().splitlines() == [
        "hclt: error: --mcap-images video: the H.264 stream needs PyAV with its H.264 encoder: "
        "pip install 'hclt[h264]'"]


BLURRED = frozenset(range(30, 45, 3))
"""The stand-in camera's frames blurred on purpose."""
LIVE_PARAMS = {"reconnect_attempts": 1, "reconnect_delay_s": 0.2, "delta_f": 60.0}
"""A dead stream gives up after one attempt; Δf as high as the camera's rate makes the
sampler take every frame whatever the tracking rate, so which frames reach the blur rule
does not depend on the machine's speed (the rate rule has its own tests, on scripted
frames, in test_sampler.py)."""


def camera_jpegs(sample_dir: Path) -> list[bytes]:
    """The stand-in camera's frames: the sample clip's first 70, :data:`BLURRED` blurred."""
    from mjpeg_server import jpegs_of

    capture = cv2.VideoCapture(str(sample_dir / "synthetic" / "clip.mp4"))
    frames = []
    while len(frames) < 70:
        ok, frame = capture.read()
        assert ok
        frames.append(cv2.GaussianBlur(frame, (0, 0), 3) if len(frames) in BLURRED else frame)
    return jpegs_of(frames)


def live_run(jpegs: list[bytes], monkeypatch: pytest.MonkeyPatch, run: Callable[[str], object]) -> object:
    """``run(url)`` on a fresh stand-in camera serving ``jpegs``, read on a clock that makes
    it a camera at 60 FPS (``io_clocks.CameraClock``), however fast the frames come."""
    from io_clocks import CameraClock
    from mjpeg_server import MjpegServer

    from hclt_cli import runner

    monkeypatch.setattr(runner, "SYSTEM_CLOCK", CameraClock(60.0))
    server = MjpegServer(jpegs)
    try:
        return run(server.url)
    finally:
        server.close()


def test_tracks_a_live_mjpeg_stream_and_ends_when_it_dies(tmp_path, sample_dir, model_dir, monkeypatch):
    """A camera stand-in: the sample clip served as MJPEG over loopback HTTP, a stretch
    blurred on purpose. hclt tracks it live through the sampler and ends cleanly, with
    the reason, when the server stops."""
    gt = (sample_dir / "synthetic" / "groundtruth_rect.txt").read_text().splitlines()[0]
    out = tmp_path / "live"
    args = [f"--param={name}={value}" for name, value in LIVE_PARAMS.items()]
    status, stderr = live_run(camera_jpegs(sample_dir), monkeypatch, lambda url: hclt_here(
        "track", url, "--init", gt, "--out", str(out), "--model-dir", str(model_dir), *args))
    assert status == 3, stderr  # complete outputs, but not the end asked for
    assert "hclt: warning:" in stderr and "Traceback" not in stderr
    report = load_strict(out / "report.json")
    counters = report["sampler"]
    assert report["end_reason"] == "stream ended after 1 reconnection attempts"
    # the frame read to open the stream is not tracked; every later one reaches the sampler
    assert counters["grabbed"] == 70 and counters["received"] == 69 and counters["sampled"] == 69
    assert counters["dropped_blur"] == len(BLURRED)
    assert counters["f_c"] == pytest.approx(60.0)
    rows = csv_rows(out / "track.csv")
    # live, a video encoder that falls behind drops its frames, and says how many
    assert len(rows) == report["frames"] == video_frames(out / "track.mp4") + report["sinks"]["video"]["images_dropped"]
    assert report["frames"] == counters["delivered"] == 69 - len(BLURRED)  # every frame let through was tracked
    assert report["params"]["observer"]["camera_motion"] is True  # on by default for live input
    assert report["clock"] == {"kind": "measured"}  # live, the tracker must keep up with real frames
    assert counters["lost_at_start"] is not None and counters["kept_up"] is True


def test_the_library_tracks_a_live_camera_as_hclt_track_does(tmp_path, sample_dir, model_dir, monkeypatch):
    """``hclt track`` and the library's ``track()`` run one runner: on the same stand-in
    camera they report the same sampler counters (the library's sampler too is told when
    tracking starts) and give the same boxes. The modelled scheduling clock makes the
    boxes a function of the frames alone."""
    from hclt_cli import track
    from hclt_cli.loop.record import DECISION_COLUMNS

    params = {**LIVE_PARAMS, "switching.clock": "modelled"}
    jpegs = camera_jpegs(sample_dir)
    gt = (sample_dir / "synthetic" / "groundtruth_rect.txt").read_text().splitlines()[0]
    status, stderr = live_run(jpegs, monkeypatch, lambda url: hclt_here(
        "track", url, "--init", gt, "--out", str(tmp_path / "cli"), "--model-dir", str(model_dir),
        *(f"--param={name}={value}" for name, value in params.items())))
    assert status == 3, stderr
    box = [float(v) for v in gt.split(",")]
    updates = live_run(jpegs, monkeypatch, lambda url: list(
        track(url, box, model_dir=model_dir, params=params, out=tmp_path / "library")))
    runs = {}
    for how in ("cli", "library"):
        report = load_strict(tmp_path / how / "report.json")
        runs[how] = (report["end_reason"], report["sampler"],
                     [{k: row[k] for k in DECISION_COLUMNS} for row in csv_rows(tmp_path / how / "track.csv")])
    assert runs["library"] == runs["cli"]
    sampler, rows = runs["cli"][1], runs["cli"][2]
    assert sampler["lost_at_start"] == 1 and sampler["delivered"] == len(rows) == len(updates)
    np.testing.assert_allclose([u.box.as_tuple() for u in updates], [[float(r[k]) for k in "xywh"] for r in rows],
                               atol=1e-3)  # the CSV's precision


@pytest.mark.parametrize("mcap_images", ["video", "jpeg"])
def test_tracks_several_targets_with_one_row_and_one_annotation_per_target(mcap_images, tmp_path, data_root,
                                                                           model_dir):
    """Two targets: the CSV's rows, the report's figures and the MCAP log's annotation and
    state messages per target; the log's images are the MP4's own H.264 stream (every
    target drawn in it, one encode) or, with ``--mcap-images jpeg``, JPEGs."""
    seq = load_sequence(data_root / "otb" / "Crossing")
    start = seq.gt[0]
    assert start is not None
    other = Box(20, 120, 40, 40)
    out = tmp_path / "run"
    result = here("track", str(seq.frames[0].parent), "--init", ",".join(f"{v:g}" for v in start.as_tuple()),
                  "--init", "20,120,40,40", "--max-frames", "20", "--out", str(out), "--model-dir", str(model_dir),
                  "--mcap-images", mcap_images)
    assert result.returncode == 0, result.stderr
    with (out / "track.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:2] == ["target", "frame"]
    assert [(r["target"], r["frame"]) for r in rows[:4]] == [("1", "0"), ("2", "0"), ("1", "1"), ("2", "1")]
    assert len(rows) == 40
    for row, box in zip(rows[:2], (start, other), strict=True):
        assert tuple(float(row[k]) for k in "xywh") == pytest.approx(box.as_tuple(), abs=1e-3)
    assert video_frames(out / "track.mp4") == 20
    report = load_strict(out / "report.json")
    assert [t["target"] for t in report["targets"]] == [1, 2]
    assert report["targets"][0]["init"] == pytest.approx(list(start.as_tuple()))
    rd_calls = sum(int(r["rd_calls"]) for r in rows)
    assert report["rd_calls_per_frame_all_targets"] == pytest.approx(rd_calls / 19)
    assert 0 <= report["frames_targets_stepped_at_once"] <= 19
    # two targets step at once where there are two cores, and each RD call may use every core
    # (the pc profile's one thread per call, times the group's threads: one per core)
    assert report["target_threads"] == min(2, os.cpu_count() or 1)
    assert report["rd_intra_op_threads"] == (os.cpu_count() or 1)
    assert sum(t["calls_per_frame"]["rd_calls"] * 19 for t in report["targets"]) == pytest.approx(rd_calls)
    with (out / "track.mcap").open("rb") as f:
        messages = [(schema.name, channel.topic, json.loads(message.data))
                    for schema, channel, message in make_reader(f).iter_messages()]
    annotations = [m for _, topic, m in messages if topic == "/hclt/annotations"]
    states = [m for _, topic, m in messages if topic == "/hclt/state"]
    images = [m for _, topic, m in messages if topic == "/camera/image"]
    assert len(annotations) == len(images) == 20 and len(states) == 40
    image_schemas = {name for name, topic, _ in messages if topic == "/camera/image"}
    if mcap_images == "video":
        import av

        assert image_schemas == {"foxglove.CompressedVideo"}
        decoder = av.CodecContext.create("h264", "r")
        pictures = [p.to_ndarray(format="bgr24") for m in images
                    for p in decoder.decode(av.Packet(base64.b64decode(m["data"])))]
        capture = cv2.VideoCapture(str(out / "track.mp4"))
        for picture in pictures:  # the MP4's pictures: one encode for both files
            ok, from_file = capture.read()
            assert ok and float(np.mean(np.abs(picture.astype(int) - from_file.astype(int)))) < 1
        assert len(pictures) == 20
    else:
        assert image_schemas == {"foxglove.CompressedImage"} and all(m["format"] == "jpeg" for m in images)
    assert [s["target"] for s in states[:4]] == [1, 2, 1, 2]
    texts = [t["text"] for t in annotations[0]["texts"]]
    assert len(texts) == 2 and texts[0].startswith("1 ") and texts[1].startswith("2 ")
    boxes = [p for p in annotations[0]["points"] if p["thickness"] == 2.0]
    assert len(boxes) == 2 and boxes[0]["outline_color"] != boxes[1]["outline_color"]


def test_a_file_run_searches_inline_so_a_lost_target_gives_the_same_rows_every_run(tmp_path, data_root, model_dir):
    """A box on the background: the target is soon LOST and the distracted search runs.
    For a file the search runs inside the step (``recovery.worker=inline`` unless asked
    otherwise), so two runs write the same rows whatever the machine did meanwhile."""
    seq = load_sequence(data_root / "otb" / "Crossing")
    rows = []
    for run in ("a", "b"):
        out = tmp_path / run
        result = here("track", str(seq.path), "--init", "20,120,40,40", "--out", str(out),
                      "--model-dir", str(model_dir), "--no-video", "--no-mcap")
        assert result.returncode == 0, result.stderr
        rows.append([{k: v for k, v in row.items() if not k.startswith("t_")} for row in csv_rows(out / "track.csv")])
        assert load_strict(out / "report.json")["params"]["recovery"]["worker"] == "inline"
    assert any(r["recovery_active"] in ("1", "True", "true") for r in rows[0])
    assert rows[0] == rows[1]
