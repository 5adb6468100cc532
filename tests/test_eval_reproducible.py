"""The same ``hclt eval`` on an idle machine and while another process keeps a core busy
writes the same result files for every hybrid: the schedule reads the modelled clock,
not the wall clock. Only ``_time.txt`` (the measured times) may differ."""

from __future__ import annotations

import filecmp
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

TRACKERS = [
    "hclt:vittrack",
    # the speed rule active (a target the RD cannot meet): the case a wall clock schedules
    # differently on a busy machine
    "hclt:vittrack[f_target=250]",
]


def _eval(results: Path, data_root: Path, model_dir: Path) -> None:
    args = [sys.executable, "-m", "hclt_cli", "eval", "--root", str(data_root), "--sequences", "Crossing,book",
            "--trackers", ",".join(TRACKERS), "--results", str(results), "--model-dir", str(model_dir),
            "--no-plots", "--jobs", "2"]
    done = subprocess.run(args, capture_output=True, text=True, env=dict(os.environ), timeout=600)
    assert done.returncode == 0, done.stderr


def _burn() -> subprocess.Popen[bytes]:
    """A process that keeps one core busy until it is killed."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def test_an_evaluation_on_a_busy_machine_gives_the_same_files(tmp_path, data_root, model_dir):
    idle, busy = tmp_path / "idle", tmp_path / "busy"
    _eval(idle, data_root, model_dir)
    burner = _burn()
    try:
        _eval(busy, data_root, model_dir)
    finally:
        burner.kill()
        burner.wait()
    compared = 0
    for path in sorted(idle.rglob("*")):
        if not path.is_file() or path.name.endswith("_time.txt") or path.name == "report.json":
            continue
        twin = busy / path.relative_to(idle)
        assert twin.is_file(), twin
        assert filecmp.cmp(path, twin, shallow=False), f"{path.relative_to(idle)} differs between the runs"
        compared += 1
    # a boxes file, a records file per sequence and a config per tracker
    assert compared == len(TRACKERS) * (2 * 2 + 1)
    # and the speed rule really scheduled: some FD frames where the RD cannot keep up
    records = (idle / "otb" / "hclt_vittrack[f_target=250]" / "book_records.csv").read_text()
    assert ",FD," in records
