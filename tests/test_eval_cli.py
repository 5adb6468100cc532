"""``hclt eval`` as a user runs it: results layout, cache, stale configurations, report,
plots, long-term scores, and one-line errors for bad input."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import hclt_process
import pytest
from short_sequences import cut_root
from strict_json import load_strict

pytestmark = pytest.mark.slow


def hclt(*args: str) -> subprocess.CompletedProcess[str]:
    """In this process: nothing here but the SIGTERM test needs a process of its own."""
    return hclt_process.hclt_here(*args)


@pytest.fixture()
def small_root(tmp_path, data_root) -> Path:
    """Two real sequences, shortened to 40 frames so the test stays quick."""
    root = tmp_path / "data"
    for name in ("Crossing", "Girl"):
        src = data_root / "otb" / name
        dst = root / name / "img"
        dst.mkdir(parents=True)
        for frame in sorted((src / "img").iterdir())[:40]:
            shutil.copy(frame, dst / frame.name)
        rows = (src / "groundtruth_rect.txt").read_text().splitlines()[:40]
        (root / name / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    return root


def test_runs_caches_and_reports(small_root, tmp_path, model_dir):
    results = tmp_path / "results"
    args = ["eval", "--root", str(small_root), "--trackers", "kcf,vittrack,hclt:vittrack", "--results",
            str(results), "--model-dir", str(model_dir), "--longterm"]
    first = hclt(*args)
    assert first.returncode == 0, first.stderr
    assert "6 to run" in first.stdout
    for tracker in ("kcf", "vittrack", "hclt_vittrack"):
        for seq in ("Crossing", "Girl"):
            rows = (results / "otb" / tracker / f"{seq}.txt").read_text().splitlines()
            assert len(rows) == 40 and len(rows[0].split(",")) == 5
            assert (results / "otb" / tracker / f"{seq}_time.txt").is_file()
    assert (results / "otb" / "hclt_vittrack" / "Crossing_records.csv").is_file()
    report = load_strict(results / "otb" / "report.json")  # --longterm scores have ±inf thresholds
    assert set(report["trackers"]) == {"kcf", "vittrack", "hclt:vittrack"}
    assert 0 < report["trackers"]["vittrack"]["sequence_mean"]["auc"] <= 20 / 21
    assert "hclt:vittrack" in report["longterm"]
    assert report["longterm"]["hclt:vittrack"]["redetection"]["absent_frames"] == 0
    assert "nothing to say about re-detection" in first.stdout  # Crossing and Girl never lose it
    for plot in ("success.png", "precision.png", "longterm_pr.png", "failure_roc.png"):
        assert (results / "otb" / plot).stat().st_size > 1000
    assert "Base tracker vs hybrid" in first.stdout

    again = hclt(*args)
    assert again.returncode == 0 and "6 runs cached, 0 to run" in again.stdout

    changed = hclt(*args, "--param", "beta=0.7")
    assert changed.returncode == 0
    assert "4 runs cached, 2 to run" in changed.stdout  # only the hybrid's configuration changed


def test_another_selection_keeps_the_report_it_would_overwrite(small_root, tmp_path, model_dir):
    """Scoring a subset again (or other trackers) into the same folder takes names of its
    own; the same selection again rewrites its own report."""
    results = tmp_path / "results"
    base = ["eval", "--root", str(small_root), "--trackers", "kcf", "--results", str(results),
            "--model-dir", str(model_dir)]
    whole = hclt(*base)
    assert whole.returncode == 0, whole.stderr
    folder = results / "otb"
    report, success = folder / "report.json", folder / "success.png"
    before = report.read_bytes(), success.read_bytes()
    assert load_strict(report)["selection"]["sequences"] == ["Crossing", "Girl"]

    part = hclt(*base, "--sequences", "Girl")
    assert part.returncode == 0, part.stderr
    assert (report.read_bytes(), success.read_bytes()) == before
    subset = load_strict(folder / "report-2.json")
    assert set(subset["trackers"]["kcf"]["sequences"]) == {"Girl"}
    assert (folder / "success-2.png").stat().st_size > 1000
    said = " ".join(part.stdout.split())  # the console wraps long paths
    assert "report-2.json" in said and "it is kept" in said

    again = hclt(*base)
    assert again.returncode == 0, again.stderr
    assert not (folder / "report-3.json").exists()
    assert load_strict(report)["selection"]["sequences"] == ["Crossing", "Girl"]
    assert "report-2.json" not in again.stdout


@pytest.mark.parametrize("case, message", [
    ("missing-root", "not a directory"),
    ("unknown-tracker", "unknown tracker"),
    ("corrupt-model", "truncated"),
    ("missing-model", "hclt models pull"),
    ("short-sequence", "but 40 rows"),
    ("mixed-sizes", "is 100x80 but the first is"),
    ("first-box-outside", "the ground truth's first box 5000,5000,10,10 lies outside"),
])
def test_bad_input_gives_one_line(case, message, small_root, tmp_path, model_dir):
    root, trackers, models = str(small_root), "kcf", str(model_dir)
    if case == "missing-root":
        root = str(tmp_path / "nowhere")
    elif case == "unknown-tracker":
        trackers = "nosuch"
    elif case in ("corrupt-model", "missing-model"):
        bad = tmp_path / "models"
        (bad / "vittrack_2023").mkdir(parents=True)
        data = (model_dir / "vittrack_2023" / "vitTracker.onnx").read_bytes()[:1000]
        (bad / "vittrack_2023" / "vitTracker.onnx").write_bytes(data)
        trackers, models = ("vittrack" if case == "corrupt-model" else "nanotrack-v3"), str(bad)
    elif case == "short-sequence":
        for frame in sorted((small_root / "Girl" / "img").iterdir())[30:]:
            frame.unlink()
    elif case == "mixed-sizes":  # a frame of another size was a traceback from the hybrid, a score from KCF
        frame = sorted((small_root / "Girl" / "img").iterdir())[20]
        cv2.imwrite(str(frame), cv2.resize(cv2.imread(str(frame)), (100, 80)))
        trackers = "kcf,hclt:nanotrack-v2"
    elif case == "first-box-outside":  # was scored as if a tracker could start there
        rows = (small_root / "Girl" / "groundtruth_rect.txt").read_text().splitlines()
        (small_root / "Girl" / "groundtruth_rect.txt").write_text("\n".join(["5000,5000,10,10", *rows[1:]]) + "\n")
    result = hclt("eval", "--root", root, "--trackers", trackers, "--model-dir", models,
                  "--results", str(tmp_path / "r"))
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and len(lines) == 1, result.stderr
    assert message in lines[0] and "Traceback" not in result.stderr


def test_a_change_to_the_loop_invalidates_stored_results(tmp_path, small_root, model_dir):
    """One changed line in hclt_cli/loop/ gives the package another fingerprint, and
    results stored under another fingerprint are run again."""
    import numpy as np

    import hclt_cli
    from hclt_cli.eval.datasets import discover
    from hclt_cli.eval.results import SequenceResult, write_result
    from hclt_cli.eval.runner import EvalSetup, mark_configs, package_fingerprint, pending_jobs
    from hclt_cli.modelstore.manifest import find_manifest
    from hclt_cli.runtime.config import RuntimeConfig
    from hclt_cli.trackers import TrackerBuilder

    copy = tmp_path / "hclt_cli"
    shutil.copytree(Path(hclt_cli.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = package_fingerprint(copy, find_manifest())
    warmup = copy / "loop" / "warmup.py"
    warmup.write_text(warmup.read_text().replace("SEED_CALLS = 3", "SEED_CALLS = 4"))
    changed = package_fingerprint(copy, find_manifest())
    assert changed != before

    setup = EvalSetup("otb", tmp_path / "results", TrackerBuilder(model_dir), RuntimeConfig())
    seqs = discover(small_root)
    mark_configs(["hclt:vittrack"], setup)
    for seq in seqs:  # finished results, made with the configuration of now
        n = len(seq.frames)
        write_result(setup.results_dir, "otb", "hclt:vittrack", seq.name,
                     SequenceResult(tuple([seq.init_box] * n), np.ones(n), np.zeros(n), np.zeros(n)))
    assert pending_jobs(["hclt:vittrack"], seqs, setup)[0] == []
    config = setup.results_dir / "otb" / "hclt_vittrack" / "config.json"
    stored = json.loads(config.read_text())
    assert stored["source"] and stored["models"]["vittrack"] and stored["libraries"]["onnxruntime"]
    assert stored["cpu"]["machine"] and stored["cpu"]["isa"]
    for key, value in (("source", changed), ("cpu", {**stored["cpu"], "isa": "another CPU"})):
        # the same results, as if made by the changed package, or on another processor
        config.write_text(json.dumps({**stored, key: value}))
        todo, done = pending_jobs(["hclt:vittrack"], seqs, setup)
        assert len(todo) == len(seqs) and not done


@pytest.mark.parametrize(("signum", "status", "said"), [
    (signal.SIGTERM, 143, "hclt: error: terminated by SIGTERM; finished sequences are kept"),
    (signal.SIGINT, 130, "hclt: error: interrupted by Ctrl-C; finished sequences are kept"),
], ids=["SIGTERM", "SIGINT"])
def test_a_signal_keeps_the_finished_sequences_and_the_rerun_does_the_rest(signum, status, said, tmp_path,
                                                                           data_root, model_dir):
    """Five sequences of 60 frames: each job lasts several polling intervals, so the
    signal sent once the first result is in lands before the last one is done. Ctrl-C
    says what is kept as SIGTERM does (it said only "aborted"). A result counts once its
    boxes file is there (written last): counted by its times file, a signal landing
    between the two on a busy machine left a sequence the rerun rightly ran again."""
    root = cut_root(data_root, ["Crossing", "Girl", "Biker", "bag", "book"], tmp_path / "data", 60)
    results = tmp_path / "results"
    args = ["eval", "--root", str(root), "--trackers", "vittrack", "--results", str(results),
            "--model-dir", str(model_dir), "--no-plots", "--jobs", "1"]
    proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ))
    tracker_dir = results / "otb" / "vittrack"

    def finished() -> list[str]:  # a sequence's boxes file is written last, so it marks the result whole
        return sorted(p.stem for p in tracker_dir.glob("*.txt") if not p.name.endswith("_time.txt"))

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not finished():
        time.sleep(0.05)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == status, stderr
    assert stderr.strip().splitlines()[-1].startswith(said), stderr
    assert "Traceback" not in stderr
    kept = finished()
    assert 1 <= len(kept) < 5, kept  # some finished, not all
    again = hclt(*args)  # no signal: in this process
    assert again.returncode == 0, again.stderr
    assert f"{len(kept)} runs cached, {5 - len(kept)} to run" in again.stdout + again.stderr


def test_jobs_run_sequence_by_sequence_so_speed_ratios_are_measured_side_by_side(tmp_path, small_root, model_dir):
    """Every tracker on a sequence before the next sequence, in the order the trackers
    were given: a load change during a long run then hits every tracker's FPS alike."""
    from hclt_cli.eval.datasets import discover
    from hclt_cli.eval.runner import EvalSetup, pending_jobs
    from hclt_cli.runtime.config import RuntimeConfig
    from hclt_cli.trackers import TrackerBuilder

    setup = EvalSetup("otb", tmp_path / "results", TrackerBuilder(model_dir), RuntimeConfig())
    seqs = discover(small_root)
    assert len(seqs) >= 2
    todo, done = pending_jobs(["vittrack", "hclt:vittrack", "kcf"], seqs, setup)
    assert not done
    expected = [(s.name, t) for s in seqs for t in ("vittrack", "hclt:vittrack", "kcf")]
    assert [(j.sequence.name, j.tracker) for j in todo] == expected
    rerun, none = pending_jobs(["vittrack", "hclt:vittrack", "kcf"], seqs, setup, rerun=True)
    assert [(j.sequence.name, j.tracker) for j in rerun] == expected and not none


