"""``hclt eval --realtime`` as a user runs it: the same files on an idle and a busy
machine, a tracker in time scoring what it scores without ``--realtime``, a board's
calibration changing what a slow tracker misses, per-frame stale flags, and one line for
a tracker it cannot score."""

from __future__ import annotations

import filecmp
import subprocess
import sys
from pathlib import Path

import pytest
from strict_json import load_strict

from hclt_cli.cli import main
from hclt_cli.device.calibration import Calibration, save_calibration
from hclt_cli.io.csv_log import read_records

pytestmark = pytest.mark.slow
FRAMES = 40


@pytest.fixture()
def small_root(tmp_path, data_root) -> Path:
    """Crossing (360×240) and wakeboard7 (1280×720), shortened to keep the test quick."""
    root = tmp_path / "data"
    for name in ("Crossing", "uav123_wakeboard7"):
        src = data_root / "otb" / name
        (root / name / "img").mkdir(parents=True)
        for frame in sorted((src / "img").iterdir())[:FRAMES]:
            (root / name / "img" / frame.name).symlink_to(frame.resolve())
        rows = (src / "groundtruth_rect.txt").read_text().splitlines()[:FRAMES]
        (root / name / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    return root


def _eval(root: Path, results: Path, model_dir: Path, trackers: str, *extra: str) -> None:
    """``hclt eval`` in this process (a process of its own would only add its start-up)."""
    main(["eval", "--root", str(root), "--trackers", trackers, "--results", str(results), "--model-dir",
          str(model_dir), "--no-plots", *extra])


def _timeline(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text().splitlines()[1:]]


def test_a_realtime_evaluation_on_a_busy_machine_writes_the_same_files(small_root, tmp_path, model_dir):
    idle, busy = tmp_path / "idle", tmp_path / "busy"
    # at 240 FPS (4.2 ms a frame) ViTTrack's RD steps are late and its FD steps in time
    _eval(small_root, idle, model_dir, "hclt:vittrack", "--realtime", "240")
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])  # keeps a core busy
    try:
        _eval(small_root, busy, model_dir, "hclt:vittrack", "--realtime", "240")
    finally:
        burner.kill()
        burner.wait()
    compared = 0
    for path in sorted(idle.rglob("*")):
        if path.is_file() and not path.name.endswith("_time.txt") and path.name != "report.json":
            twin = busy / path.relative_to(idle)
            assert twin.is_file() and filecmp.cmp(path, twin, shallow=False), path.relative_to(idle)
            compared += 1
    assert compared == 2 * 3 + 3  # boxes, timeline and records per sequence; a config, a lock, the reports' lock
    folder = idle / "realtime" / "240fps-grace0-pc" / "otb" / "hclt_vittrack"
    reports = [load_strict(d / "realtime" / "240fps-grace0-pc" / "otb" / "report.json") for d in (idle, busy)]
    assert reports[0]["realtime"] == reports[1]["realtime"]
    # the hybrid aims at the camera's rate: a usual ViTTrack step (4.2 ms) is late at 240 FPS
    assert reports[0]["hybrid_params"]["hclt:vittrack"]["switching"]["f_target"] == 240.0
    for seq in ("Crossing", "uav123_wakeboard7"):
        timeline = _timeline(folder / f"{seq}_realtime.csv")
        taken = [int(row[0]) for row in timeline if row[2] == "0"]
        assert 0 < FRAMES - len(taken) < FRAMES // 2, seq  # some frames missed, most taken
        # the hybrid was stepped on the frames it took, with their own indices
        assert [int(r["frame"]) for r in read_records(folder / f"{seq}_records.csv")] == taken
        # a stale frame repeats the box of the frame that answered it
        boxes = (folder / f"{seq}.txt").read_text().splitlines()
        for frame, _, stale, answer_of, *_ in timeline:
            assert (stale == "1") == (answer_of != frame) and boxes[int(frame)] == boxes[int(answer_of)]


def test_a_tracker_in_time_scores_what_it_scores_without_realtime(small_root, tmp_path, model_dir, capsys):
    trackers = "kcf,hclt:vittrack"
    plain, live = tmp_path / "plain", tmp_path / "live"
    _eval(small_root, plain, model_dir, trackers)
    capsys.readouterr()
    _eval(small_root, live, model_dir, trackers, "--realtime", "30")
    assert "Real time at 30 FPS" in capsys.readouterr().out
    folder = live / "realtime" / "30fps-grace0-pc" / "otb"
    for tracker in ("kcf", "hclt_vittrack"):
        for seq in ("Crossing", "uav123_wakeboard7"):
            assert filecmp.cmp(plain / "otb" / tracker / f"{seq}.txt", folder / tracker / f"{seq}.txt",
                               shallow=False), (tracker, seq)
    for seq in ("Crossing", "uav123_wakeboard7"):
        assert filecmp.cmp(plain / "otb" / "hclt_vittrack" / f"{seq}_records.csv",
                           folder / "hclt_vittrack" / f"{seq}_records.csv", shallow=False)
    report = load_strict(folder / "report.json")
    before = load_strict(plain / "otb" / "report.json")
    for name in ("kcf", "hclt:vittrack"):
        assert report["realtime"]["trackers"][name]["frames_missed"] == 0
        assert report["trackers"][name]["sequence_mean"] == before["trackers"][name]["sequence_mean"]
    assert report["realtime"]["setting"] == {"fps": 30.0, "grace": 0}


