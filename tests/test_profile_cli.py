"""``hclt profile`` as a user runs it: both profiles in host mode on the built-in sample
and on a real OTB sequence, the per-stage split checked against the measured frame time,
the labels on every number, a board calibration used for the estimates, and bad input.

The runs are bounded with ``--frames`` so the file stays well under a minute."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import hclt_process
import pytest
from rich.console import Console
from strict_json import load_strict

from hclt_cli.cli import main, profile_cmd
from hclt_cli.cli.profile_view import ProfileResult
from hclt_cli.detectors.base import Detection
from hclt_cli.device.calibration import Calibration, save_calibration
from hclt_cli.device.mode import ModeDecision
from hclt_cli.device.probe import CpuCluster, CpuFreqPolicy, DevfreqDevice, DeviceInfo, ThermalZone
from hclt_cli.device.profiling import (
    NOT_RUN,
    RD_INFERENCE,
    Call,
    StepTimes,
    Timed,
    a76_cpus,
    detector_costs,
    stage_samples,
)
from hclt_cli.device.report import StageSamples, assemble_report
from hclt_cli.geometry import Box
from hclt_cli.io.fps_report import RecordSummary
from hclt_cli.loop.record import FrameRecord
from hclt_cli.params import load_profile
from hclt_cli.run_stats import RunStats
from hclt_cli.timings import Timings

pytestmark = pytest.mark.slow

FRAMES = 40
COMMON = {"capture", "observer", "RD crop", RD_INFERENCE, "RD post-processing", "feature points",
          "quality", "drawing", "video writing", "csv writing"}
"""Stages every run of the loop has (the FD may never be chosen on a short run)."""


def hclt(*args: str) -> subprocess.CompletedProcess[str]:
    return hclt_process.hclt_here(*args)


def profile_run(tmp_path: Path, model_dir: Path, *args: str) -> tuple[dict, str]:
    out = tmp_path / "profile.json"
    result = hclt("profile", *args, "--frames", str(FRAMES), "--json", str(out),
                  "--model-dir", str(model_dir))
    assert result.returncode == 0, result.stderr
    return load_strict(out), result.stdout


def check_common(doc: dict, stdout: str) -> None:
    """What every host run must show: mode and why, every stage labelled with its
    percentiles, and stages that add up to the measured frame time."""
    assert doc["mode"]["mode"] == "host" and doc["mode"]["requested"] == "auto"
    assert any("not aarch64" in reason for reason in doc["mode"]["reasons"])
    assert "mode: host (the CPU is x86_64, not aarch64" in stdout
    names = {row["name"] for row in doc["stages"]}
    assert COMMON <= names, COMMON - names
    for row in (*doc["stages"], doc["frame"]):
        assert row["measured"] == "host-measured"
        s = row["stats"]
        assert 0 <= s["p50_ms"] <= s["p95_ms"] <= s["p99_ms"], row
        assert row["what"] or row["name"] == "frame"
    assert doc["frames"] == doc["frame"]["stats"]["count"] == FRAMES
    frame_mean = doc["frame"]["stats"]["mean_ms"]
    stage_sum = sum(row["per_frame_ms"] for row in doc["stages"])
    assert stage_sum == pytest.approx(doc["stage_sum_ms"])
    # Between the stage timers lies only bookkeeping: 3-5 % of a frame on a quiet host, up
    # to 11 % seen on a loaded one; a stage left out would be more (video writing alone is
    # about a fifth of a frame).
    assert abs(stage_sum - frame_mean) <= 0.15 * frame_mean, (stage_sum, frame_mean)
    assert 0.85 <= doc["coverage"] <= 1.0 + 1e-9
    assert doc["fps"] == pytest.approx(1000.0 / frame_mean)
    assert doc["rd_share"] + doc["fd_share"] == pytest.approx(1.0)
    assert doc["dropped_frames"] == 0 and doc["sampler"] is None
    assert "per-stage latency" in stdout and f"{doc['coverage']:.1%} of the measured" in stdout


def crossing(data_root: Path) -> list[str]:
    seq = data_root / "otb" / "Crossing"
    return [str(seq), "--init-from", str(seq / "groundtruth_rect.txt")]


def test_pc_on_the_sample_is_measured_here_without_estimates(tmp_path, model_dir):
    doc, stdout = profile_run(tmp_path, model_dir, "--device", "pc")
    check_common(doc, stdout)
    assert doc["profile"]["rd"] == "lightfc" and doc["runtime"]["backend"] == "onnxruntime"
    assert "clip.mp4" in doc["source"]["description"]
    # a pc profile targets this kind of machine: its host numbers are the answer
    assert doc["estimate_basis"] is None and doc["unavailable_off_board"] == []
    assert all(row["estimate"] is None for row in doc["stages"])
    assert next(r for r in doc["stages"] if r["name"] == RD_INFERENCE)["where"] == "cpu"


def test_pc_on_a_real_sequence(tmp_path, model_dir, data_root):
    doc, stdout = profile_run(tmp_path, model_dir, "--device", "pc", *crossing(data_root),
                              "--out", str(tmp_path / "run"))
    check_common(doc, stdout)
    assert "Crossing" in doc["source"]["description"]
    # writing is a stage users pay for: the outputs are the real ones
    assert (tmp_path / "run" / "track.mp4").stat().st_size > 0
    assert len((tmp_path / "run" / "track.csv").read_text().splitlines()) == FRAMES + 2


def test_rk3588_on_a_real_sequence_estimates_the_cpu_and_not_the_npu(tmp_path, model_dir, data_root):
    doc, stdout = profile_run(tmp_path, model_dir, "--device", "rk3588", *crossing(data_root))
    check_common(doc, stdout)
    assert doc["profile"]["backend"] == "rknn" and doc["runtime"]["backend"] == "onnxruntime"
    assert "onnxruntime here (the profile's rknn needs the board)" in stdout
    stages = {row["name"]: row for row in doc["stages"]}
    npu = stages[RD_INFERENCE]
    assert npu["where"] == "npu" and npu["estimate"]["low_ms"] is None
    assert npu["estimate"]["provenance"] == "unavailable off-board"
    for row in stages.values():
        if row["where"] == "cpu":
            est = row["estimate"]
            assert est["provenance"] == "estimated(factor 3.3–3.8×, ncnn RK3588 benchmark)"
            assert est["low_ms"] == pytest.approx(3.3 * row["stats"]["p50_ms"])
    assert doc["frame"]["estimate"]["low_ms"] is None
    assert "RD inference" in doc["frame"]["estimate"]["provenance"]
    assert "thermal throttling" in doc["unavailable_off_board"]
    assert "[1] estimated(factor 3.3–3.8×, ncnn RK3588 benchmark)" in stdout
    assert "RK3588 estimate: no frame time (RD inference unavailable off-board)" in stdout


def test_rk3588_on_the_sample_with_a_board_calibration(tmp_path, model_dir):
    calibration = tmp_path / "rock5b.json"
    save_calibration(Calibration({"dft64": 0.05, "lk30": 2.0, "crop255": 0.6, "backbone255": 6.0},
                                 {RD_INFERENCE: 2.5}, {"soc": "rk3588"}, "rk3588",
                                 "2026-12-01T10:00:00+00:00"), calibration)
    doc, stdout = profile_run(tmp_path, model_dir, "--device", "rk3588", "--calibration",
                              str(calibration))
    check_common(doc, stdout)
    cited = f"calibration {calibration}, 2026-12-01"
    stages = {row["name"]: row for row in doc["stages"]}
    assert stages[RD_INFERENCE]["estimate"] == {"low_ms": 2.5, "high_ms": 2.5,
                                                "provenance": f"board-measured({cited})"}
    assert stages["RD crop"]["estimate"]["provenance"] == f"estimated({cited})"
    frame = doc["frame"]["estimate"]
    assert frame["provenance"] == "sum of the stage estimates" and frame["low_ms"] > 2.5
    assert str(calibration) in doc["estimate_basis"] and "RK3588 estimate: " in stdout


def test_a_users_profile_with_fd_frames_splits_them_too(tmp_path, model_dir, data_root):
    """The built-in profiles pick the RD on every frame of these short clips; a user's
    profile with a fixed RD share exercises the FD's own row."""
    user = tmp_path / "third.toml"
    user.write_text('description = "RD on a third of the frames"\n[switching]\nrd_share = 0.33\n'
                    'fd_fallback_score = 0.0\n')
    doc, stdout = profile_run(tmp_path, model_dir, "--device", str(user), *crossing(data_root))
    check_common(doc, stdout)
    stages = {row["name"]: row for row in doc["stages"]}
    assert doc["profile"]["name"] == "third" and 0.2 < doc["rd_share"] < 0.5
    assert stages["FD detect"]["stats"]["count"] == pytest.approx(doc["fd_share"] * FRAMES, abs=1)
    assert stages[RD_INFERENCE]["per_frame_ms"] < stages[RD_INFERENCE]["stats"]["mean_ms"]
    assert "FD detect" not in doc["not_run"]


