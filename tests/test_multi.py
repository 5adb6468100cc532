"""Several targets on one RD budget: a group of one tracks exactly as a lone tracker,
the RD's sessions are loaded once, each target's calls are its own, the frame's RD
calls across all targets keep to the shared rate, a LOST target's first, and a target's
re-anchoring moves to a frame whose RD runs for another target."""

from __future__ import annotations

import dataclasses
import math
import os
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from hclt_cli.eval.datasets import read_ground_truth
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.loop.multi import MAX_GRANTS_PER_STEP, FramePeers, MultiTargetLoop, TargetBudget, shared_rate
from hclt_cli.params import load_profile
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

FRAMES = 40


def _frames(data_root: Path, name: str, n: int = FRAMES) -> tuple[list[np.ndarray], list[Box | None]]:
    folder = data_root / "otb" / name
    images = sorted((folder / "img").glob("*.jpg"))[:n]
    truth = read_ground_truth(folder / "groundtruth_rect.txt")[:n]
    return [cv2.imread(str(p)) for p in images], truth


def _builder(model_dir: Path) -> TrackerBuilder:
    return TrackerBuilder(model_dir)


def _params(**values: object):
    return load_profile("pc").params({"switching.clock": "modelled", **values})


def _plain(record) -> dict:
    values = dataclasses.asdict(record)
    return {k: v for k, v in values.items() if not k.startswith("t_")}  # timings differ run to run


@pytest.mark.parametrize("values", [{}, {"switching.rd_budget": 0.3}, {"switching.f_target": 80.0}],
                         ids=["defaults", "rd_budget", "f_target"])
def test_a_group_of_one_tracks_exactly_as_a_lone_tracker(model_dir, data_root, values):
    frames, truth = _frames(data_root, "Crossing", 25)
    builder, params, runtime = _builder(model_dir), _params(**values), RuntimeConfig(intra_op_threads=1)
    lone = builder.hybrid(params, runtime)
    group = builder.multi(params, runtime, 1)
    try:
        assert truth[0] is not None
        lone.init(frames[0], truth[0])
        group.init(frames[0], [truth[0]])
        bounded_frames = 0
        for frame in frames[1:]:
            alone, together = lone.step(frame), group.step(frame).records
            assert len(together) == 1
            assert _plain(together[0]) == pytest.approx(_plain(alone), nan_ok=True)
            bounded_frames += math.isfinite(alone.rd_credit)
        assert bounded_frames > 0 or not values  # the rate bounded the bucket: the equality says something
    finally:
        lone.close()
        group.close()


def test_targets_share_the_rd_sessions_but_not_their_templates(model_dir, data_root):
    frames, truth = _frames(data_root, "Crossing", 2)
    builder, runtime = _builder(model_dir), RuntimeConfig(intra_op_threads=1)
    group = builder.multi(_params(), runtime, 2)
    one, two = (t.rd for t in group.trackers)
    sessions = {k for k, v in vars(one).items() if k != "_template" and hasattr(v, "run")}
    assert sessions and all(getattr(one, k) is getattr(two, k) for k in sessions)
    first, second = Box(160, 60, 30, 60), Box(20, 120, 40, 40)
    group.init(frames[0], [first, second])
    assert one._template is not two._template
    # each twin detects as a detector of its own would
    alone = builder.rd(_params(), runtime)
    for twin_rd, box in ((one, first), (two, second)):
        alone.init(frames[0], box)
        a, b = twin_rd.detect(frames[1], box.center, box.size), alone.detect(frames[1], box.center, box.size)
        assert a.box.as_tuple() == pytest.approx(b.box.as_tuple()) and a.score == pytest.approx(b.score)
    group.close()


def test_shared_rate_is_the_lone_rate_for_one_target_and_a_whole_frame_for_several():
    params = load_profile("pc").params({"switching.schedule": "economy", "switching.rd_budget": 0})
    lone = builder_switch(params)
    lone.t_rd, lone.t_fd = 0.050, 0.002
    assert shared_rate(params.switching, [(lone.t_rd, lone.t_fd)]) == lone.budget_rate()
    # two targets at 30 FPS, 18 ms RD steps and 1 ms FD steps: (33.3 − 2) / 17 calls a frame
    two = shared_rate(params.switching, [(0.018, 0.001), (0.018, 0.001)])
    assert two == pytest.approx((1 / 30 - 0.002) / 0.017)
    capped = params.with_values({"switching.rd_budget": 0.25})
    assert shared_rate(capped.switching, [(0.018, 0.001), (0.018, 0.001)]) == 0.25
    assert shared_rate(capped.switching, [(None, None), (0.018, 0.001)]) == 0.25


