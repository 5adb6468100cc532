"""Two ``hclt eval`` into one ``--results`` folder at once, with different configurations
of one tracker: every result stored is the one a run made alone with the configuration
stored beside it, and each run reports the scores of its own configuration. And the lock
that makes it so: an evaluation waits for the one writing its folder, writing nothing
meanwhile, and a results folder it cannot write is one line before any work."""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hclt_cli.cli import main
from hclt_cli.eval.folder_lock import folders_locked

pytestmark = pytest.mark.slow

TRACKER = "hclt:nanotrack-v2"
FOLDER = "hclt_nanotrack-v2"
CONFIGS = {"rd-only": ("--param", "switching.mode=rd-only"), "hybrid": ()}
ROUNDS = 2


@pytest.fixture()
def small_root(tmp_path, data_root) -> Path:
    """A real sequence cut to 40 frames (links to the shared frames)."""
    root = tmp_path / "data"
    for name in ("Crossing",):
        src = data_root / "otb" / name
        (root / name / "img").mkdir(parents=True)
        for frame in sorted((src / "img").iterdir())[:40]:
            (root / name / "img" / frame.name).symlink_to(frame.resolve())
        rows = (src / "groundtruth_rect.txt").read_text().splitlines()[:40]
        (root / name / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    return root


def _args(root: Path, results: Path, model_dir: Path, extra: tuple[str, ...]) -> list[str]:
    return ["eval", "--root", str(root), "--trackers", TRACKER, "--results", str(results), "--model-dir",
            str(model_dir), "--no-plots", *extra]


def _stored(results: Path) -> dict[str, bytes]:
    """The tracker's boxes and records (not the measured times, nor the configuration)."""
    folder = results / "otb" / FOLDER
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if p.name.endswith((".txt", "_records.csv")) and not p.name.endswith("_time.txt")}


def _stored_config(results: Path) -> str:
    params = json.loads((results / "otb" / FOLDER / "config.json").read_text())["params"]
    return "rd-only" if params["switching"]["mode"] == "rd-only" else "hybrid"


def _scores(stdout: str) -> tuple[str, ...]:
    """AUC (pooled AUC), precision and normalised precision from the summary table."""
    found = re.search(re.escape(TRACKER) + r"\s*│\s*([\d.]+ \([\d.]+\))\s*│\s*([\d.]+)\s*│\s*([\d.]+)", stdout)
    assert found, stdout
    return found.groups()


def test_two_evaluations_into_one_folder_never_mix_their_results(small_root, tmp_path, model_dir, capsys):
    alone = {}
    for name, extra in CONFIGS.items():
        main(_args(small_root, tmp_path / f"alone-{name}", model_dir, extra))
        alone[name] = (_stored(tmp_path / f"alone-{name}"), _scores(capsys.readouterr().out))
    assert alone["rd-only"][0] != alone["hybrid"][0]  # the two configurations give different results

    for round_ in range(ROUNDS):
        shared = tmp_path / f"shared-{round_}"
        runs = {name: subprocess.Popen([sys.executable, "-m", "hclt_cli", *_args(small_root, shared, model_dir, extra)],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                for name, extra in CONFIGS.items()}
        for name, run in runs.items():
            stdout, stderr = run.communicate(timeout=300)
            assert run.returncode == 0, stderr
            assert _scores(stdout) == alone[name][1], f"round {round_}: {name} reported another run's scores"
        assert _stored(shared) == alone[_stored_config(shared)][0], f"round {round_}: results mixed"
        assert not list(shared.rglob("*.tmp"))


def test_an_evaluation_waits_for_the_one_writing_its_folder(small_root, tmp_path, model_dir):
    results = tmp_path / "results"
    notices: list[str] = []
    with folders_locked([results / "otb" / FOLDER], lambda folder, holder: notices.append(holder)):
        run = subprocess.Popen([sys.executable, "-m", "hclt_cli", *_args(small_root, results, model_dir, ())],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert run.stderr is not None
        line = run.stderr.readline()  # blocks until the other evaluation says it waits
        assert line.startswith("hclt eval: waiting for hclt eval, pid ") and FOLDER in line, line
        assert not _stored(results)  # nothing written while it waits
    stdout, stderr = run.communicate(timeout=300)
    assert run.returncode == 0, stderr
    assert set(_stored(results)) == {"Crossing.txt", "Crossing_records.csv"}
    assert notices == []  # the test's own lock was free


@pytest.mark.parametrize("case", ["under a file", "read-only"])
def test_a_results_folder_that_cannot_be_written_is_one_line_before_any_work(case, small_root, tmp_path,
                                                                            model_dir, monkeypatch):
    """A read-only mount is stood in for by ``EROFS`` from every ``os.open`` that would
    write below the results (the tests run as root, whom permissions do not bind, and
    cannot mount); the results are all cached, so only writing could fail."""
    if case == "under a file":
        (tmp_path / "a-file").write_text("")
        results = tmp_path / "a-file" / "results"
    else:
        results = tmp_path / "ro"
        main(_args(small_root, results, model_dir, ()))
        real_open = os.open

        def read_only(path, flags, *args, **kwargs):
            if str(path).startswith(str(results)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
                raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
            return real_open(path, flags, *args, **kwargs)

        monkeypatch.setattr(os, "open", read_only)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit_:
        main(_args(small_root, results, model_dir, ()))
    assert exit_.value.code == 2 and err.getvalue().count("\n") == 1, err.getvalue()
    assert "cannot write results in" in err.getvalue()
