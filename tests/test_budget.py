"""The RD budget: its rate and bursts, its priorities, and that the loop counts and pays
every RD call it makes, whatever asked for it."""

from __future__ import annotations

import numpy as np
import pytest

from hclt_cli.loop.budget import SEARCH_SHARE, TIER, Cause, RDBudget
from hclt_cli.loop.multi import TargetBudget
from hclt_cli.loop.switching import Choice, Switch
from hclt_cli.params import SwitchingParams


def _asking(budget: RDBudget, cause: Cause, frames: int) -> list[bool]:
    """``cause`` asks for one call on every frame: which were granted."""
    granted = []
    for _ in range(frames):
        budget.next_frame(budget.per_frame)
        granted.append(budget.grant(cause))
    return granted


def test_the_budget_grants_its_rate_on_average_and_spreads_the_calls():
    budget = RDBudget(0.25, window=8)  # two calls of credit at the start
    granted = _asking(budget, Cause.SCHEDULE, 400)
    assert sum(granted) == pytest.approx(0.25 * 400, abs=2)
    # once the start's credit is spent, one call every fourth frame, never two in a row
    steady = granted[20:]
    assert not any(a and b for a, b in zip(steady, steady[1:], strict=False))
    assert all(sum(steady[k:k + 4]) == 1 for k in range(0, len(steady) - 4, 4))


def test_no_span_of_frames_holds_more_than_its_share_and_a_window():
    budget = RDBudget(0.2, window=10)
    granted = _asking(budget, Cause.LOST, 300)  # the highest tier, asking every frame
    for n in (1, 5, 10, 30, 100):
        worst = max(sum(granted[k:k + n]) for k in range(len(granted) - n + 1))
        assert worst <= 0.2 * (n + 10) + 1e-9


def test_each_tier_leaves_what_the_others_are_kept():
    """At the same credit, the schedule keeps two calls for the tiers above it, the doubts
    keep one for a loss, and a loss keeps two for the doubts after the target's return;
    the proof of that return (a hand-over) keeps nothing."""
    doubts = {Cause.GATE, Cause.DOUBT, Cause.DRIFT}
    proof = {Cause.HANDOVER}
    for credit, granted in ((0.9, set()), (1.5, proof), (2.5, doubts | proof), (3.0, set(Cause))):
        for cause in Cause:
            budget = RDBudget(0.5, window=10)
            budget.credit = credit
            assert budget.grant(cause) == (cause in granted), (credit, cause)
    assert TIER[Cause.HANDOVER] == TIER[Cause.RECOVERY] == TIER[Cause.SWEEP] == TIER[Cause.LOST] == 0
    assert TIER[Cause.GATE] == TIER[Cause.DOUBT] == TIER[Cause.DRIFT] == 1


def test_a_long_loss_leaves_calls_for_the_frames_after_the_return():
    """A loss asking on every frame spends the saved credit and then paces itself at the
    budget's rate, never below two calls; the returned target's first doubts get them."""
    budget = RDBudget(0.25, window=40)  # ten calls saved
    during = _asking(budget, Cause.LOST, 200)
    assert sum(during[:20]) == pytest.approx(10 + 0.25 * 20 - 2, abs=1)  # the saving and the rate, less two
    assert sum(during[100:]) == pytest.approx(0.25 * 100, abs=1)  # then the budget's rate
    assert budget.credit >= 2.0 - 1e-9
    assert budget.grant(Cause.DOUBT)  # back, and doubting: a call at once


def _searching(budget: RDBudget, frames: int, searches: tuple[Cause, ...]) -> dict[Cause, list[int]]:
    """Each of ``searches`` asks once a frame, in that order (the loop's own search in the
    detection, the distracted search and the sweep later in the step): the frames each was
    granted a call on."""
    grants: dict[Cause, list[int]] = {cause: [] for cause in searches}
    for frame in range(frames):
        budget.next_frame(budget.per_frame)
        for cause in searches:
            if budget.grant(cause):
                grants[cause].append(frame)
    return grants


SEARCHES = (Cause.LOST, Cause.RECOVERY, Cause.SWEEP)


def test_first_come_first_served_the_loops_own_search_takes_a_long_loss():
    """Until the loop says its own search has lost its footing, the first to ask is granted
    first: at the bucket's bottom, every call of a long loss is the loop's own search's."""
    grants = _searching(RDBudget(0.25, window=40), 400, SEARCHES)
    assert len([f for f in grants[Cause.LOST] if f >= 100]) == pytest.approx(0.25 * 300, abs=1)
    assert all(f < 100 for f in grants[Cause.RECOVERY] + grants[Cause.SWEEP])


