"""``hclt trax`` as TraX clients run it: driven by the TraX library's own client, and by
the real VOT toolkit in a workspace made from two shared sequences (a rectangle and a
polygon ground truth), through ``vot test``, ``vot evaluate`` and ``vot analysis``,
short-term and long-term (which reads the confidence)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trax
import trax.client
from hclt_process import hclt_here

from hclt_cli.api import TrackerHandle
from hclt_cli.eval.datasets import load_sequence, read_frame
from tests.vot_toolkit import vot_venv

TRACKER = "hclt:vittrack"
FRAMES = 25
INLINE = {"recovery.worker": "inline"}
"""The recovery search on the tracking thread, in the server as in this process: on its
worker thread, how far it gets by each frame depends on the machine's load, and so,
once the target is lost, do the boxes."""


def _expected(frames: list[Path], box: tuple[float, ...], model_dir: Path) -> list[tuple[float, ...]]:
    """The boxes the same tracker gives in this process."""
    with TrackerHandle(TRACKER, model_dir=model_dir, params=INLINE) as handle:
        out = [handle.init(read_frame(frames[0]), box).box.as_tuple()]
        out += [handle.update(read_frame(f)).box.as_tuple() for f in frames[1:]]
    return out


def _serve(model_dir: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "hclt_cli", "trax", "--tracker", TRACKER, "--param",
                             "recovery.worker=inline", "--model-dir", str(model_dir)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "TRAX": "1"}, bufsize=0)


def test_the_trax_client_gets_the_boxes_and_confidences_hclt_tracks(data_root, model_dir):
    seq = load_sequence(data_root / "otb" / "Crossing")
    frames = list(seq.frames[:FRAMES])
    proc = _serve(model_dir)
    assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
    client = trax.client.Client(stream=(proc.stdin.fileno(), proc.stdout.fileno()), timeout=60,
                                log=lambda _message: None)  # vot-trax 4.0.2 fails without a logger
    assert client.tracker_name == TRACKER and set(client.region_formats) == {"rectangle", "polygon"}
    x, y, w, h = seq.init_box.as_tuple()
    # the first box as a polygon: its bounds are the box
    polygon = trax.Polygon.create([(x, y), (x + w, y), (x + w, y + h), (x, y + h)])
    got = [client.initialize({"color": trax.FileImage.create(str(frames[0]))}, [(polygon, {})], {})[0][0]]
    got += [client.frame({"color": trax.FileImage.create(str(f))}, {}, [])[0][0] for f in frames[1:]]
    client.quit()
    assert proc.wait(timeout=30) == 0
    assert proc.stdout.read() == b"" and proc.stderr.read() == b""  # nothing beside the protocol
    expected = _expected(frames, seq.init_box.as_tuple(), model_dir)
    for (region, properties), box in zip(got, expected, strict=True):
        assert region.bounds() == pytest.approx(box, abs=1e-3)  # TraX sends regions as text
        assert 0.0 <= float(properties["confidence"]) <= 1.0


def test_the_served_tracker_gives_the_same_boxes_however_long_its_steps_take(data_root, model_dir, monkeypatch):
    """The VOT toolkit compares the boxes it stores, so ``hclt trax`` schedules on the
    modelled clock: with every step timed as if the machine were many times slower, the
    boxes are the same to the last bit. On the measured clock (its opt-in) they are not,
    which shows that the slowdown reaches the schedule."""
    import time

    from hclt_cli.cli.trax_cmd import open_tracker

    seq = load_sequence(data_root / "otb" / "Crossing")
    frames = [read_frame(f) for f in seq.frames[:FRAMES]]

    def boxes(clock: str) -> list[tuple[float, ...]]:
        params = {"recovery.worker": "inline", "switching.clock": clock}
        with open_tracker(TRACKER, "pc", params, model_dir) as handle:
            out = [handle.init(frames[0], seq.init_box.as_tuple()).box.as_tuple()]
            return out + [handle.update(frame).box.as_tuple() for frame in frames[1:]]

    idle = {clock: boxes(clock) for clock in ("auto", "measured")}
    now = [0.0]

    def slow_clock() -> float:  # 20 ms between any two readings: every stage takes that long
        now[0] += 0.020
        return now[0]

    monkeypatch.setattr(time, "perf_counter", slow_clock)
    busy = {clock: boxes(clock) for clock in ("auto", "measured")}
    assert busy["auto"] == idle["auto"]
    assert busy["measured"] != idle["measured"]


def test_without_a_trax_client_it_says_how_it_is_started(model_dir, monkeypatch):
    monkeypatch.delenv("TRAX", raising=False)
    done = hclt_here("trax", "--model-dir", str(model_dir))
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "hclt trax --ini" in done.stderr


def test_an_unknown_tracker_is_one_line_before_the_handshake(model_dir):
    done = hclt_here("trax", "--tracker", "nosuch", "--model-dir", str(model_dir), env={"TRAX": "1"})
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "unknown tracker 'nosuch'" in done.stderr
    assert "@@TRAX" not in done.stdout


GONE_CLIENT = """
import os, sys, trax, trax.client
client = trax.client.Client(stream=(1, 0), timeout=60, log=lambda _message: None)
client.initialize({"color": trax.FileImage.create(sys.argv[1])}, [(trax.Rectangle.create(10, 10, 20, 20), {})], {})
os._exit(0)
"""


def _kcf_server(stdin: object = subprocess.PIPE) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "hclt_cli", "trax", "--tracker", "kcf"], stdin=stdin,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "TRAX": "1"}, bufsize=0)


@pytest.mark.parametrize("region, reason", [
    ((0, 0, 1e9, 1e9), "init box 0,0,1e.09,1e.09 lies outside"),
    ((float("nan"), 10, 20, 20), "the region to start on is a TraX"),
], ids=["outside", "nan"])
def test_a_region_it_cannot_start_on_ends_the_session_with_its_reason(region, reason, data_root):
    """In the protocol's quit message, as the client reads it; nothing on stderr, which
    the VOT toolkit folds into the protocol's stream. Before: a 1e9-px box made OpenCV
    allocate exabytes, and a rectangle with a NaN (which TraX turns into a "special"
    region) was taken for a polygon; both ended in a traceback, the client told only
    that the server was gone."""
    frame = load_sequence(data_root / "otb" / "Crossing").frames[0]
    proc = _kcf_server()
    assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
    client = trax.client.Client(stream=(proc.stdin.fileno(), proc.stdout.fileno()), timeout=60,
                                log=lambda _message: None)
    with pytest.raises(trax.TraxException, match=f"terminated the session: {reason}"):
        client.initialize({"color": trax.FileImage.create(str(frame))}, [(trax.Rectangle.create(*region), {})], {})
    assert proc.wait(timeout=30) == 2 and proc.stderr.read() == b""


def test_a_client_gone_mid_session_is_one_line_and_a_clean_exit(data_root):
    """A client process that dies after its first request (no quit). A stream that is not
    TraX, or none, ends the same way: the server's wait for a request fails."""
    proc = _kcf_server()
    assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
    frame = load_sequence(data_root / "otb" / "Crossing").frames[0]
    gone = subprocess.run([sys.executable, "-c", GONE_CLIENT, str(frame)], stdin=proc.stdout, stdout=proc.stdin,
                          timeout=60)
    assert gone.returncode == 0
    proc.stdin.close()
    assert proc.wait(timeout=60) == 2
    stderr = proc.stderr.read()
    assert stderr.decode().count("\n") == 1, stderr
    assert stderr.startswith(b"hclt: error: the TraX client") and b"Traceback" not in stderr, stderr


