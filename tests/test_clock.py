"""The scheduling clock: modelled costs make the schedule a function of the frames alone."""

import pytest

from hclt_cli.loop.clock import MeasuredClock, ModelledClock, modelled_clock
from hclt_cli.loop.switching import Choice, Switch
from hclt_cli.params import SwitchingParams


def test_measured_clock_passes_the_wall_time_through():
    clock = MeasuredClock()
    assert not clock.modelled
    assert clock.step_seconds(1, 1, 0.0123) == 0.0123
    assert clock.describe() == {"kind": "measured"}


def test_modelled_clock_charges_fixed_costs_whatever_the_step_took():
    clock = ModelledClock(rd_ms=20.0, fd_ms=2.0, loop_ms=0.5)
    assert clock.modelled
    assert clock.step_seconds(1, 0, 0.9) == pytest.approx(0.0205)
    assert clock.step_seconds(0, 1, 0.0001) == pytest.approx(0.0025)
    # a fallback frame ran both detectors
    assert clock.step_seconds(1, 1, 5.0) == pytest.approx(0.0225)
    # every RD call is charged: a LOST frame with the loop's search, a candidate and a tile
    assert clock.step_seconds(3, 1, 5.0) == pytest.approx(0.0625)


def test_later_cost_tables_override_earlier_ones_and_name_their_source():
    clock = modelled_clock([("profile pc", {"vittrack": 4.0, "kcf": 0.3, "loop": 1.0}),
                            ("calibration board.json", {"vittrack": 9.0})], "vittrack", "kcf")
    assert clock.describe() == {"kind": "modelled", "rd_ms": 9.0, "fd_ms": 0.3, "loop_ms": 1.0, "narrow_ms": None,
                                "sources": {"rd": "calibration board.json", "fd": "profile pc",
                                            "loop": "profile pc"}}


def test_a_narrow_rd_call_is_charged_its_own_cost_and_a_usual_one_where_none_is_given():
    clock = modelled_clock([("profile pc", {"lightfc": 17.0, "lightfc-narrow": 10.0, "kcf": 0.3})], "lightfc", "kcf")
    assert clock.describe()["narrow_ms"] == 10.0
    # a doubt checked narrowly: the FD's call and one narrow RD call
    assert clock.step_seconds(1, 1, 5.0, narrow_calls=1) == pytest.approx(0.0103)
    assert clock.step_seconds(2, 1, 5.0, narrow_calls=1) == pytest.approx(0.0273)
    unpriced = modelled_clock([("profile pc", {"vittrack": 4.0, "kcf": 0.3})], "vittrack", "kcf")
    assert unpriced.step_seconds(1, 1, 5.0, narrow_calls=1) == unpriced.step_seconds(1, 1, 5.0)
    # a board that timed the RD but not its narrow calls: the profile's narrow cost is not the board's
    board = modelled_clock([("profile pc", {"lightfc": 17.0, "lightfc-narrow": 10.0, "kcf": 0.3}),
                            ("calibration board.json", {"lightfc": 40.0})], "lightfc", "kcf")
    assert board.describe()["narrow_ms"] is None
    assert board.step_seconds(1, 0, 5.0, narrow_calls=1) == pytest.approx(0.040)


def test_a_cost_no_table_has_is_measured_at_start_up_and_then_frozen():
    clock = modelled_clock([("profile pc", {"kcf": 0.3})], "new-rd", "kcf")
    assert clock.describe()["rd_ms"] is None  # nothing measured yet
    for seconds in (0.030, 0.010, 0.020):
        clock.seed(Choice.RD, seconds)
    clock.seed(Choice.FD, 9.0)  # the FD has a cost: its seed is ignored
    assert clock.step_seconds(1, 0, 1.0) == pytest.approx(0.020)  # the median, frozen
    clock.seed(Choice.RD, 0.5)  # later measurements change nothing
    assert clock.step_seconds(1, 1, 1.0) == pytest.approx(0.0203)
    described = clock.describe()
    assert described["rd_ms"] == pytest.approx(20.0) and described["sources"]["rd"] == "measured at start-up"


def test_with_a_modelled_clock_the_schedule_does_not_depend_on_the_measured_times():
    """Two switches fed wildly different wall times through the same modelled clock
    choose the same detectors frame for frame."""
    def run(wall: float) -> list[Choice]:
        clock = ModelledClock(rd_ms=50.0, fd_ms=5.0, loop_ms=0.0)
        switch = Switch(SwitchingParams(f_target=50.0, schedule="speed"))
        for seeded in (Choice.RD, Choice.FD):  # as HCLTracker.init seeds them
            calls = (1, 0) if seeded is Choice.RD else (0, 1)
            switch.observe(calls[0], clock.step_seconds(*calls, wall))
        choices = []
        for k in range(20):
            choice = switch.choose(1.0).choice
            choices.append(choice)
            calls = (1, 0) if choice is Choice.RD else (0, 1)
            switch.observe(calls[0], clock.step_seconds(*calls, wall * (k + 1)))
        return choices
    assert run(0.001) == run(0.5)
    assert run(0.001).count(Choice.RD) < 20  # the modelled RD is too slow for 50 FPS


def test_a_board_calibration_sets_the_costs_a_host_schedules_with(tmp_path):
    """--device rk3588 with a board's calibration file: the board's measured costs, not the
    profile's estimates, drive the modelled clock."""
    from hclt_cli.device.calibration import Calibration, load_calibration, save_calibration
    from hclt_cli.trackers import TrackerBuilder

    path = tmp_path / "board.json"
    save_calibration(Calibration({"dft64": 0.05}, {}, {"soc": "rk3588"}, "rk3588",
                                 detector_ms={"nanotrack-v2": 9.5, "kcf": 1.2, "loop": 2.5}), path)
    assert load_calibration(path).detector_ms["nanotrack-v2"] == 9.5
    builder = TrackerBuilder(profile="rk3588", calibration=path)
    described = builder.clock(builder.hybrid_params("hclt:nanotrack-v2")).describe()
    assert (described["rd_ms"], described["fd_ms"], described["loop_ms"]) == (9.5, 1.2, 2.5)
    assert set(described["sources"].values()) == {f"calibration {path}"}
    estimated = TrackerBuilder(profile="rk3588").clock(builder.hybrid_params("hclt:nanotrack-v2")).describe()
    assert estimated["sources"]["rd"] == "profile rk3588" and estimated["rd_ms"] != 9.5