def test_list_shows_the_profiles_and_a_users_file(tmp_path):
    user = tmp_path / "jetson.toml"
    user.write_text('description = "my board"\n[runtime]\nrd = "nanotrack-v3"\nintra_op_threads = 4\n'
                    '[switching]\nf_target = 60.0\n')
    result = hclt("profile", "--list", "--device", str(user))
    assert result.returncode == 0, result.stderr
    out = result.stdout
    for text in ("pc", "rk3588", "jetson", "my board", "lightfc / kcf", "nanotrack-v2 / kcf",
                 "rknn", "onnxruntime", "0/1/2", "60 FPS", "30 FPS", "4 / 1"):
        assert text in out, text


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--device", "nope"], "unknown profile 'nope'"),
        (["--device", "pc", "/no/such/video.mp4", "--init", "1,2,3,4"], "no such file or directory"),
        (["--device", "pc", "/no/such/video.mp4"], "/no/such/video.mp4: no such file or directory"),
        (["--device", "pc", "--json", "/"], "--json / is a folder"),  # said before the run, not after
        (["--device", "pc", "--json", f"{__file__}/report.json"], f"{__file__} is a file, not a folder"),
        (["--device", "pc", "--init", "1,2,0,5"], "has no area"),
        (["--device", "pc", "--init", "1,2,x"], "--init:"),
        (["--device", "pc", "--mode", "board"], "--mode board is impossible here: the CPU is"),
        (["--device", "rk3588", "--save-calibration", "c.json"], "--save-calibration needs board mode"),
        (["--frames", "3"], "give a profile with --device"),
    ],
)
def test_bad_input_is_one_line_and_a_failure(capsys, args, message):
    with pytest.raises(SystemExit) as exit_:
        main(["profile", *args])
    err = capsys.readouterr().err.strip()
    assert exit_.value.code != 0
    assert message in err and err.count("\n") == 0 and err.startswith("hclt: error: ")


