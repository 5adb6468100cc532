"""Reference kernels, calibration files, estimates and their provenance, and the
per-stage report — all without a board: the board side is a fabricated calibration."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from hclt_cli.device.calibration import Calibration, load_calibration, save_calibration
from hclt_cli.device.estimate import (
    UNAVAILABLE,
    Estimate,
    calibrated_estimator,
    default_estimator,
)
from hclt_cli.device.kernels import REFERENCE_KERNELS, run_reference_kernels
from hclt_cli.device.report import StageSamples, assemble_report, stats
from hclt_cli.errors import InputError

BAND_A76 = "estimated(factor 3.3–3.8×, ncnn RK3588 benchmark)"

BOARD = Calibration(
    kernels_ms={"dft64": 0.05, "lk30": 2.0, "crop255": 0.6, "backbone255": 6.0},
    npu_ms={"rd_search": 2.4, "rd_head": 1.1},
    device={"soc": "rk3588", "board_model": "Radxa ROCK 5B"},
    profile="rk3588",
    created="2026-12-01T10:20:30+00:00",
)
HOST = {"dft64": 0.01, "lk30": 0.5, "crop255": 0.2, "backbone255": 1.5}


def test_reference_kernels_time_every_kernel_single_threaded(model_dir: Path):
    cv2.setNumThreads(2)
    times = run_reference_kernels(model_dir / "nanotrack_v2" / "backbone.onnx", repeats=5, warmup=1)
    assert set(times) == set(REFERENCE_KERNELS)
    assert all(0 < ms < 1000 for ms in times.values())
    assert times["backbone255"] > times["dft64"]  # a CNN costs more than a 64² FFT
    assert cv2.getNumThreads() == 2  # restored


def test_without_a_backbone_the_cnn_kernel_is_left_out():
    assert set(run_reference_kernels(repeats=3, warmup=0)) == {"dft64", "lk30", "crop255"}


def test_calibration_round_trip(tmp_path: Path):
    path = tmp_path / "cal" / "rock5b.json"
    save_calibration(BOARD, path)
    assert json.loads(path.read_text())["format"] == "hclt-calibration"
    loaded = load_calibration(path)
    assert loaded == BOARD and loaded.date == "2026-12-01"


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("not json", "is not JSON"),
        ('{"format": "other"}', "is not an hclt calibration file"),
        ('{"format": "hclt-calibration", "version": 9}', "has version 9"),
        ('{"format": "hclt-calibration", "version": 1, "kernels_ms": {}}', "lacks 'npu_ms'"),
    ],
)
def test_bad_calibration_files_are_one_line_input_errors(
    tmp_path: Path, content: str, message: str
):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(InputError, match=message) as err:
        load_calibration(path)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("case", ["binary", "latin-1", "Infinity", "1e999", "nested"])
def test_a_calibration_that_is_not_strict_json_is_one_line_before_the_run(tmp_path: Path, case: str,
                                                                           sample_dir: Path, model_dir: Path):
    """Through load_calibration, HybridTracker(calibration=) and hclt track: a binary or
    non-UTF-8 file, an infinite cost (which stalled the modelled clock after a frame) and
    JSON nested past Python's recursion limit."""
    import contextlib
    import io

    import hclt_cli
    from hclt_cli.cli import main

    path = tmp_path / "cal.json"
    save_calibration(BOARD, path)
    data = path.read_text()
    content = {"binary": bytes(range(256)), "latin-1": data.replace('"rk3588"', '"r\u00e9"').encode("latin-1"),
               "Infinity": data.replace('"detector_ms": {}', '"detector_ms": {"lightfc": Infinity}').encode(),
               "1e999": data.replace('"detector_ms": {}', '"detector_ms": {"lightfc": 1e999}').encode(),
               "nested": b"[" * 100_000 + b"]" * 100_000}[case]
    path.write_bytes(content)
    with pytest.raises(InputError) as err:
        load_calibration(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    with pytest.raises(InputError):
        hclt_cli.HybridTracker(calibration=path, model_dir=model_dir)
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr), pytest.raises(SystemExit) as exit_:
        main(["track", str(sample_dir / "synthetic" / "clip.mp4"), "--init", "166,153,44,32", "--calibration",
              str(path), "--out", str(tmp_path / "run"), "--model-dir", str(model_dir)])
    assert exit_.value.code == 2 and stderr.getvalue().count("\n") == 1, stderr.getvalue()
    assert not (tmp_path / "run").exists()


def test_non_positive_times_are_refused(tmp_path: Path):
    path = tmp_path / "cal.json"
    save_calibration(BOARD, path)
    data = json.loads(path.read_text())
    data["kernels_ms"]["lk30"] = 0
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="non-positive or infinite times for lk30"):
        load_calibration(path)


def test_default_band_for_cpu_and_nothing_for_the_npu():
    a76 = default_estimator()
    assert a76.estimate("crop", "cpu", "crop255", 10.0) == Estimate(33.0, 38.0, BAND_A76)
    assert a76.estimate("rd_search", "npu", None, 1.5) == Estimate(None, None, UNAVAILABLE)
    a55 = default_estimator("A55").estimate("fd", "cpu", "dft64", 2.0)
    assert (a55.low_ms, a55.high_ms) == (22.0, 26.0)
    assert a55.provenance == "estimated(factor 11–13×, ncnn RK3588 benchmark)"


