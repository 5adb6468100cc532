"""The switching module: interleaving N, the quality gate, fixed share."""

import pytest

from hclt_cli.loop.budget import RDBudget
from hclt_cli.loop.switching import Choice, Switch, interleave_interval
from hclt_cli.params import SwitchingParams


def test_interleave_interval_formula():
    # t_RD = 50 ms, t_FD = 5 ms, τ = 20 ms: N = ceil(45 / 15) = 3
    assert interleave_interval(0.050, 0.005, 0.020, 100) == 3
    # 46 / 15 = 3.07 → 4
    assert interleave_interval(0.051, 0.005, 0.020, 100) == 4
    # RD alone meets τ: every frame
    assert interleave_interval(0.010, 0.002, 0.020, 100) == 1
    # τ not reachable even by FD: the cap
    assert interleave_interval(0.050, 0.030, 0.020, 7) == 7
    assert interleave_interval(0.5, 0.005, 0.020, 7) == 7


def _run(switch: Switch, frames: int, q: float = 1.0) -> list[Choice]:
    return [switch.choose(q).choice for _ in range(frames)]


def test_schedule_runs_one_rd_per_interval():
    sw = Switch(SwitchingParams(f_target=50.0))  # τ = 20 ms
    sw.observe(1, 0.050)
    sw.observe(0, 0.005)
    assert sw.interval() == 3
    assert _run(sw, 6) == [Choice.FD, Choice.FD, Choice.RD, Choice.FD, Choice.FD, Choice.RD]


def test_time_ema():
    sw = Switch(SwitchingParams(time_ema=0.9))
    sw.observe(1, 0.010)
    sw.observe(1, 0.020)
    assert sw.t_rd == pytest.approx(0.011)


def test_the_narrower_check_pays_where_the_usual_one_misses_a_frame_and_it_does_not():
    """At 60 FPS (16.7 ms) a usual 18 ms RD step misses the next frame; a narrower one,
    estimated from the crop's area (0.75² of the RD's share of the step) until one is
    timed, does not. A timed narrower step replaces the estimate and leaves ``t_RD``
    alone; at 120 FPS (8.3 ms) it misses frames too, and at 30 FPS the usual one fits."""
    sw = Switch(SwitchingParams(f_target=60.0))
    assert not sw.narrow_pays(0.75)  # nothing timed yet
    sw.observe(0, 0.002)
    sw.observe(1, 0.018)  # estimate: 2 + 16 · 0.5625 = 11 ms
    assert sw.narrow_pays(0.75) and not sw.narrow_pays(0.99)
    sw.observe(1, 0.016, narrow_calls=1)
    assert sw.t_rd == pytest.approx(0.018) and sw.t_narrow == pytest.approx(0.016)
    assert sw.narrow_pays(0.75)  # 16 ms fits in 16.7
    fast = Switch(SwitchingParams(f_target=120.0))
    fast.observe(0, 0.002)
    fast.observe(1, 0.018)
    assert not fast.narrow_pays(0.75)  # 11 ms misses frames at 8.3 ms too
    slow = Switch(SwitchingParams(f_target=30.0))
    slow.observe(1, 0.018)
    assert not slow.narrow_pays(0.75)  # 18 ms fits in 33 ms


def test_quality_gate_hysteresis():
    sw = Switch(SwitchingParams(f_target=50.0, tau_low=0.4, tau_high=0.65, schedule="speed"))
    sw.observe(1, 0.050)
    sw.observe(0, 0.005)
    assert sw.choose(0.39).reason == "gate"
    assert sw.choose(0.6).reason == "gate"  # between τ_low and τ_high: still gated
    assert sw.choose(0.65).reason == "gate"  # must exceed τ_high
    d = sw.choose(0.66)
    assert d.reason == "schedule" and not sw.gated


def test_fixed_share_spreads_rd_frames():
    sw = Switch(SwitchingParams(rd_share=1 / 3))
    choices = _run(sw, 30)
    assert choices.count(Choice.RD) == 10
    assert choices[:3] == [Choice.FD, Choice.FD, Choice.RD]


def test_fixed_share_holds_under_low_quality():
    """The gate would add RD frames wherever Q_t is low; a fixed share is an ablation
    of the RD budget and must keep it."""
    sw = Switch(SwitchingParams(rd_share=1 / 3, tau_low=0.4))
    choices = [sw.choose(0.1) for _ in range(30)]
    assert [d.choice for d in choices].count(Choice.RD) == 10
    assert {d.reason for d in choices} == {"share"}


def test_fd_run_is_capped():
    sw = Switch(SwitchingParams(rd_share=0.01, max_fd_run=4))
    choices = _run(sw, 10)
    assert choices[4] == Choice.RD and choices[9] == Choice.RD


def test_modes():
    assert set(_run(Switch(SwitchingParams(mode="rd-only")), 5)) == {Choice.RD}
    assert set(_run(Switch(SwitchingParams(mode="fd-only")), 5)) == {Choice.FD}