def test_sharing_searches_take_turns_by_their_shares():
    budget = RDBudget(0.25, window=40)
    budget.share_searches(True)
    grants = _searching(budget, 400, SEARCHES)
    late = {cause: [f for f in frames if f >= 100] for cause, frames in grants.items()}
    total = sum(len(f) for f in late.values())
    assert total == pytest.approx(0.25 * 300, abs=1)  # the same calls, shared
    for cause, share in SEARCH_SHARE.items():
        assert len(late[cause]) == pytest.approx(share * total, abs=1.5), cause
        gaps = np.diff(late[cause])
        assert gaps.max() - gaps.min() <= 4, cause  # in rotation, not in bursts


def test_two_sharing_searches_split_by_their_shares():
    budget = RDBudget(0.25, window=40)
    budget.share_searches(True)
    grants = _searching(budget, 400, (Cause.LOST, Cause.SWEEP))
    late = {cause: len([f for f in frames if f >= 100]) for cause, frames in grants.items()}
    share = SEARCH_SHARE[Cause.LOST] / (SEARCH_SHARE[Cause.LOST] + SEARCH_SHARE[Cause.SWEEP])
    assert late[Cause.LOST] == pytest.approx(share * (late[Cause.LOST] + late[Cause.SWEEP]), abs=1.5)


def test_a_search_asking_alone_or_no_longer_holds_no_one_up():
    alone = RDBudget(0.25, window=40)
    alone.share_searches(True)
    assert len([f for f in _searching(alone, 400, (Cause.LOST,))[Cause.LOST] if f >= 100]) == pytest.approx(
        0.25 * 300, abs=1)
    budget = RDBudget(0.25, window=40)
    budget.share_searches(True)
    _searching(budget, 100, (Cause.LOST, Cause.RECOVERY))  # then the distracted search runs out of places
    after = _searching(budget, 200, (Cause.LOST,))
    assert len(after[Cause.LOST]) == pytest.approx(0.25 * 200, abs=1)


def test_several_trackers_on_one_bucket_share_while_any_says_so():
    """Targets drawing on one bucket each say so for their own searches, in turn on each
    frame: the one whose search has shrunk is not undone by the next that has not."""
    shared = RDBudget(0.25, window=40)
    first, second = TargetBudget(shared, targets=2), TargetBudget(shared, targets=2)
    for frame in range(400):
        shared.next_frame(shared.per_frame)
        first.share_searches(frame >= 100)
        second.share_searches(False)
        for cause in SEARCHES:
            first.grant(cause)
    calls = first.take_counts()[0]
    assert calls[Cause.RECOVERY] > 10 and calls[Cause.SWEEP] > 10


def test_with_credit_for_every_search_none_waits_its_turn():
    budget = RDBudget(0.25, window=40)
    budget.share_searches(True)
    _searching(budget, 200, SEARCHES)  # at the bottom, in rotation
    budget.credit = 10.0  # say a quiet stretch refilled it
    budget.next_frame(budget.per_frame)
    assert all(budget.grant(cause) for cause in SEARCHES)


def test_a_place_a_search_found_at_the_bottom_of_the_bucket_gets_its_proof():
    """A long loss's search call has just spent the credit above the loss's reserve; the
    proof of the hand-over on the same frame is the return that reserve is kept for."""
    budget = RDBudget(0.25, window=40)
    _asking(budget, Cause.SWEEP, 200)  # at the bottom: a tile every fourth frame
    while not budget.grant(Cause.SWEEP):
        budget.next_frame(budget.per_frame)
    assert not budget.grant(Cause.LOST)
    assert budget.grant(Cause.HANDOVER)


def test_a_small_budget_still_grants_every_tier():
    budget = RDBudget(0.05, window=10)  # depth 1 call: no room for reserves
    assert budget.grant(Cause.SCHEDULE)


def test_calls_are_counted_by_cause_until_taken():
    budget = RDBudget(None, window=30)
    for cause in (Cause.SCHEDULE, Cause.SWEEP, Cause.SWEEP):
        assert budget.grant(cause)
    calls, denied = budget.take_counts()
    assert calls == {Cause.SCHEDULE: 1, Cause.SWEEP: 2} and denied == 0
    assert budget.take_counts() == ({}, 0)
    scarce = RDBudget(0.1, window=10)
    assert scarce.grant(Cause.LOST) and not scarce.grant(Cause.LOST)
    assert scarce.take_counts()[1] == 1