def test_a_missing_sample_is_named(capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(profile_cmd, "SAMPLE", tmp_path / "samples" / "clip.mp4")
    with pytest.raises(SystemExit):
        main(["profile", "--device", "pc"])
    err = capsys.readouterr().err
    assert f"the built-in sample {tmp_path / 'samples' / 'clip.mp4'} is not there" in err


class _Part:
    def __init__(self) -> None:
        self.rate = 0.0

    def detect(self, value: float) -> float:
        return value * 2

    def update(self, *, rate: float) -> None:
        self.rate = rate


def test_timed_forwards_everything_and_times_only_its_methods():
    part = _Part()
    timed = Timed(part, ("detect",))
    assert timed.detect(2.0) == 4.0
    timed.update(rate=0.5)
    timed.rate = 0.7  # attribute writes reach the part, too
    assert part.rate == 0.7
    (call,) = timed.take()
    assert call.method == "detect" and call.seconds >= 0 and timed.take() == []


def test_a_calibration_prices_the_rds_narrower_calls_apart():
    """The RD's calls over its narrower region (``search_scale`` below 1) are timed as
    such and priced as ``<rd>-narrow``, so that a board's calibration charges them what
    they cost there and its usual calls are not made to look cheaper."""

    class Part:
        def detect(self, frame, center, size, *, search_scale=1.0):
            return Detection(Box(0, 0, 1, 1), 1.0, 1.0)

    timed = Timed(Part(), ("detect",))
    timed.detect(None, (0, 0), (1, 1))
    timed.detect(None, (0, 0), (1, 1), search_scale=0.75)
    assert [c.narrow for c in timed.take()] == [False, True]
    steps = [StepTimes(FrameRecord(i, t_step_ms=ms + 1.0), [Call("detect", ms / 1000.0, narrow=narrow)],
                       [Call("detect", 0.0005)], [], [])
             for i, (ms, narrow) in enumerate([(17.0, False), (10.0, True), (18.0, False), (11.0, True)], 1)]
    costs = detector_costs(steps, "lightfc", "kcf")
    assert costs == pytest.approx({"lightfc": 17.5, "lightfc-narrow": 10.5, "kcf": 0.5, "loop": 0.5})


def test_each_second_of_a_step_lands_in_one_stage():
    """A fabricated step: the calls made inside the record's brackets are moved out of
    them, so the stages add up to exactly the brackets plus the sinks."""
    record = FrameRecord(1, t_predict_ms=0.5, t_detect_ms=8.0, t_feedforward_ms=1.0,
                         t_quality_ms=3.0, t_update_ms=4.0, t_step_ms=16.6)
    rd = [Call("detect", 0.007, {"crop_s": 0.001, "infer_s": 0.005})]
    fd = [Call("detect", 0.0008), Call("update", 0.002)]
    points = [Call("settle", 0.002), Call("reset", 0.0005)]
    step = StepTimes(record, rd, fd, points, [Call("step", 0.001)])
    stats = RunStats(capture_ms=Timings([2.0]), track_ms=Timings([17.0]),
                     sink_ms={"video": Timings([3.0]), "csv": Timings([0.5])}, frame_ms=Timings([22.5]))
    split = stage_samples(stats, [step], [1.0e-3], rd_where="npu", camera_motion=False)
    got = {s.name: s.samples_s[0] * 1000 for s in split.stages}
    assert got == pytest.approx({
        "capture": 2.0, "observer": 0.5 + 4.0 - 2.0 - 0.5 - 1.0, "RD crop": 1.0,
        RD_INFERENCE: 5.0, "RD post-processing": 1.0, "FD detect": 0.8, "FD re-training": 2.0,
        "feature points": 1.0 + 2.0 + 0.5, "quality": 3.0 - 2.0, "recovery": 1.0,
        "drawing": 1.0, "video writing": 2.0, "csv writing": 0.5})
    brackets = 0.5 + 4.0 + 1.0 + 3.0 + (7.0 + 0.8)  # the detect bracket's calls
    assert math.isclose(sum(got.values()), 2.0 + brackets + 3.0 + 0.5)
    assert next(s for s in split.stages if s.name == RD_INFERENCE).where == "npu"
    assert split.not_run == {"camera motion": NOT_RUN["camera motion"]}


def test_a_board_report_records_the_boards_state_and_estimates_nothing():
    """Board mode cannot run here; its presentation can: fabricated probe facts and
    samples, as a board run would hand them over."""
    device = DeviceInfo(
        machine="aarch64", compatible=("radxa,rock-5b", "rockchip,rk3588"),
        board_model="Radxa ROCK 5B", cpu_model="4× Cortex-A55 + 4× Cortex-A76",
        clusters=(CpuCluster("Cortex-A55", (0, 1, 2, 3)), CpuCluster("Cortex-A76", (4, 5, 6, 7))),
        cpufreq=(CpuFreqPolicy("policy4", (4, 5), "performance", 2256000, 2256000, 2400000),),
        npu=(DevfreqDevice("fdab0000.npu", "userspace", 1000000000, 1000000000),),
        thermal=(ThermalZone("thermal_zone0", "soc-thermal", 48.1),),
        rknnlite_version="2.3.2", librknnrt="/usr/lib/librknnrt.so", npu_driver="RKNPU driver: v0.9.6",
        rknn_sdk="librknnrt version: 2.3.2")
    assert a76_cpus(device) == (4, 5, 6, 7)
    stages = [StageSamples("capture", [0.004, 0.005], frames=2, what="x"),
              StageSamples(RD_INFERENCE, [0.002], "npu", frames=2, what="y")]
    report = assemble_report(stages, mode="board", frame_samples_s=[0.006, 0.006])
    summary = RecordSummary()
    summary.detectors.update({"RD": 1, "FD": 1})
    prof = load_profile("rk3588")
    result = ProfileResult(
        prof, prof.params(), prof.params().runtime.config(),
        ModeDecision("board", ("aarch64 rk3588 (Radxa ROCK 5B), NPU runtime initialised",)), "auto",
        device, (4, 5, 6, 7), 0.4, "camera 0", True, report, {}, summary, "--frames 2 reached",
        {"received": 40, "sampled": 30, "dropped_rate": 10, "dropped_blur": 2, "dropped_late": 1,
         "overwritten": 3}, None, "out/")
    console = Console(record=True, width=160)
    result.print(console)
    text = console.export_text()
    for line in ("mode: board (aarch64 rk3588", "RKNN SDK librknnrt version: 2.3.2",
                 "policy4 (CPUs 4,5) performance 2256/2256 MHz", "fdab0000.npu userspace 1000 MHz",
                 "soc-thermal 48.1 °C", "board-measured", "dropped frames (live sampler): 16"):
        assert line in text, line
    assert "estimate" not in text.lower()
    doc = result.as_dict()
    assert doc["dropped_frames"] == 16 and doc["unavailable_off_board"] == []
    assert doc["stage_sum_ms"] == pytest.approx(4.5 + 1.0)  # the RD ran on one frame of two
    assert report.npu_medians() == {RD_INFERENCE: pytest.approx(2.0)}