def test_the_user_s_target_rate_wins_over_the_camera_s(small_root, tmp_path, model_dir, capsys):
    """``--realtime FPS`` sets the hybrids' ``f_target`` to the camera's rate, but a rate
    the user gives stays, for every hybrid (``--param``) or one (its brackets)."""
    results = tmp_path / "results"
    _eval(small_root, results, model_dir, "hclt:vittrack,hclt:vittrack[f_target=50]", "--realtime", "60",
          "--sequences", "Crossing", "--param", "switching.rd_budget=0.3")
    report = load_strict(results / "realtime" / "60fps-grace0-pc" / "otb" / "report.json")
    rates = {name: p["switching"]["f_target"] for name, p in report["hybrid_params"].items()}
    assert rates == {"hclt:vittrack": 60.0, "hclt:vittrack[f_target=50]": 50.0}
    assert "the hybrids aim at the camera's 60 FPS" in capsys.readouterr().out
    given = tmp_path / "given"
    _eval(small_root, given, model_dir, "hclt:vittrack", "--realtime", "60", "--sequences", "Crossing",
          "--param", "f_target=45")
    report = load_strict(given / "realtime" / "60fps-grace0-pc" / "otb" / "report.json")
    assert report["hybrid_params"]["hclt:vittrack"]["switching"]["f_target"] == 45.0


def test_a_board_s_calibration_changes_what_a_slow_tracker_misses(small_root, tmp_path, model_dir, capsys):
    results = tmp_path / "results"
    args = ("--device", "rk3588", "--realtime", "30", "--sequences", "Crossing")
    _eval(small_root, results, model_dir, "nanotrack-v2", *args)
    folder = results / "realtime" / "30fps-grace0-rk3588" / "otb"
    estimated = load_strict(folder / "report.json")["realtime"]["trackers"]["nanotrack-v2"]
    assert estimated["frames_missed"] == 0  # 7 ms (the profile's estimate) + decoding, at 33 ms a frame
    board = tmp_path / "board.json"
    # a board 1.5 frame intervals slow: every other frame is missed
    save_calibration(Calibration({"dft64": 0.05}, {}, {"soc": "rk3588"}, "rk3588",
                                 detector_ms={"nanotrack-v2": 50.0}), board)
    capsys.readouterr()
    _eval(small_root, results, model_dir, "nanotrack-v2", *args, "--calibration", str(board))
    assert "1 to run" in capsys.readouterr().out  # the costs are part of the cache key
    calibrated = load_strict(folder / "report-2.json")["realtime"]  # another selection: the first report stays
    assert load_strict(folder / "report.json")["realtime"]["trackers"]["nanotrack-v2"] == estimated
    assert calibrated["trackers"]["nanotrack-v2"]["frames_missed"] == FRAMES // 2
    assert calibrated["trackers"]["nanotrack-v2"]["costs"]["rd_ms"] == 50.0
    assert calibrated["calibration"] == str(board)
    stale = [row[2] for row in _timeline(folder / "nanotrack-v2" / "Crossing_realtime.csv")]
    assert stale[:5] == ["0", "1", "0", "1", "0"]


def test_native_rates_and_trackers_it_cannot_score(small_root, tmp_path, model_dir, capsys):
    results = tmp_path / "results"
    _eval(small_root, results, model_dir, "kcf", "--realtime", "native", "--grace", "3", "--sequences", "Crossing")
    report = load_strict(results / "realtime" / "native-grace3-pc" / "otb" / "report.json")
    assert report["realtime"]["rates"]["Crossing"]["fps"] == 20.0  # no rate in OTB's files: VOT's default
    assert report["realtime"]["setting"] == {"fps": "native", "grace": 3}
    capsys.readouterr()
    for trackers, rate, message in (("kcf,cv2-nano", "60", "cv2-nano has no modelled cost"),
                                    ("kcf", "0", "--realtime expects a frame rate > 0")):
        with pytest.raises(SystemExit) as refused:
            main(["eval", "--root", str(small_root), "--trackers", trackers, "--results", str(tmp_path / "other"),
                  "--model-dir", str(model_dir), "--realtime", rate])
        err = capsys.readouterr().err
        assert refused.value.code == 2 and err.count("\n") == 1 and message in err
    assert not (tmp_path / "other").exists()
