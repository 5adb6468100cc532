"""The same ``hclt eval`` on an idle machine and while another process keeps a core busy
writes the same result files for every hybrid: the schedule reads the modelled clock,
not the wall clock. Only ``_time.txt`` (the measured times) may differ. And the files do
not depend on which BLAS kernels numpy's OpenBLAS picks for the CPU."""

from __future__ import annotations

import filecmp
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hclt_process import hclt_here
from short_sequences import cut_root

from hclt_cli.eval.datasets import load_sequence

pytestmark = pytest.mark.slow

TRACKERS = [
    "hclt:vittrack",
    # the speed rule active (a target the RD cannot meet): the case a wall clock schedules
    # differently on a busy machine
    "hclt:vittrack[f_target=250]",
]


FRAMES = 60
"""Of Crossing and book: enough for the speed rule to schedule FD frames on book."""


def _eval(results: Path, root: Path, model_dir: Path) -> None:
    """``hclt eval --jobs 2`` (two worker processes, as a user's evaluation on two cores)."""
    done = hclt_here("eval", "--root", str(root), "--trackers", ",".join(TRACKERS), "--results", str(results),
                     "--model-dir", str(model_dir), "--no-plots", "--jobs", "2")
    assert done.returncode == 0, done.stderr


def _same_files(a: Path, b: Path) -> int:
    """Assert that every result file below ``a`` is in ``b`` with the same bytes (the
    measured times and the report aside); returns how many were compared."""
    compared = 0
    for path in sorted(a.rglob("*")):
        if not path.is_file() or path.name.endswith("_time.txt") or path.name == "report.json":
            continue
        twin = b / path.relative_to(a)
        assert twin.is_file(), twin
        assert filecmp.cmp(path, twin, shallow=False), f"{path.relative_to(a)} differs between the runs"
        compared += 1
    return compared


def _burn() -> subprocess.Popen[bytes]:
    """A process that keeps one core busy until it is killed."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def test_an_evaluation_on_a_busy_machine_gives_the_same_files(tmp_path, data_root, model_dir):
    idle, busy = tmp_path / "idle", tmp_path / "busy"
    root = cut_root(data_root, ["Crossing", "book"], tmp_path / "data", FRAMES)
    _eval(idle, root, model_dir)
    burner = _burn()
    try:
        _eval(busy, root, model_dir)
    finally:
        burner.kill()
        burner.wait()
    compared = _same_files(idle, busy)
    # a boxes file, a records file per sequence, a config and an (empty) lock per tracker,
    # and the (empty) lock the reports are written under
    assert compared == len(TRACKERS) * (2 * 2 + 2) + 1
    # and the speed rule really scheduled: some FD frames where the RD cannot keep up
    records = (idle / "otb" / "hclt_vittrack[f_target=250]" / "book_records.csv").read_text()
    assert ",FD," in records


# Tracks a sequence as ``hclt eval`` does (inline recovery, modelled clock) and prints
# every record at full precision.
_TRACK_ONE = r"""
import sys
from pathlib import Path
from hclt_cli.eval.datasets import load_sequence
from hclt_cli.eval.runner import EvalSetup, Job, track_job
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder
seq = load_sequence(Path(sys.argv[1]), dataset="vot")
builder = TrackerBuilder(Path(sys.argv[2]), "pc", (("recovery.worker", "inline"),))
setup = EvalSetup("otb", Path("."), builder, RuntimeConfig(intra_op_threads=1))
_, records = track_job(Job(sys.argv[3], seq), setup, lambda frames: None)
for r in records:
    print(repr((r.x, r.y, r.w, r.h, r.q_t, r.kf_cx, r.kf_vx, r.score, r.detector)))
"""


def test_the_boxes_do_not_depend_on_the_blas_kernels_numpy_picks(data_root, model_dir):
    """OpenBLAS chooses its kernels by CPU model (``OPENBLAS_CORETYPE`` overrides the
    choice), and kernels round differently: when the loop's arithmetic went through BLAS,
    an evaluation on another CPU gave other boxes. The default kernels and the oldest
    x86-64 ones must give the same records, to the last bit."""
    outputs, cores = {}, {}
    for name, core in (("default", None), ("prescott", "Prescott")):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        if core is not None:
            env["OPENBLAS_CORETYPE"] = core
        shown = subprocess.run([sys.executable, "-c", "import numpy"], env={**env, "OPENBLAS_VERBOSE": "2"},
                               capture_output=True, text=True, check=True)
        cores[name] = (shown.stdout + shown.stderr).strip()
        done = subprocess.run([sys.executable, "-c", _TRACK_ONE, str(data_root / "vot" / "bag"), str(model_dir),
                               "hclt:nanotrack-v2"], env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        outputs[name] = done.stdout.splitlines()
    assert all(c.startswith("Core:") for c in cores.values()) and len(set(cores.values())) == 2, cores
    assert len(outputs["default"]) == len(load_sequence(data_root / "vot" / "bag", dataset="vot").frames)
    assert outputs["default"] == outputs["prescott"]