# -- the economy schedule ------------------------------------------------------------------

def _economy(**values) -> Switch:
    sw = Switch(SwitchingParams(schedule="economy", **values))
    sw.observe(1, 0.004)  # the RD keeps up with 30 FPS: the speed rule allows every frame
    sw.observe(0, 0.0003)
    return sw


def test_economy_starts_on_the_rd_and_probes_the_fd_after_three_rd_frames():
    sw = _economy()
    assert _run(sw, 4) == [Choice.RD, Choice.RD, Choice.RD, Choice.FD]


def test_economy_lengthens_fd_runs_on_agreement_and_halves_them_on_disagreement():
    sw = _economy(max_fd_run=10)
    sw.economy_interval = 2
    for n in (3, 4, 5):
        sw.agreement(True)
        assert sw.economy_interval == n
    assert _run(sw, 5) == [Choice.FD] * 4 + [Choice.RD]
    sw.agreement(False)
    assert sw.economy_interval == 2
    sw.fallback(True)  # the FD doubted a detection: also halves
    assert sw.economy_interval == 1


def test_economy_runs_are_capped_by_max_fd_run():
    sw = _economy(max_fd_run=3)
    for _ in range(10):
        sw.agreement(True)
    assert sw.economy_interval == 4
    assert _run(sw, 8) == [Choice.FD, Choice.FD, Choice.FD, Choice.RD] * 2


def test_economy_never_runs_the_rd_more_often_than_the_speed_rule_allows():
    sw = Switch(SwitchingParams(schedule="economy", f_target=50.0))  # τ = 20 ms
    sw.observe(1, 0.050)
    sw.observe(0, 0.005)  # speed rule: N = 3
    assert sw.interval() == 3 and sw.economy_interval == 1
    assert _run(sw, 6) == [Choice.FD, Choice.FD, Choice.RD] * 2


def test_economy_yields_to_the_quality_gate_and_to_ablation_modes():
    sw = _economy()
    sw.economy_interval = 5
    assert sw.choose(0.1).reason == "gate"
    assert not Switch(SwitchingParams(schedule="economy", rd_share=0.3)).economy
    assert not Switch(SwitchingParams(schedule="economy", mode="rd-only")).economy


def test_a_reset_makes_the_fd_earn_its_runs_again():
    sw = _economy()
    sw.economy_interval = 6
    sw.reset()
    assert sw.economy_interval == 1


def _budget_switch(**values) -> Switch:
    params = SwitchingParams(**{"schedule": "budget", "rd_budget": 0.25, **values})
    return Switch(params, RDBudget(params.rd_budget, params.rd_budget_window))


def test_a_half_due_re_anchoring_taken_early_moves_the_schedule_and_keeps_its_rate():
    """The budget schedule re-anchors every 10 frames at 0.25 (0.1 of credit a frame):
    from half its credit on, a call taken early (beside another target's RD) resets the
    FD run and spends the credit the schedule's own call would have, so the next one is
    a whole interval later and the calls stay one per 10 frames (the longest FD run out
    of the way)."""
    sw = _budget_switch(max_fd_run=100)
    due = []
    for _ in range(5):
        assert sw.choose(1.0).choice is Choice.FD
        due.append(sw.early_due)
    assert due == [False, False, False, False, True]
    assert sw.take_early() and sw.since_rd == 0 and not sw.early_due
    choices = []
    for _ in range(100):
        choices.append(sw.choose(1.0).choice)
        if sw.early_due:
            assert sw.take_early()
            choices[-1] = Choice.RD
    assert choices.count(Choice.RD) == 10


def test_the_longest_fd_run_makes_a_re_anchoring_due_at_its_half_and_other_schedules_never():
    """By the longest FD run (RD every 10 frames here; the credit alone would take 250),
    a re-anchoring is due from the fifth FD frame on; taken early at every chance the
    calls are at most twice the schedule's own."""
    slow = {"rd_budget": 0.01, "max_fd_run": 9, "rd_budget_window": 3000}
    sw = _budget_switch(**slow)
    due = []
    for _ in range(6):
        sw.choose(1.0)
        due.append(sw.early_due)
    assert due == [False, False, False, False, True, True]  # since_rd ≥ half of 10
    alone, eager = _budget_switch(**slow), _budget_switch(**slow)
    calls = {"alone": 0, "eager": 0}
    for _ in range(100):
        calls["alone"] += alone.choose(1.0).choice is Choice.RD
        calls["eager"] += eager.choose(1.0).choice is Choice.RD
        if eager.early_due:
            calls["eager"] += eager.take_early()
    assert calls["alone"] == 10 and 10 < calls["eager"] <= 20
    for params in (SwitchingParams(schedule="economy"), SwitchingParams(rd_share=0.5),
                   SwitchingParams(schedule="budget", mode="fd-only")):
        other = Switch(params)
        for _ in range(12):
            other.choose(1.0)
            assert not other.early_due