@pytest.mark.parametrize("sent", [b"", b"not TraX at all\n", b"@@TRAX:hello\n", b"@@TRAX:hello\n@@TRAX:quit\n"],
                         ids=["nothing", "garbage", "a stray hello", "a stray hello, then quit"])
def test_a_client_s_end_of_input_ends_the_session(sent):
    """Whatever came before it, the end of the client's input ends the server: libtrax's
    own wait read on past it forever after a stray ``hello`` (a core at 100 %), so the
    server reads it through a relay that turns the end into a quit. Without a quit of the
    client's, the exit is the one line of a client gone; after one, a clean exit."""
    proc = _kcf_server()
    try:
        _, stderr = proc.communicate(sent, timeout=60)
    finally:
        proc.kill()
    if sent.endswith(b"quit\n"):
        assert proc.returncode == 0 and stderr == b"", stderr
    else:
        assert proc.returncode == 2, stderr
        assert stderr.decode().count("\n") == 1 and stderr.startswith(b"hclt: error: the TraX client"), stderr


STACK = """title: hclt in the VOT toolkit
experiments:
  unsupervised:
    type: unsupervised
    repetitions: 1
    analyses:
      - type: average_accuracy
        name: average_accuracy
      - type: average_tpr
        name: average_tpr
      - type: pr_curve
      - type: f_curve
"""
"""One run of each sequence (the toolkit starts a server per run) that both a short-term
analysis (VOT's unsupervised average accuracy) and the long-term ones, which read the
confidence, analyse."""

