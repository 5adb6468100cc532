"""What a real-time evaluation charges each tracker's step: the profile's (or a board's
calibration's) costs per detector call and loop step, and the frame's decoding per
megapixel; trackers without a modelled cost are refused by name."""

from __future__ import annotations

import pytest

from hclt_cli.device.calibration import Calibration, save_calibration
from hclt_cli.errors import ConfigError
from hclt_cli.eval.step_costs import step_costs
from hclt_cli.geometry import Box
from hclt_cli.loop.record import FrameRecord
from hclt_cli.params import load_profile
from hclt_cli.trackers import TrackerBuilder
from hclt_cli.tracking import TrackResult

PC = load_profile("pc").costs
DECODE_720P = PC["decode_per_megapixel"] * 1280 * 720 / 1e6
SHAPE_720P = (720, 1280, 3)


def _result(record: FrameRecord | None = None, **info) -> TrackResult:
    return TrackResult(Box(0, 0, 1, 1), 1.0, 0.0, info, record=record)


def test_a_detector_alone_costs_its_call_and_the_frame_s_decoding():
    costs = step_costs("lightfc", TrackerBuilder())
    assert costs.step_seconds(_result(), SHAPE_720P) * 1000 == pytest.approx(PC["lightfc"] + DECODE_720P)
    assert costs.step_seconds(_result(), (240, 320, 3)) < costs.step_seconds(_result(), SHAPE_720P)
    assert step_costs("kcf", TrackerBuilder()).step_seconds(_result(), SHAPE_720P) * 1000 == pytest.approx(
        PC["kcf"] + DECODE_720P)


def test_the_hybrid_pays_every_call_its_step_made_and_the_loop():
    costs = step_costs("hclt:vittrack", TrackerBuilder())
    record = FrameRecord(5, rd_calls=3, fd_calls=1)
    expected = PC["loop"] + 3 * PC["vittrack"] + PC["kcf"] + DECODE_720P
    assert costs.step_seconds(_result(record=record), SHAPE_720P) * 1000 == pytest.approx(expected)
    fd_only = FrameRecord(6, rd_calls=0, fd_calls=1)
    assert costs.step_seconds(_result(record=fd_only), SHAPE_720P) * 1000 == pytest.approx(
        PC["loop"] + PC["kcf"] + DECODE_720P)
    assert costs.init_seconds(SHAPE_720P) * 1000 == pytest.approx(PC["loop"] + PC["vittrack"] + PC["kcf"] + DECODE_720P)


def test_a_narrow_rd_call_of_the_hybrid_is_charged_the_narrow_cost():
    costs = step_costs("hclt:lightfc", TrackerBuilder())
    doubt = FrameRecord(5, rd_calls=1, fd_calls=1, rd_doubt=1, rd_narrow=1)
    assert costs.step_seconds(_result(record=doubt), SHAPE_720P) * 1000 == pytest.approx(
        PC["loop"] + PC["lightfc-narrow"] + PC["kcf"] + DECODE_720P)
    assert PC["lightfc-narrow"] < PC["lightfc"]


def test_the_sparse_baselines_pay_the_rd_on_its_frames_and_the_fd_or_nothing_between():
    skip = step_costs("skip:lightfc[share=0.5]", TrackerBuilder())
    between = step_costs("interleave:lightfc[share=0.5]", TrackerBuilder())
    assert skip.step_seconds(_result(rd_frame=True), SHAPE_720P) * 1000 == pytest.approx(PC["lightfc"] + DECODE_720P)
    assert skip.step_seconds(_result(rd_frame=False), SHAPE_720P) * 1000 == pytest.approx(DECODE_720P)
    assert between.step_seconds(_result(rd_frame=False), SHAPE_720P) * 1000 == pytest.approx(PC["kcf"] + DECODE_720P)


def test_a_board_s_calibration_replaces_the_profile_s_estimates(tmp_path):
    path = tmp_path / "board.json"
    save_calibration(Calibration({"dft64": 0.05}, {}, {"soc": "rk3588"}, "rk3588",
                                 detector_ms={"nanotrack-v2": 21.0, "decode_per_megapixel": 6.0}), path)
    costs = step_costs("nanotrack-v2", TrackerBuilder(profile="rk3588", calibration=path))
    assert costs.step_seconds(_result(), SHAPE_720P) * 1000 == pytest.approx(21.0 + 6.0 * 0.9216)
    assert costs.describe()["sources"] == {"decode": f"calibration {path}", "rd": f"calibration {path}"}
    estimated = step_costs("hclt:nanotrack-v2", TrackerBuilder(profile="rk3588"))
    assert estimated.describe()["rd_ms"] == load_profile("rk3588").costs["nanotrack-v2"]


@pytest.mark.parametrize(("name", "profile", "message"), [
    ("cv2-nano", "pc", "cv2-nano has no modelled cost"),
    ("lightfc", "rk3588", "no cost for lightfc"),
    ("hclt:lightfc", "rk3588", "no cost for lightfc"),
    ("interleave:vittrack[share=0.5]", "rk3588", "no cost for vittrack"),
    ("hclt:vittrack[clock=measured]", "pc", "clock=measured"),
])
def test_a_tracker_without_a_modelled_cost_is_refused_by_name(name, profile, message):
    with pytest.raises(ConfigError, match=message):
        step_costs(name, TrackerBuilder(profile=profile))


def test_a_profile_without_a_decode_cost_is_refused(tmp_path):
    profile = tmp_path / "board.toml"
    profile.write_text("[costs]\nkcf = 1.0\n")
    with pytest.raises(ConfigError, match="decode_per_megapixel"):
        step_costs("kcf", TrackerBuilder(profile=str(profile)))