def test_a_sequence_whose_target_never_shows_again_is_left_out_of_the_longterm_measures(
        small_root, tmp_path, model_dir):
    """Recall is a share of the frames that show the target: a sequence with none after
    its first frame cannot be scored long-term. It is left out with a note (its AUC still
    counts); with no other sequence there is nothing to score, and one line says so."""
    gt = small_root / "Girl" / "groundtruth_rect.txt"
    rows = gt.read_text().splitlines()
    gt.write_text("\n".join([rows[0]] + ["0,0,0,0"] * (len(rows) - 1)) + "\n")
    base = ["eval", "--root", str(small_root), "--trackers", "kcf", "--model-dir", str(model_dir), "--longterm",
            "--no-plots"]
    result = hclt(*base, "--results", str(tmp_path / "r"))
    assert result.returncode == 0, result.stderr
    assert "leave out Girl" in result.stdout
    report = load_strict(tmp_path / "r" / "otb" / "report.json")
    assert set(report["longterm"]["kcf"]["sequences"]) == {"Crossing"}
    alone = hclt(*base, "--sequences", "Girl", "--results", str(tmp_path / "r2"))
    lines = alone.stderr.strip().splitlines()
    assert alone.returncode != 0 and len(lines) == 1 and "Traceback" not in alone.stderr, alone.stderr
    assert "none of the 1 here" in lines[0]
    assert not (tmp_path / "r2").exists()  # refused before any sequence ran


