"""The library API as a user meets it: the README's example, tuple boxes, a ``with``
block, every tracker name, parameters as objects or names, one answer type, a new start
on the networks already loaded, and bad input as one-line errors."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

import hclt_cli
from hclt_cli.errors import ConfigError, InputError
from hclt_cli.params import load_profile

REPO = Path(__file__).resolve().parents[1]


def readme_example() -> str:
    text = (REPO / "README.md").read_text()
    match = re.search(r"<!-- library example -->\s*```python\n(.*?)```", text, re.S)
    assert match, "README.md has no library example"
    return match.group(1)


def first_frames(n: int) -> list[np.ndarray]:
    clip = cv2.VideoCapture(str(REPO / "samples" / "synthetic" / "clip.mp4"))
    frames = []
    while len(frames) < n:
        ok, frame = clip.read()
        assert ok
        frames.append(frame)
    return frames


def test_the_readme_example_runs_and_tracks(model_dir):
    result = subprocess.run([sys.executable, "-c", readme_example()], cwd=REPO, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    assert re.match(r"mean IoU 0\.\d\d over 159 frames", result.stdout), result.stdout


def test_a_tracker_takes_a_tuple_or_a_box_and_closes_in_a_with_block(model_dir):
    frames = first_frames(6)
    start = (120.0, 80.0, 40.0, 60.0)
    noise = np.random.default_rng(0)
    with hclt_cli.HybridTracker(rd="vittrack", model_dir=model_dir) as tracker:
        assert tracker.name == "hclt:vittrack" and tracker.params is not None
        first = tracker.init(frames[0], start)
        assert first.box == hclt_cli.Box(*start) and first.record is not None
        updates = [tracker.update(frame) for frame in frames[1:]]
        assert all(u.record is not None and u.record.frame == i for i, u in enumerate(updates, start=1))
        # Noise instead of the scene: the target is lost and the recovery worker starts.
        for _ in range(100):
            if tracker.update(noise.integers(0, 255, frames[0].shape, dtype=np.uint8)).lost:
                break
        assert tracker.update(frames[0]).record is not None
        assert any(t.name == "hclt-recovery" for t in threading.enumerate())
    assert not any(t.name == "hclt-recovery" for t in threading.enumerate())  # the with block closed it
    with hclt_cli.create_tracker("kcf") as kcf:
        kcf.init(frames[0], hclt_cli.Box(*start))
        plain = kcf.update(frames[1])
    assert plain.record is None and not plain.lost and 0.0 <= plain.score <= 1.0
    assert all(type(r) is hclt_cli.TrackResult for r in (first, *updates, plain))  # one answer type


@pytest.fixture
def sessions_made(monkeypatch) -> list:
    """Every onnxruntime session built from here on."""
    import onnxruntime as ort

    made = []

    class Counted(ort.InferenceSession):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(ort, "InferenceSession", Counted)
    return made


def _sessions(detector) -> dict:
    return {k: v for k, v in vars(detector).items() if hasattr(v, "run")}


def test_reset_and_a_new_init_start_over_on_the_sessions_already_loaded(model_dir, sessions_made):
    frames = first_frames(12)
    start, other = (120.0, 80.0, 40.0, 60.0), (150.0, 140.0, 60.0, 50.0)
    noise = np.random.default_rng(0)
    with hclt_cli.HybridTracker(rd="vittrack", model_dir=model_dir) as fresh:
        fresh.init(frames[0], other)
        expected = [fresh.update(frame) for frame in frames[1:]]
    with hclt_cli.HybridTracker(rd="vittrack", model_dir=model_dir) as tracker:
        loaded, rd = list(sessions_made), tracker._tracker.rd
        sessions = _sessions(rd)
        assert loaded and sessions and set(map(id, sessions.values())) <= set(map(id, loaded))
        tracker.init(frames[0], start)
        for _ in range(100):  # noise instead of the scene: LOST, the recovery worker searching
            result = tracker.update(noise.integers(0, 255, frames[0].shape, dtype=np.uint8))
            assert result.lost is (result.record.state == "LOST")
            if result.lost:
                break
        assert result.lost and result.score == 0.0
        assert any(t.name == "hclt-recovery" for t in threading.enumerate())
        tracker.reset()
        assert not any(t.name == "hclt-recovery" for t in threading.enumerate())
        with pytest.raises(InputError, match="update\\(\\) before init"):
            tracker.update(frames[1])
        again = tracker.init(frames[0], other)
        assert again.box == hclt_cli.Box(*other) and not again.lost and again.record.frame == 0
        answers = [tracker.update(frame) for frame in frames[1:]]
        tracker.init(frames[0], start)  # init while tracking: no reset() needed
        assert tracker.update(frames[1]).record.frame == 1
        # no network loaded again, the same sessions in the same RD
        assert sessions_made == loaded and tracker._tracker.rd is rd
        assert all(getattr(rd, k) is v for k, v in sessions.items())
    # started over: the answers of a tracker that never saw the first target
    assert [a.box for a in answers] == [e.box for e in expected]
    assert [a.record.q_t for a in answers] == [e.record.q_t for e in expected]


def test_params_are_objects_or_names_over_the_profile(model_dir):
    from hclt_cli.params import HCLTParams, QualityParams, RuntimeParams, SwitchingParams

    switching = SwitchingParams(schedule="economy", f_target=60.0)
    pc = load_profile("pc").params()
    with hclt_cli.HybridTracker(params=[switching, {"quality.beta": 0.7}], model_dir=model_dir) as tracker:
        assert tracker.name == "hclt:lightfc" and tracker.params is not None
        assert tracker.params.switching == switching  # the object whole, not the profile's budget schedule
        assert tracker.params.quality == replace(pc.quality, beta=0.7)  # a name changes one value
        assert tracker.params.runtime == pc.runtime
    whole = HCLTParams(quality=QualityParams(beta=0.7), runtime=RuntimeParams(rd="vittrack", intra_op_threads=1))
    with hclt_cli.create_tracker("hclt:nanotrack-v2[beta=0.75]", params=whole, model_dir=model_dir) as named:
        # the whole set, then the name's own values over it
        assert named.params == replace(whole, quality=replace(whole.quality, beta=0.75),
                                       runtime=replace(whole.runtime, rd="nanotrack-v2"))
    with hclt_cli.HybridTracker(params=whole, model_dir=model_dir) as default_rd:
        assert default_rd.name == "hclt:vittrack"  # the RD the params name, when rd= is not given
    with pytest.raises(ConfigError, match="params take HCLTParams"):
        hclt_cli.HybridTracker(params="quality.beta=0.7")
    with pytest.raises(ConfigError, match="tau_low"):
        SwitchingParams(tau_low=0.9, tau_high=0.5)  # checked when made, before any tracker
    with pytest.raises(ConfigError, match="params take HCLTParams"):
        next(hclt_cli.track("samples/synthetic/clip.mp4", start_of_clip(), params=3))


def start_of_clip() -> tuple[float, ...]:
    line = (REPO / "samples" / "synthetic" / "groundtruth_rect.txt").read_text().splitlines()[0]
    return tuple(float(v) for v in line.split(","))


def test_the_default_hybrid_is_the_pc_profiles(model_dir):
    with hclt_cli.HybridTracker(model_dir=model_dir) as tracker:
        assert tracker.name == "hclt:lightfc"
        with hclt_cli.HybridTracker(rd="lightfc", params={"quality.beta": 0.7}, model_dir=model_dir) as tuned:
            assert tuned.params is not None and tuned.params.quality.beta == 0.7
            assert tracker.params is not None and tracker.params.quality.beta != 0.7


@pytest.mark.parametrize("box, message", [
    ((1, 2, 3), "expected 4 numbers"),
    ((1, 2, float("nan"), 3), "finite"),
    ((1, 2, 0, 3), "positive"),
    ("abcd", "give a Box or four numbers"),
    ("5555", "give a Box or four numbers"),  # was read digit by digit: a 5x5 box at (5, 5)
    (b"1234", "give a Box or four numbers"),
    ({2: 0, 3: 0, 4: 0, 5: 0}, "give a Box or four numbers"),  # was read key by key
    ((True, True, True, True), "not truth values"),
    (None, "give a Box or four numbers"),
])
def test_bad_boxes_are_one_line_errors(box, message):
    with hclt_cli.create_tracker("kcf") as kcf:
        with pytest.raises(InputError, match=message):
            kcf.init(first_frames(1)[0], box)


@pytest.mark.parametrize("name", ["kcf", "hclt:nanotrack-v2", "cv2-mil"])
@pytest.mark.parametrize("box", [(5000, 5000, 20, 20), (0, 0, 1e9, 1e9)])
def test_a_box_outside_the_frame_is_the_error_hclt_track_gives(name, box, model_dir):
    """Before any detector sees it: KCF reported (5000, 5000) at a low score, the hybrid a
    2-px box, and a 1e9-px box made OpenCV allocate exabytes."""
    with hclt_cli.create_tracker(name, model_dir=model_dir) as tracker:
        with pytest.raises(InputError, match="lies outside the 320x240 frame"):
            tracker.init(first_frames(1)[0], box)


@pytest.mark.parametrize("box, message", [
    ((100, 100, 1, 1), "at least 5x5 px"),  # OpenCV's TrackerMIL never returns from this init
    ((100, 100, 4, 4), "at least 5x5 px"),
    ((305, 100, 20, 20), "wholly inside the 320x240 frame"),  # bad_alloc in OpenCV
    ((100, -3, 20, 20), "wholly inside"),
])
def test_cv2_mil_refuses_the_boxes_opencv_cannot_start_on(box, message):
    with hclt_cli.create_tracker("cv2-mil") as mil:
        with pytest.raises(InputError, match=message):
            mil.init(first_frames(1)[0], box)
        mil.init(first_frames(1)[0], (100, 100, 5, 5))  # the smallest it starts on


def test_bad_frames_names_and_order_are_clear_errors():
    with hclt_cli.create_tracker("kcf") as kcf:
        with pytest.raises(InputError, match="before init"):
            kcf.update(first_frames(1)[0])
        kcf.init(first_frames(1)[0], (10, 10, 20, 20))
        for frame in (None, np.zeros((20, 20), np.uint8), np.zeros((20, 20, 3), np.float32)):
            with pytest.raises(InputError, match="BGR"):
                kcf.update(frame)
    with pytest.raises(ConfigError, match="unknown tracker"):
        hclt_cli.create_tracker("no-such-tracker")
    with pytest.raises(ConfigError):
        hclt_cli.HybridTracker(rd="vittrack", params={"quality.theta_p": 0})


def test_track_runs_source_loop_and_outputs_like_hclt_track(tmp_path, data_root, model_dir):
    """``track()`` from Python: a real sequence folder in, an update per frame out, and the
    same files ``hclt track`` writes (their contents are compared with the CLI's in
    test_track_cli)."""
    from hclt_cli.eval.datasets import load_sequence

    seq = load_sequence(data_root / "otb" / "Crossing")
    updates = list(hclt_cli.track(seq.path, seq.init_box, "hclt:vittrack", model_dir=model_dir, out=tmp_path / "run"))
    assert len(updates) == len(seq.frames)
    assert all(u.record is not None for u in updates) and updates[0].record.frame == 0
    ious = [u.box.iou(g) for u, g in zip(updates, seq.gt, strict=True) if g is not None]
    assert float(np.mean(ious)) > 0.6
    rows = (tmp_path / "run" / "track.csv").read_text().splitlines()
    assert len(rows) == len(seq.frames) + 1  # with its header
    capture, decoded = cv2.VideoCapture(str(tmp_path / "run" / "track.mp4")), 0
    while capture.read()[0]:
        decoded += 1
    assert decoded == len(seq.frames) and (tmp_path / "run" / "track.mcap").stat().st_size > 0


def test_leaving_track_early_finishes_every_output(tmp_path, data_root, model_dir):
    from mcap.reader import make_reader

    from hclt_cli.eval.datasets import load_sequence

    seq = load_sequence(data_root / "otb" / "Crossing")
    run = hclt_cli.track(seq.path, tuple(seq.init_box.as_tuple()), "hclt:vittrack", model_dir=model_dir,
                         out=tmp_path / "run", video=False)
    for n, _ in enumerate(run, start=1):
        if n == 10:
            break
    run.close()  # what leaving a for loop does to a generator once it is dropped
    assert len((tmp_path / "run" / "track.csv").read_text().splitlines()) == 11
    assert not (tmp_path / "run" / "track.mp4").exists()
    with (tmp_path / "run" / "track.mcap").open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == 3 * 10  # a finished file, every message


def test_track_with_a_plain_tracker_yields_updates_but_writes_nothing(data_root, model_dir):
    from hclt_cli.eval.datasets import load_sequence

    seq = load_sequence(data_root / "otb" / "Crossing")
    updates = list(hclt_cli.track(seq.path, seq.init_box, "kcf", model_dir=model_dir, max_frames=20))
    assert len(updates) == 20 and all(u.record is None for u in updates)
    with pytest.raises(InputError, match="need a hybrid"):
        next(hclt_cli.track(seq.path, seq.init_box, "kcf", model_dir=model_dir, out="unused"))


def readme_multi_example() -> str:
    text = (REPO / "README.md").read_text()
    match = re.search(r"<!-- library example: several targets -->\s*```python\n(.*?)```", text, re.S)
    assert match, "README.md has no several-target library example"
    return match.group(1)


def test_the_readme_several_target_example_runs(model_dir):
    result = subprocess.run([sys.executable, "-c", readme_multi_example()], cwd=REPO, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    assert re.match(r"target 1: mean IoU 0\.\d\d over 159 frames", result.stdout), result.stdout


def test_a_multi_tracker_answers_for_every_target_and_shares_one_rd(model_dir, sessions_made):
    frames = first_frames(12)
    boxes = [(166, 153, 44, 32), hclt_cli.Box(20, 20, 40, 40)]
    with hclt_cli.MultiTracker(params={"switching.clock": "modelled"}, model_dir=model_dir) as group:
        loaded = list(sessions_made)
        assert loaded
        first = group.init(frames[0], boxes)
        assert [u.box.as_tuple() for u in first] == [(166, 153, 44, 32), (20, 20, 40, 40)]
        answers = []
        for frame in frames[1:]:
            updates = group.update(frame)
            assert len(updates) == 2 and all(u.record is not None and u.lost is False for u in updates)
            answers.append([u.box for u in updates])
        loop = group._loop
        assert loop.trackers[0].rd is not loop.trackers[1].rd
        assert loop.trackers[0].budget.shared is loop.trackers[1].budget.shared
        group.reset()
        with pytest.raises(InputError, match="before init"):
            group.update(frames[1])
        group.init(frames[0], boxes)  # as many targets: the same loops, started over
        assert group._loop is loop and [[u.box for u in group.update(f)] for f in frames[1:]] == answers
        again = group.init(frames[0], [(166, 153, 44, 32)])  # starts over, with one target
        assert len(again) == 1 and len(group.update(frames[1])) == 1
        assert group._loop.trackers[0].rd is loop.trackers[0].rd and sessions_made == loaded  # nothing loaded again
    with pytest.raises(InputError, match="at least one box"):
        group.init(frames[0], [])
    with pytest.raises(InputError, match="width and height"):
        group.init(frames[0], [(10, 10, 0, 5)])
    with pytest.raises(InputError, match="box 2: init box 900,10,20,20 lies outside the 320x240 frame"):
        group.init(frames[0], [(166, 153, 44, 32), (900, 10, 20, 20)])  # as for one target, and hclt track


def test_track_targets_writes_what_hclt_track_writes_for_several_targets(tmp_path, data_root, model_dir):
    import csv

    from hclt_cli.eval.datasets import load_sequence

    seq = load_sequence(data_root / "otb" / "Crossing")
    boxes = [seq.init_box, (20, 120, 40, 40)]
    frames = list(hclt_cli.track_targets(seq.path, boxes, model_dir=model_dir, out=tmp_path / "run", max_frames=10,
                                         video=False))
    assert len(frames) == 10 and all(len(f) == 2 for f in frames)
    with (tmp_path / "run" / "track.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 20 and rows[1]["target"] == "2" and float(rows[1]["x"]) == 20.0
    with pytest.raises(InputError, match="box 2: init box 900,10,20,20 lies outside"):
        list(hclt_cli.track_targets(seq.path, [seq.init_box, (900, 10, 20, 20)], model_dir=model_dir,
                                    out=tmp_path / "bad"))
    assert not (tmp_path / "bad").exists()
    # one box is still a several-target run: its outputs are those of several targets
    assert len(list(hclt_cli.track_targets(seq.path, [seq.init_box], model_dir=model_dir, out=tmp_path / "one",
                                           max_frames=3, video=False))) == 3
    with (tmp_path / "one" / "track.csv").open(newline="") as f:
        assert [row["target"] for row in csv.DictReader(f)] == ["1"] * 3


def test_a_hybrid_s_bracketed_values_are_the_user_s_for_live_input(tmp_path):
    """Live input sets the target rate to the source's and camera motion on, unless the
    user set them: with the library, in the call's ``params`` or in the tracker's name."""
    from hclt_cli.api import _plan
    from hclt_cli.runner import live_params

    plan = _plan(tmp_path / "clip.mp4", [], "hclt:lightfc[f_target=50,camera_motion=off]", device="pc",
                 params={"beta": 0.7}, model_dir=None, out=None, video=False, mcap=False, live=None,
                 realtime=False, max_frames=None, several=False)
    live = live_params(plan.params, plan.explicit, plan.chosen, 60.0)
    assert live.switching.f_target == 50.0 and not live.observer.camera_motion and live.quality.beta == 0.7
    plain = _plan(tmp_path / "clip.mp4", [], "hclt:lightfc", device="pc", params=None, model_dir=None, out=None,
                  video=False, mcap=False, live=None, realtime=False, max_frames=None, several=False)
    live = live_params(plain.params, plain.explicit, plain.chosen, 60.0)
    assert live.switching.f_target == 60.0 and live.observer.camera_motion


def test_a_caller_that_reuses_one_frame_buffer_gets_the_boxes_of_fresh_frames(data_root, model_dir):
    """A camera's ring of buffers, or ``cap.read(buffer)``, overwrites the array the
    tracker was given last. The hybrid kept the arrays it trains or searches on later
    (the FD's deferred training, the lost target's frame buffer), so its boxes changed
    with the caller's buffer: it keeps copies of what it needs now. Twenty frames of
    Crossing, ten of noise (the target is lost, the search buffers frames), twenty more."""
    from hclt_cli.eval.datasets import load_sequence, read_frame

    seq = load_sequence(data_root / "otb" / "Crossing")
    real = [read_frame(p) for p in seq.frames[:40]]
    rng = np.random.default_rng(5)
    noise = [rng.integers(0, 256, real[0].shape, dtype=np.uint8) for _ in range(10)]
    frames = real[:20] + noise + real[20:]
    params = {"recovery.worker": "inline", "hysteresis.n_bad": 1, "quality.warmup_frames": 0}

    def boxes(reuse: bool) -> list[tuple[float, ...]]:
        buffer = np.empty_like(frames[0])
        out = []
        with hclt_cli.HybridTracker("nanotrack-v2", params=params, model_dir=model_dir) as tracker:
            tracker.init(frames[0], seq.init_box)
            for frame in frames[1:]:
                if reuse:
                    buffer[:] = frame
                result = tracker.update(buffer if reuse else frame.copy())
                out.append(result.box.as_tuple())
                states = result.record.state if result.record is not None else None
                out.append((float(states == "LOST"),))
        return out

    fresh = boxes(reuse=False)
    assert any(state == (1.0,) for state in fresh[1::2])  # the loss happened, the search buffered
    assert boxes(reuse=True) == fresh


def test_a_handle_refuses_what_would_corrupt_its_track_in_one_line(model_dir):
    """Found by an audit of the library: a frame of another size mid-track reached the
    loop (an OpenCV assertion, or boxes outside the frame, and some RDs stayed broken);
    update() after close() said "before init()"; a Box where MultiTracker wants a list of
    boxes, a non-integer max_frames, a device or model_dir of the wrong type, and
    parameter objects of the wrong types were numpy, pathlib or itertools errors, or
    accepted; copying a handle failed inside onnxruntime."""
    import copy

    from hclt_cli.params import HCLTParams, HysteresisParams, QualityParams, SwitchingParams

    frame = first_frames(1)[0]
    for name in ("kcf", "hclt:nanotrack-v2"):
        tracker = hclt_cli.create_tracker(name, model_dir=model_dir)
        tracker.init(frame, (100, 100, 40, 30))
        with pytest.raises(InputError, match=r"a 16x16 frame in a track started on 320x240 frames"):
            tracker.update(np.zeros((16, 16, 3), np.uint8))
        assert tracker.update(frame).box.w > 0  # the track goes on
        with pytest.raises(TypeError, match="is not pickled or copied"):
            copy.deepcopy(tracker)
        tracker.close()
        with pytest.raises(InputError, match=r"update\(\) after close\(\)"):
            tracker.update(frame)
    with hclt_cli.MultiTracker("nanotrack-v2", model_dir=model_dir) as several:
        for boxes in (hclt_cli.Box(100, 100, 40, 30), None, "abcd"):
            with pytest.raises(InputError, match="takes a list of boxes"):
                several.init(frame, boxes)  # type: ignore[arg-type]
    clip = REPO / "samples" / "synthetic" / "clip.mp4"
    for frames in (2.5, "3", True):
        with pytest.raises(InputError, match="max_frames is a whole number"):
            hclt_cli.track(clip, (100, 100, 40, 30), "kcf", max_frames=frames)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="no such file"):  # at the call, not at the first result
        hclt_cli.track(REPO / "no-such.mp4", (100, 100, 40, 30), "kcf")
    for options, message in (({"device": None}, "a device profile is a name"),
                             ({"model_dir": 5}, "model_dir is a path")):
        with pytest.raises(ConfigError, match=message):
            hclt_cli.create_tracker("kcf", **options)  # type: ignore[arg-type]
    for make, message in ((lambda: HCLTParams(quality=5), "HCLTParams.quality = 5: expected QualityParams"),
                          (lambda: SwitchingParams(rd_budget="x"), "rd_budget = 'x': expected float"),
                          (lambda: HysteresisParams(n_bad=2.5), "n_bad = 2.5: expected int"),
                          (lambda: QualityParams(hist_bins=5), "hist_bins = 5: expected tuple")):
        with pytest.raises(ConfigError, match=message):
            make()
    assert SwitchingParams(rd_budget=1).rd_budget == 1  # a whole number is a real number


def test_a_hybrid_dropped_unclosed_stops_its_worker_and_one_handle_takes_one_thread_at_a_time(model_dir):
    """The recovery's worker thread kept a dropped handle's tracker (and its sessions)
    alive for good; two threads stepping one handle broke its state (a numpy broadcast
    error). A finalizer closes a dropped handle, and a lock takes the calls in turn."""
    import gc

    frames = first_frames(30)
    rng = np.random.default_rng(3)
    noise = [rng.integers(0, 256, frames[0].shape, dtype=np.uint8) for _ in range(6)]
    params = {"hysteresis.n_bad": 1, "quality.warmup_frames": 0}  # LOST at once: the worker starts
    before = set(threading.enumerate())
    tracker = hclt_cli.HybridTracker("nanotrack-v2", params=params, model_dir=model_dir)
    tracker.init(frames[0], (100, 100, 40, 30))
    for frame in noise:
        tracker.update(frame)
    workers = [t for t in threading.enumerate() if t not in before and t.name == "hclt-recovery"]
    assert workers  # this tracker's own
    del tracker
    gc.collect()  # on this (the main) thread: the finalizer closes at once
    assert not any(t.is_alive() for t in workers)

    errors: list[BaseException] = []
    with hclt_cli.HybridTracker("nanotrack-v2", params={"recovery.worker": "inline"}, model_dir=model_dir) as shared:
        shared.init(frames[0], (100, 100, 40, 30))

        def step() -> None:
            try:
                for frame in frames[1:]:
                    shared.update(frame)
            except BaseException as err:  # noqa: BLE001 - the test reports it
                errors.append(err)

        workers = [threading.Thread(target=step) for _ in range(2)]
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join()
    assert errors == []