def test_the_switch_runs_the_fd_where_the_budget_refuses_the_rd():
    sw = Switch(SwitchingParams(rd_budget=0.25, rd_budget_window=4))  # one call of credit
    decisions = [sw.choose(0.1) for _ in range(12)]  # Q_t under τ_low: the gate wants every frame
    rd = [d for d in decisions if d.choice is Choice.RD]
    assert [d.reason for d in rd] == ["gate"] * len(rd)
    assert {d.reason for d in decisions if d.choice is Choice.FD} == {"refused"}
    assert len(rd) == pytest.approx(0.25 * 12 + 1, abs=1)


def _after_an_rd_frame(takeover: float, confidence: float) -> Switch:
    """A budget-schedule switch whose last frame was an RD frame of ``confidence``."""
    sw = Switch(SwitchingParams(schedule="budget", rd_budget=0.25, fd_takeover_score=takeover))
    while sw.choose(1.0).choice is not Choice.RD:
        pass
    sw.vouch(confidence)
    sw.budget.take_counts()
    return sw


def test_the_fd_takes_over_only_from_an_rd_detection_as_confident_as_asked():
    unsure = _after_an_rd_frame(takeover=0.8, confidence=0.5)
    again = unsure.choose(1.0)
    assert (again.choice, again.reason) == (Choice.RD, "confirm")
    assert unsure.budget.take_counts()[0] == {Cause.DOUBT: 1}  # paid as a doubt, not as the schedule
    unsure.vouch(0.9)
    assert unsure.choose(1.0).choice is Choice.FD
    assert _after_an_rd_frame(takeover=0.8, confidence=0.85).choose(1.0).choice is Choice.FD
    assert _after_an_rd_frame(takeover=0.0, confidence=0.1).choose(1.0).choice is Choice.FD  # off


def test_f_target_implies_a_budget_from_the_step_times():
    sw = Switch(SwitchingParams(f_target=50.0))  # τ = 20 ms
    sw.observe(1, 0.050)
    sw.observe(0, 0.005)
    # (τ − t_FD)/(t_RD − t_FD) = 15/45: the speed rule's N = 3 before rounding
    assert sw.implied_budget() == pytest.approx(1 / 3)
    assert sw.budget_rate() == pytest.approx(1 / 3)
    budgeted = Switch(SwitchingParams(f_target=50.0, rd_budget=0.2))
    budgeted.observe(1, 0.050)
    budgeted.observe(0, 0.005)
    assert budgeted.budget_rate() == pytest.approx(0.2)  # the lower of the two
    assert Switch(SwitchingParams(mode="rd-only", rd_budget=0.2)).budget_rate() is None  # ablations are not budgeted


def test_a_step_with_several_rd_calls_counts_as_that_many_rd_frames():
    sw = Switch(SwitchingParams())
    sw.observe(0, 0.001)
    sw.observe(3, 0.031)  # three RD calls of 10 ms beside the FD frame's 1 ms
    assert sw.t_rd == pytest.approx(0.011)


CAUSE_COLUMNS = {Cause.SCHEDULE: "rd_schedule", Cause.GATE: "rd_gate", Cause.DOUBT: "rd_doubt",
                 Cause.DRIFT: "rd_drift", Cause.LOST: "rd_lost", Cause.RECOVERY: "rd_recovery",
                 Cause.SWEEP: "rd_sweep", Cause.HANDOVER: "rd_handover"}


def _counted(detector, counts: dict[str, int], key: str) -> None:
    """Count every ``detect`` call of ``detector`` (the loop, its recovery and its sweep
    share the one instance) into ``counts[key]``."""
    inner = detector.detect

    def detect(*args, **kwargs):
        counts[key] += 1
        return inner(*args, **kwargs)

    detector.detect = detect