def test_a_calibration_file_that_is_not_one_is_refused_even_where_no_hybrid_needs_it(small_root, tmp_path,
                                                                                   model_dir):
    """Read only for the hybrids' clock or --realtime, a wrong file given beside plain
    trackers went unread and the evaluation said nothing; it is one line now."""
    wrong = tmp_path / "calibration.json"
    wrong.write_text("not json\n")
    result = hclt("eval", "--root", str(small_root), "--trackers", "kcf", "--calibration", str(wrong),
                  "--model-dir", str(model_dir), "--results", str(tmp_path / "r"))
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and len(lines) == 1 and "is not JSON" in lines[0], result.stderr
    assert not (tmp_path / "r").exists()


def test_results_inside_a_sequence_and_a_selection_of_nothing_are_refused(small_root, tmp_path, model_dir):
    """Results written into a sequence's folder (a VOT sequence keeps its frames there)
    made the next run read the plots as frames; --sequences ',' was a traceback."""
    base = ["eval", "--root", str(small_root), "--trackers", "kcf", "--model-dir", str(model_dir), "--no-plots"]
    for extra, message in ((["--results", str(small_root / "Girl" / "res")], "lies in the folder of sequence Girl"),
                           (["--results", str(tmp_path / "r"), "--sequences", ","], "names no sequence"),
                           (["--results", str(tmp_path / "r"), "--sequences", ""], "names no sequence")):
        result = hclt(*base, *extra)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr
    assert not (small_root / "Girl" / "res").exists() and not (tmp_path / "r").exists()