READ_RESULTS = """
import json, sys
from vot.tracker import Trajectory
from vot.workspace import Workspace
workspace = Workspace.load(sys.argv[1])
tracker = workspace.registry["hclt"]
out = {}
for name, experiment in workspace.stack.experiments.items():
    for sequence in workspace.dataset:
        t = Trajectory.read(experiment.results(tracker, sequence), sequence.name + "_001")
        out[name + "/" + sequence.name] = [[r.x, r.y, r.width, r.height] for r in t.regions()[1:]]
json.dump(out, sys.stdout)
"""


def _toolkit_box(box: tuple[float, ...], layout: str) -> tuple[float, ...]:
    """The first box as the VOT toolkit holds it, and so sends it: its regions are
    float32, a rectangle's ``x, y, w, h`` or (VOT's ``bag``) a polygon's corners, whose
    bounds the server takes. Started from the float64 box instead, the same tracker's
    boxes part by more than the comparison's 1e-3 px within 25 frames of ``bag``."""
    def f32(v: float) -> float:
        return float(np.float32(v))

    x, y, w, h = box
    if layout == "vot":
        return f32(x), f32(y), f32(x + w) - f32(x), f32(y + h) - f32(y)
    return f32(x), f32(y), f32(w), f32(h)


def _workspace(root: Path, data_root: Path, model_dir: Path, stack: str = STACK, frames: int = FRAMES,
               fps: float = 30) -> Path:
    """Crossing (rectangles, under ``color/`` with a ``sequence`` file) and bag (polygons,
    frames flat), their first ``frames`` frames at ``fps``, and an entry for hclt."""
    (root / "sequences").mkdir(parents=True)
    names = []
    for source, layout in ((data_root / "otb" / "Crossing", "otb"), (data_root / "vot" / "bag", "vot")):
        seq = load_sequence(source, dataset=layout)
        target = root / "sequences" / seq.name
        (target / "color").mkdir(parents=True)
        for i, frame in enumerate(seq.frames[:frames], start=1):
            (target / "color" / f"{i:08d}.jpg").symlink_to(frame.resolve())
        gt = (source / ("groundtruth_rect.txt" if layout == "otb" else "groundtruth.txt")).read_text().splitlines()
        (target / "groundtruth.txt").write_text("\n".join(r.replace("\t", ",") for r in gt[:frames]) + "\n")
        (target / "sequence").write_text(f"channels.color=color/%08d.jpg\nfps={fps:g}\n")
        names.append(seq.name)
    (root / "sequences" / "list.txt").write_text("\n".join(names) + "\n")
    (root / "stack.yaml").write_text(stack)
    (root / "config.yaml").write_text("registry:\n- ./trackers.ini\nstack: ./stack.yaml\n")
    ini = hclt_here("trax", "--tracker", TRACKER, "--model-dir", str(model_dir), "--param", "recovery.worker=inline",
                    "--ini", "hclt")
    assert ini.returncode == 0 and ini.stderr == "", ini.stderr
    (root / "trackers.ini").write_text(ini.stdout)
    return root