def builder_switch(params):
    from hclt_cli.loop.switching import Switch

    return Switch(params.switching)


def test_accounts_count_their_own_calls_from_one_bucket_that_keeps_its_priorities():
    shared = RDBudget(None, 4)
    a, b = TargetBudget(shared), TargetBudget(shared)
    shared.next_frame(1.0)  # depth 4, full
    assert shared.credit == 4
    a.next_frame(100.0)  # an account cannot advance the bucket
    assert shared.credit == 4 and a.credit == 4 and a.per_frame == 1.0 and a.bounded
    assert a.grant(Cause.SCHEDULE) and a.grant(Cause.SCHEDULE)  # 4 → 2: the schedule leaves 2
    assert not b.grant(Cause.SCHEDULE)  # another target's schedule is refused the reserve...
    assert not b.grant(Cause.LOST)  # ...which a loss leaves for a returned target...
    assert b.grant(Cause.DOUBT)  # ...whose doubt may spend one of it
    assert a.take_counts() == ({Cause.SCHEDULE: 2}, 0)
    assert b.take_counts() == ({Cause.DOUBT: 1}, 2)
    assert shared.credit == 1


def test_two_targets_keep_to_the_shared_rate_and_a_lost_target_steps_first(model_dir, data_root):
    frames, truth = _frames(data_root, "Crossing")
    builder, runtime = _builder(model_dir), RuntimeConfig(intra_op_threads=1)
    budget = 0.25
    group = builder.multi(_params(**{"switching.rd_budget": budget}), runtime, 2)
    try:
        assert truth[0] is not None
        group.init(frames[0], [truth[0], Box(20, 120, 40, 40)])
        calls = 0
        window = group.params.switching.rd_budget_window
        for n, frame in enumerate(frames[1:], start=1):
            result = group.step(frame)
            calls += sum(r.rd_calls for r in result.records)
            assert calls <= budget * (n + window) + 1e-9
            assert [r.frame for r in result.records] == [n, n]
        assert calls > 0
        group.trackers[1].hysteresis.state = type(group.trackers[1].hysteresis.state).LOST
        assert group.order()[0] == 1
    finally:
        group.close()


def test_a_group_refuses_trackers_that_own_their_budgets(model_dir):
    builder = _builder(model_dir)
    params, runtime = _params(), RuntimeConfig(intra_op_threads=1)
    lone = builder.hybrid(params, runtime)
    with pytest.raises(ValueError, match="account"):
        MultiTargetLoop([lone], RDBudget(None, 30))


@pytest.mark.parametrize("rd_budget", [0.25, 0.06], ids=["credit to spare", "credit short"])
def test_targets_stepped_at_once_leave_the_records_of_targets_stepped_in_turn(model_dir, data_root, rd_budget):
    """Two threads step the targets at once where the credit lets no order change a
    grant: every record (boxes, states, calls by cause, the credit each shows) is the one
    of the same group stepping its targets one after the other. With a budget that runs
    short the frames without that much credit step in turn. The group of two threads runs
    its RD on two onnxruntime threads (:meth:`TrackerBuilder.group_runtime`), the other on
    one: the thread count changes no box either."""
    frames, truth = _frames(data_root, "Crossing")
    assert truth[0] is not None
    builder, runtime = _builder(model_dir), RuntimeConfig(intra_op_threads=1)
    runs, together = {}, {}
    for threads in (1, 2):
        # The search inline: on its worker its grants would land in whichever frame it finished in.
        group = builder.multi(_params(**{"switching.rd_budget": rd_budget, "runtime.target_threads": threads,
                                         "recovery.worker": "inline"}), runtime, 2)
        try:
            group.init(frames[0], [truth[0], Box(20, 120, 40, 40)])
            runs[threads] = [[_plain(r) for r in group.step(frame).records] for frame in frames[1:]]
            together[threads] = group.frames_together
        finally:
            group.close()
    assert runs[2] == runs[1]
    assert any(r["switch_reason"] == "beside" for frame in runs[1] for r in frame)  # the targets heard each other
    assert max(r["rd_calls"] for frame in runs[1] for r in frame) <= MAX_GRANTS_PER_STEP
    assert together[1] == 0
    if rd_budget == 0.25:
        assert together[2] == len(frames) - 1
    else:
        assert 0 < together[2] < len(frames) - 1
    assert sum(r["rd_calls"] for frame in runs[2] for r in frame) > 0