def test_a_broken_sequence_blocks_only_an_evaluation_that_asks_for_it(small_root, tmp_path, model_dir):
    """One unreadable sequence folder in a large root (its ground truth empty) stopped
    every evaluation below it, of any sequence; now only one of it, or of them all."""
    (small_root / "Broken" / "img").mkdir(parents=True)
    shutil.copy(next((small_root / "Girl" / "img").iterdir()), small_root / "Broken" / "img")
    (small_root / "Broken" / "groundtruth_rect.txt").write_text("")
    base = ["eval", "--root", str(small_root), "--trackers", "kcf", "--model-dir", str(model_dir), "--no-plots"]
    chosen = hclt(*base, "--results", str(tmp_path / "chosen"), "--sequences", "Girl")
    assert chosen.returncode == 0, chosen.stderr
    assert (tmp_path / "chosen" / "otb" / "kcf" / "Girl.txt").is_file()
    for extra in ([], ["--sequences", "Broken,Girl"]):
        result = hclt(*base, "--results", str(tmp_path / "all"), *extra)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and "groundtruth_rect.txt is empty" in lines[0], result.stderr


def test_results_of_other_settings_are_said_before_they_are_replaced(small_root, tmp_path, model_dir):
    """The same --results with another --param runs the tracker again over its stored
    results (the README says so); that was said only of the report, which is kept."""
    base = ["eval", "--root", str(small_root), "--sequences", "Girl", "--trackers", "hclt:nanotrack-v2",
            "--model-dir", str(model_dir), "--results", str(tmp_path / "r"), "--no-plots"]
    first = hclt(*base)
    assert first.returncode == 0 and "another configuration" not in first.stdout, first.stderr
    other = hclt(*base, "--param", "quality.beta=0.5")
    assert other.returncode == 0, other.stderr
    assert (f"{tmp_path / 'r' / 'otb' / 'hclt_nanotrack-v2'} holds hclt:nanotrack-v2's results of another "
            "configuration (quality.beta); they are run again and replaced") in " ".join(other.stdout.split())
    again = hclt(*base, "--param", "quality.beta=0.5")
    assert again.returncode == 0 and "another configuration" not in again.stdout  # cached: nothing replaced