@pytest.mark.slow
def test_the_vot_toolkit_tests_evaluates_and_analyses_hclt(tmp_path, data_root, model_dir):
    vot = vot_venv() / "bin" / "vot"
    workspace = _workspace(tmp_path / "workspace", data_root, model_dir)

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        done = subprocess.run([str(vot), *args], cwd=workspace, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        return done

    run("test", "hclt")
    run("evaluate", "--workspace", str(workspace), "hclt")
    run("analysis", "--workspace", str(workspace), "--format", "json", "--name", "hclt", "hclt")
    report = json.loads((workspace / "analysis" / "hclt.json").read_text())
    accuracy, (precision_recall_f,), *_ = report["results"]["unsupervised"]["results"]
    assert 0 < accuracy[0][0] <= 1  # the short-term analysis: the boxes' mean overlap
    assert len(precision_recall_f) == 3 and all(0 <= v <= 1 for v in precision_recall_f)  # the long-term one's
    stored = json.loads(subprocess.run([str(vot.parent / "python"), "-c", READ_RESULTS, str(workspace)],
                                       capture_output=True, text=True, check=True).stdout)
    for name, source, layout in (("Crossing", data_root / "otb" / "Crossing", "otb"),
                                 ("bag", data_root / "vot" / "bag", "vot")):
        seq = load_sequence(source, dataset=layout)
        expected = _expected(list(seq.frames[:FRAMES]), _toolkit_box(seq.init_box.as_tuple(), layout), model_dir)[1:]
        got = [value for box in stored[f"unsupervised/{name}"] for value in box]
        assert got == pytest.approx([v for box in expected for v in box], abs=1e-3)  # hclt's boxes, stored
        folder = workspace / "results" / "hclt" / "unsupervised" / name
        confidence = (folder / f"{name}_001_confidence.value").read_text().split()
        assert len(confidence) == FRAMES and all(0.0 <= float(c) <= 1.0 for c in confidence)


REALTIME_STACK = """title: hclt in the VOT toolkit's real-time experiment
experiments:
  realtime:
    type: unsupervised
    repetitions: 1
    realtime:
      grace: 3
"""

READ_TIMES = """
import json, sys
from vot.tracker import Trajectory
from vot.workspace import Workspace
workspace = Workspace.load(sys.argv[1])
tracker = workspace.registry["hclt"]
experiment = workspace.stack.experiments["realtime"]
out = {}
for sequence in workspace.dataset:
    t = Trajectory.read(experiment.results(tracker, sequence), sequence.name + "_001")
    regions = t.regions()
    out[sequence.name] = [[None] + [[r.x, r.y, r.width, r.height] for r in regions[1:]],
                          [float(t.properties(i).get("time", 0)) for i in range(len(regions))]]
json.dump(out, sys.stdout)
"""
VOT_WITH_REALTIME_RUN = """
import sys
import vot.tracker
import vot.tracker.trax
# vot-toolkit 0.9.0 cannot run its own real-time experiment over TraX, for two reasons,
# each mended here with the toolkit's own behaviour:
# 1. RealtimeTrackerRuntime derives from TrackerRuntime, whose run() only raises; the
#    run() of OnlineTrackerRuntime drives a runtime's initialize() and update(), which
#    are what RealtimeTrackerRuntime implements (its repository has since derived it
#    from OnlineTrackerRuntime);
# 2. its update() passes new=None to the TraX runtime, which takes only an empty list
#    as "no new object" for a single-object tracker.
vot.tracker.RealtimeTrackerRuntime.run = vot.tracker.OnlineTrackerRuntime.run
trax_update = vot.tracker.trax.TraxTrackerRuntime.update
vot.tracker.trax.TraxTrackerRuntime.update = (
    lambda self, frame, new=None, properties=None: trax_update(self, frame, [] if new is None else new, properties))
from vot.utilities.cli import main
sys.argv[0] = "vot"
sys.exit(main())
"""
RT_FRAMES = 40
RT_FPS = 1000
"""Frames 1 ms apart: a TraX round trip with an RD step is more than two intervals long,
so after the three forgiven late steps the toolkit skips frames, on an idle machine as
on a busy one (a busier one only skips more)."""


def _sent_boxes(frames: list[Path], box: tuple[float, ...], sent: list[int], model_dir: Path) -> dict[int, tuple]:
    """The boxes hclt gives on the frames the toolkit sent, in order (over TraX it sees
    nothing of the frames skipped between them)."""
    with TrackerHandle(TRACKER, model_dir=model_dir, params=INLINE) as handle:
        handle.init(read_frame(frames[0]), box)
        return {i: handle.update(read_frame(frames[i])).box.as_tuple() for i in sent}


@pytest.mark.slow
def test_the_vot_toolkit_s_realtime_experiment_stores_hclt_s_boxes_and_repeats_them_for_skipped_frames(
        tmp_path, data_root, model_dir):
    python = vot_venv() / "bin" / "python"
    workspace = _workspace(tmp_path / "workspace", data_root, model_dir, REALTIME_STACK, RT_FRAMES, RT_FPS)
    done = subprocess.run([str(python), "-c", VOT_WITH_REALTIME_RUN, "evaluate", "--workspace", str(workspace),
                           "hclt"], cwd=workspace, capture_output=True, text=True, timeout=600)
    # the toolkit exits 0 after a tracker error too, saying so
    output = done.stdout + done.stderr
    assert done.returncode == 0 and "interrupted" not in output, done.stdout[-2000:] + done.stderr[-2000:]
    stored = json.loads(subprocess.run([str(python), "-c", READ_TIMES, str(workspace)],
                                       capture_output=True, text=True, check=True).stdout)
    for name, source, layout in (("Crossing", data_root / "otb" / "Crossing", "otb"),
                                 ("bag", data_root / "vot" / "bag", "vot")):
        seq = load_sequence(source, dataset=layout)
        regions, times = stored[name]
        # the toolkit's time is 0 for a frame it answered itself, with the last answer
        sent = [i for i in range(1, RT_FRAMES) if times[i] > 0]
        skipped = [i for i in range(1, RT_FRAMES) if times[i] == 0]
        assert sent[:3] == [1, 2, 3] and skipped, (name, sent)  # the grace, then late steps
        expected = _sent_boxes(list(seq.frames[:RT_FRAMES]), _toolkit_box(seq.init_box.as_tuple(), layout), sent,
                               model_dir)
        for i in sent:
            assert regions[i] == pytest.approx(list(expected[i]), abs=1e-3), (name, i)  # hclt's box, stored
        for i in skipped:
            assert regions[i] == regions[i - 1], (name, i)  # the last answer, repeated


def test_a_vot_or_got10k_session_searches_inline_unless_told_otherwise(model_dir):
    """Their boxes must not depend on when a search's worker finishes."""
    from hclt_cli.cli.trax_cmd import open_tracker
    from hclt_cli.integrations.got10k import Got10kTracker

    with open_tracker(TRACKER, "pc", {}, model_dir) as handle:
        assert handle.params is not None and handle.params.recovery.worker == "inline"
    with open_tracker(TRACKER, "pc", {"recovery.worker": "thread"}, model_dir) as handle:
        assert handle.params is not None and handle.params.recovery.worker == "thread"
    for params, worker in ((None, "inline"), ({"beta": 0.7}, "inline"), ([{"recovery.worker": "thread"}], "thread")):
        adapter = Got10kTracker(TRACKER, params=params, model_dir=model_dir)
        adapter.init(np.zeros((120, 160, 3), np.uint8), [40, 30, 30, 30])
        assert adapter._handle is not None and adapter._handle.params is not None
        assert adapter._handle.params.recovery.worker == worker
        adapter.close()
