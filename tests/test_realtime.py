"""The real-time rule on synthetic costs: which frames a tracker takes when frame ``i``
arrives at ``i / fps`` and a busy tracker answers with its last box, VOT's grace, the
answers a run's frames get, and the setting's parsing and native rates."""

from __future__ import annotations

import pytest

from hclt_cli.errors import InputError
from hclt_cli.eval.realtime import (
    DEFAULT_NATIVE_FPS,
    FrameArrivals,
    RealtimeSetting,
    hold_last,
    native_rate,
    parse_realtime,
)
from hclt_cli.geometry import Box


def taken(fps: float, costs: list[float], grace: int = 0) -> list[int]:
    """The frames a tracker takes whose ``k``-th step (the init first) costs ``costs[k]``
    seconds, over ``len(costs)`` frames at most."""
    arrivals = FrameArrivals(fps, grace)
    steps = iter(costs)
    out = []
    for i in range(len(costs)):
        if i == 0 or arrivals.takes(i):
            arrivals.took(i, next(steps))
            out.append(i)
    return out


def test_a_tracker_two_and_a_half_intervals_slow_misses_two_frames_of_every_three():
    assert taken(10.0, [0.25] * 12) == [0, 3, 6, 9]


def test_the_missed_frames_are_answered_with_the_last_box_the_tracker_gave():
    arrivals = FrameArrivals(10.0)
    answered = []
    for i in range(9):
        if i == 0 or arrivals.takes(i):
            arrivals.took(i, 0.25)
            answered.append((i, Box(float(i), 0.0, 10.0, 10.0), i / 10))
    held = hold_last(9, answered)
    assert held.source == (0, 0, 0, 3, 3, 3, 6, 6, 6)
    assert held.stale == (False, True, True, False, True, True, False, True, True)
    assert [b.x for b in held.boxes] == [0, 0, 0, 3, 3, 3, 6, 6, 6]
    assert held.scores[4] == pytest.approx(0.3) and held.processed == 3


def test_a_tracker_in_time_takes_every_frame_even_at_exactly_one_interval():
    # 1/60 s added to itself drifts from i/60 in the last bits: still in time
    assert taken(60.0, [1 / 60] * 200) == list(range(200))
    assert taken(60.0, [0.004] * 50) == list(range(50))


def test_a_step_just_over_an_interval_misses_the_next_frame():
    assert taken(10.0, [0.1001] * 6) == [0, 2, 4]


def test_grace_forgives_the_first_late_steps_the_init_included():
    # the init and frame 1 are late but forgiven; frame 2's lateness counts
    assert taken(10.0, [0.25] * 9, grace=2) == [0, 1, 2, 5, 8]


def test_grace_is_spent_on_late_steps_only():
    # three steps in time, then late ones: the grace forgives the first two late ones
    assert taken(10.0, [0.05, 0.05, 0.05] + [0.25] * 6, grace=2) == [0, 1, 2, 3, 4, 5, 8]


def test_a_slower_step_holds_the_tracker_longer():
    # one slow step of 0.35 s among fast ones: the frames arriving during it are missed
    assert taken(10.0, [0.05, 0.05, 0.35, 0.05, 0.05, 0.05, 0.05]) == [0, 1, 2, 6]


def test_every_frame_needs_an_init_answer():
    with pytest.raises(ValueError):
        hold_last(3, [(1, Box(0, 0, 1, 1), 1.0)])
    assert hold_last(2, [(0, Box(0, 0, 1, 1), 1.0), (5, Box(9, 9, 1, 1), 1.0)]).source == (0, 0)


@pytest.mark.parametrize("text", ["0", "-30", "abc", "inf", "nan", ""])
def test_a_bad_rate_is_one_input_error(text):
    with pytest.raises(InputError, match="--realtime expects"):
        parse_realtime(text, 0)


def test_the_setting_names_its_folder():
    assert parse_realtime("60", 0) == RealtimeSetting(60.0, 0)
    assert parse_realtime("Native", 3) == RealtimeSetting(None, 3)
    assert RealtimeSetting(59.94, 0).label == "59.94fps-grace0"
    assert RealtimeSetting(None, 3).label == "native-grace3"


def test_a_sequence_s_own_rate_comes_from_its_files_then_its_benchmark(tmp_path):
    (tmp_path / "sequence").write_text("channels.color=color/%08d.jpg\nfps=25\n")
    assert native_rate(tmp_path, "vot") == (25.0, "sequence file")
    (tmp_path / "sequence").write_text("channels.color=color/%08d.jpg\n")
    assert native_rate(tmp_path, "nfs240") == (240.0, "the nfs240 benchmark")
    rate, source = native_rate(tmp_path, "otb")
    assert rate == DEFAULT_NATIVE_FPS and "VOT toolkit" in source


def test_a_live_run_whose_target_never_shows_again_has_no_long_term_score():
    """A run scored against ground truth with the target absent after the first frame
    (it left the view at once) has an AUC but no long-term F: recall would divide by
    zero frames. The score says None; before, the run's report failed on it."""
    from hclt_cli.eval.realtime_report import live_score

    first = Box(10.0, 10.0, 20.0, 20.0)
    answered = [(k, first, 0.9) for k in range(4)]
    score = live_score(answered, (first, None, None, None), frames=4)
    assert score["lt_f_score"] is None and score["lt_recall"] is None and score["lt_precision"] is None
    assert score["frames"] == 4 and score["auc"] > 0
    present = live_score(answered, (first, first, None, first), frames=4)
    # a box on each of the three frames after the first, one of them where the target is
    # absent: precision 2/3, recall 1
    assert present["lt_precision"] == pytest.approx(2 / 3) and present["lt_recall"] == pytest.approx(1.0)
    assert present["lt_f_score"] == pytest.approx(0.8)