def test_calibrated_ratios_per_kernel_and_board_measured_npu(tmp_path: Path):
    source = tmp_path / "rock5b.json"
    est = calibrated_estimator(BOARD, HOST, source)
    cited = f"estimated(calibration {source}, 2026-12-01)"
    crop = est.estimate("crop", "cpu", "crop255", 0.4)
    assert crop.low_ms == crop.high_ms == pytest.approx(1.2) and crop.provenance == cited
    fd = est.estimate("fd", "cpu", "dft64", 0.1)
    assert fd.low_ms == pytest.approx(0.5)
    other = est.estimate("observer", "cpu", None, 1.0)  # geometric mean of 5, 4, 3, 4
    assert other.low_ms == pytest.approx(math.prod([5, 4, 3, 4]) ** 0.25)
    npu = est.estimate("rd_search", "npu", None, 1.53)  # the host time is ignored
    assert npu == Estimate(2.4, 2.4, f"board-measured(calibration {source}, 2026-12-01)")
    assert est.estimate("rd_template", "npu", None, 5.0).provenance == UNAVAILABLE


def test_a_kernel_only_the_host_timed_falls_back_to_the_mean_ratio(tmp_path: Path):
    board = Calibration({"dft64": 0.04, "lk30": 1.0}, {}, {}, "rk3588", "2026-12-01T00:00:00+00:00")
    est = calibrated_estimator(board, HOST, tmp_path / "c.json")
    assert est.estimate("rd", "cpu", "backbone255", 1.0).low_ms == pytest.approx(2.0 * 2.0**0.5)
    with pytest.raises(InputError, match="shares no reference kernel"):
        calibrated_estimator(Calibration({"x": 1.0}, {}, {}, "p"), HOST, tmp_path / "c.json")


STAGES = [
    StageSamples("crop", [0.0002, 0.0003, 0.0004, 0.0002], "cpu", "crop255"),
    StageSamples("rd_search", [0.0015, 0.0016, 0.0014, 0.0017], "npu"),
    StageSamples("fd", [0.0001, 0.0001, 0.0002, 0.0001], "cpu", "dft64"),
]
FRAMES = [0.0020, 0.0022, 0.0021, 0.0023]


def test_stats_are_numpy_percentiles_in_ms():
    samples = np.random.default_rng(3).gamma(2.0, 0.002, 500)
    s = stats(samples)
    p50, p95, p99 = np.percentile(samples * 1000, [50, 95, 99])
    assert s.count == 500 and s.mean_ms == pytest.approx(samples.mean() * 1000)
    assert (s.p50_ms, s.p95_ms, s.p99_ms) == pytest.approx((p50, p95, p99))
    assert s.p50_ms < s.p95_ms < s.p99_ms


def test_host_report_labels_every_number():
    report = assemble_report(
        STAGES, mode="host", frame_samples_s=FRAMES, estimator=default_estimator()
    )
    crop, rd, fd = report.stages
    assert {row.measured for row in (*report.stages, report.frame)} == {"host-measured"}
    assert crop.stats.p50_ms == pytest.approx(0.25)
    assert crop.estimate == Estimate(pytest.approx(0.825), pytest.approx(0.95), BAND_A76)
    assert rd.estimate == Estimate(None, None, UNAVAILABLE)  # never derived from host ORT time
    assert fd.estimate.provenance == BAND_A76
    assert report.frame.estimate.available is False
    assert "rd_search" in report.frame.estimate.provenance
    assert report.stage_sum_ms == pytest.approx(0.275 + 1.55 + 0.125)
    assert report.coverage == pytest.approx(1.95 / 2.15)
    assert report.fps == pytest.approx(1000 / 2.15)
    json.dumps(report.as_dict())


def test_with_a_calibration_the_frame_estimate_sums_the_stages(tmp_path: Path):
    source = tmp_path / "rock5b.json"
    save_calibration(BOARD, source)
    est = calibrated_estimator(load_calibration(source), HOST, source)
    report = assemble_report(STAGES, mode="host", frame_samples_s=FRAMES, estimator=est)
    crop, rd, fd = report.stages
    assert crop.estimate.low_ms == pytest.approx(0.25 * 3.0)
    assert rd.estimate.low_ms == 2.4 and rd.estimate.provenance.startswith("board-measured(")
    assert fd.estimate.low_ms == pytest.approx(0.1 * 5.0)
    assert report.frame.estimate == Estimate(
        pytest.approx(0.75 + 2.4 + 0.5),
        pytest.approx(0.75 + 2.4 + 0.5),
        "sum of the stage estimates",
    )
    assert str(source) in crop.estimate.provenance and "2026-12-01" in crop.estimate.provenance


def test_board_report_is_measured_and_refuses_estimates():
    report = assemble_report(STAGES, mode="board", frame_samples_s=FRAMES)
    assert all(row.measured == "board-measured" and row.estimate is None for row in report.stages)
    assert report.npu_medians() == {"rd_search": pytest.approx(1.55)}
    with pytest.raises(ValueError, match="only a board run"):
        assemble_report(STAGES, mode="host").npu_medians()
    with pytest.raises(ValueError, match="need no estimate"):
        assemble_report(STAGES, mode="board", estimator=default_estimator())


def test_a_stage_without_samples_is_a_bug():
    with pytest.raises(ValueError, match="'crop' has no samples"):
        assemble_report([StageSamples("crop", [])], mode="host")
    assert assemble_report(STAGES, mode="host").frame is None