def _yamaha_run(model_dir, data_root, **values):
    """``hclt:vittrack`` over the long-term sequence as ``hclt eval`` runs it, every
    detector call counted: (records, calls per step)."""
    from hclt_cli.eval.datasets import load_sequence, read_frame
    from hclt_cli.params import load_profile
    from hclt_cli.runtime.config import RuntimeConfig
    from hclt_cli.trackers import TrackerBuilder

    seq = load_sequence(data_root / "vot" / "yamaha", dataset="vot")
    params = load_profile("pc").params({"runtime.rd": "vittrack", "recovery.worker": "inline",
                                                      **values})
    builder = TrackerBuilder(model_dir)
    tracker = builder.hybrid(params, RuntimeConfig(intra_op_threads=1, opencv_threads=1))
    counts = {"rd": 0, "fd": 0}
    try:
        tracker.init(read_frame(seq.frames[0]), seq.init_box)
        _counted(tracker.rd, counts, "rd")
        _counted(tracker.fd, counts, "fd")
        records, made = [], []
        for path in seq.frames[1:]:
            before = dict(counts)
            records.append(tracker.step(read_frame(path)))
            made.append((counts["rd"] - before["rd"], counts["fd"] - before["fd"]))
    finally:
        tracker.close()
    return records, made


@pytest.mark.slow
def test_every_rd_call_of_the_loop_its_recovery_and_its_sweep_is_counted_by_its_cause(model_dir, data_root):
    records, made = _yamaha_run(model_dir, data_root, **{"switching.rd_budget": 0, "switching.schedule": "economy"})
    seen: dict[Cause, int] = dict.fromkeys(Cause, 0)
    for rec, (rd_calls, fd_calls) in zip(records, made, strict=True):
        by_cause = {c: getattr(rec, col) for c, col in CAUSE_COLUMNS.items()}
        assert rec.rd_calls == rd_calls == sum(by_cause.values()), rec
        assert rec.fd_calls == fd_calls, rec
        for cause, n in by_cause.items():
            seen[cause] += n
    # the long-term sequence exercises every cause but the drift guard (scripted below)
    assert all(seen[c] > 0 for c in Cause if c is not Cause.DRIFT), seen


@pytest.mark.slow
def test_the_loop_never_spends_more_than_its_budget(model_dir, data_root):
    records, made = _yamaha_run(model_dir, data_root, **{"switching.rd_budget": 0.2,
                                                         "switching.rd_budget_window": 10})
    calls = [rd for rd, _ in made]
    assert sum(calls) <= 0.2 * (len(calls) + 10)
    for n in (5, 30, 200):
        assert max(sum(calls[k:k + n]) for k in range(len(calls) - n + 1)) <= 0.2 * (n + 10) + 1e-9
    assert sum(r.rd_denied for r in records) > 0  # the budget did refuse calls here
    assert {r.switch_reason for r in records if r.detector == "FD"} >= {"refused"}


def test_a_stray_fd_box_is_replaced_by_the_rd_as_a_drift_call_or_guarded_when_refused():
    from hclt_cli.geometry import Box
    from tests.test_loop import Scripted, _frame, _tracker

    rd, fd = Scripted("rd"), Scripted("fd", offset=(200.0, 0.0), score=0.99)
    t = _tracker(rd, fd, use_feedforward="off", warmup_frames=0)
    t.init(_frame(), Box(100, 100, 20, 20))
    records = [t.step(_frame()) for _ in range(6)]
    drift = [r for r in records if r.rd_drift]
    assert drift and all(r.switch_reason == "drift" and r.rd_calls == 1 and r.fd_calls == 1 for r in drift)
    # with no budget left for it, the FD's stray box is caught by the drift guard instead
    rd, fd = Scripted("rd"), Scripted("fd", offset=(200.0, 0.0), score=0.99)
    t = _tracker(rd, fd, use_feedforward="off", warmup_frames=0, rd_budget=0.01, rd_budget_window=1)
    t.init(_frame(), Box(100, 100, 20, 20))
    records = [t.step(_frame()) for _ in range(6)]
    guarded = [r for r in records if r.detector == "FD" and r.rd_denied]
    assert guarded and all(r.drift_guard and r.rd_calls == 0 for r in guarded)


def test_a_doubt_the_budget_refuses_holds_the_box_and_says_so():
    from hclt_cli.geometry import Box
    from tests.test_loop import Scripted, _frame, _tracker

    rd, fd = Scripted("rd"), Scripted("fd", offset=(6.0, 0.0), score=0.05)  # the FD doubts itself
    t = _tracker(rd, fd, use_feedforward="off", warmup_frames=0, rd_budget=0.01, rd_budget_window=1)
    t.init(_frame(), Box(100, 100, 20, 20))
    records = [t.step(_frame()) for _ in range(6)]
    refused = [r for r in records if r.detector == "FD" and r.rd_denied]
    assert refused and all(r.held and r.hold == "budget" and r.box.center == (110.0, 110.0) for r in refused)