def test_a_group_stepping_at_once_lets_each_rd_call_use_the_cores_of_all_its_threads():
    """Where the targets step at once, a call of the group's RD may use every core the
    group's threads cover, its pools never spinning (the cores are shared with the other
    targets' calls); stepping in turn, or on an NPU, the lone target's runtime stands."""
    builder, runtime = TrackerBuilder(), RuntimeConfig(intra_op_threads=1)
    wide = builder.group_runtime(_params(**{"runtime.target_threads": 2}), runtime)
    assert (wide.intra_op_threads, wide.shared_cores) == (2, True)
    assert builder.group_runtime(_params(**{"runtime.target_threads": 1}), runtime) == runtime
    npu = dataclasses.replace(runtime, backend="rknn")
    assert builder.group_runtime(_params(**{"runtime.target_threads": 2}), npu) == npu
    assert builder.group_threads(_params(), runtime) == (os.cpu_count() or 1)


def test_a_target_takes_its_re_anchoring_on_a_frame_whose_rd_runs_for_the_target_ahead(model_dir, data_root):
    """A re-anchoring taken early (``beside``) lands only on a frame where the other
    target's RD runs too; so the two targets' calls meet on more frames than with the
    targets deaf to each other (over 80 frames: in a shorter stretch a re-anchoring taken
    early can cost a meeting that chance would have brought later)."""
    frames, truth = _frames(data_root, "Crossing", 80)
    assert truth[0] is not None
    builder, runtime = _builder(model_dir), RuntimeConfig(intra_op_threads=1)
    both = {}
    for hearing in (True, False):
        group = builder.multi(_params(**{"recovery.worker": "inline"}), runtime, 2)
        if not hearing:
            for tracker in group.trackers:
                tracker.detection.peers = None
        try:
            group.init(frames[0], [truth[0], Box(20, 120, 40, 40)])
            both[hearing], beside = 0, 0
            for frame in frames[1:]:
                records = group.step(frame).records
                both[hearing] += all(r.rd_calls for r in records)
                for i, record in enumerate(records):
                    if record.switch_reason == "beside":
                        beside += 1
                        assert record.rd_calls >= 1 and records[1 - i].rd_calls >= 1
            assert (beside > 0) is hearing
        finally:
            group.close()
    assert both[True] > both[False]


def test_a_target_hears_only_the_targets_ahead_of_it_and_only_their_first_word():
    peers = FramePeers(3)
    peers.start([2, 0, 1])
    assert peers.ahead_run_rd(2) is False  # the first asks no one
    heard: list[bool] = []
    done = threading.Event()

    def last_in_order() -> None:
        heard.append(peers.ahead_run_rd(1))
        done.set()

    behind = threading.Thread(target=last_in_order)
    behind.start()
    peers.announce(2, False)
    assert not done.is_set()  # target 0 has not spoken yet
    peers.announce(0, True)
    peers.announce(0, False)  # a second word on the frame does not count
    behind.join(timeout=30)
    assert heard == [True]
    peers.start([0, 1, 2])  # a new frame: nothing heard yet, target 0 first
    assert peers.ahead_run_rd(0) is False
    peers.announce(0, False)
    peers.announce(1, False)
    assert peers.ahead_run_rd(2) is False


def test_the_bucket_grants_all_only_with_credit_for_every_call_and_the_highest_reserve():
    bucket = RDBudget(0.1, 50)  # depth 5 calls
    assert bucket.grants_all(3) and not bucket.grants_all(4)  # 5 >= 3 + the schedule's reserve of 2
    assert bucket.grant(Cause.LOST)
    assert bucket.grants_all(2) and not bucket.grants_all(3)
    assert RDBudget(None, 50).grants_all(1000)
