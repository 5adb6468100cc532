"""What ``hclt eval --engine ray`` and ``hclt tune`` refuse before Ray starts or anything
is written: Ray not installed, an ``--address`` with no cluster behind it, an ``--out``
that cannot be a folder. Run in this process: none of it gets as far as importing Ray."""

from __future__ import annotations

import contextlib
import io
import sys

import pytest

from hclt_cli.cli import main


def hclt_here(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
            status = 0
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else 1
    return status, out.getvalue(), err.getvalue()


def test_without_ray_an_evaluation_on_ray_writes_nothing(monkeypatch, tmp_path, data_root, model_dir):
    monkeypatch.setitem(sys.modules, "ray", None)  # what an installation without Ray imports
    status, stdout, stderr = hclt_here("eval", "--root", str(data_root), "--sequences", "Crossing", "--trackers",
                                       "kcf", "--results", str(tmp_path / "r"), "--model-dir", str(model_dir),
                                       "--engine", "ray")
    assert status == 2 and stderr.count("\n") == 1 and "pip install 'hclt[ray]'" in stderr, stderr
    assert not (tmp_path / "r").exists() and "0/" not in stdout  # no config.json, no progress bar


@pytest.mark.parametrize("address, status, message", [
    ("127.0.0.1:1", 1, "connection refused"),
    ("nosuch.invalid:6379", 1, "unknown host"),
    ("127.0.0.1:99999", 2, "--address expects HOST:PORT"),
])
def test_a_cluster_that_is_not_there_is_one_line_at_once(address, status, message, tmp_path, data_root, model_dir):
    """Ray itself retried such an address for minutes behind a progress bar, deaf to
    SIGTERM; hclt probes it first and writes nothing."""
    code, stdout, stderr = hclt_here("eval", "--root", str(data_root), "--sequences", "Crossing", "--trackers", "kcf",
                                     "--results", str(tmp_path / "r"), "--model-dir", str(model_dir), "--engine",
                                     "ray", "--address", address)
    assert code == status and stderr.count("\n") == 1 and message in stderr, stderr
    assert not (tmp_path / "r").exists() and "0/" not in stdout


def test_tune_refuses_an_out_that_is_a_file_before_ray_starts(monkeypatch, tmp_path, data_root, model_dir):
    import hclt_cli.tune.search

    def no_ray(*_args: object) -> None:
        raise AssertionError("Ray was started")

    monkeypatch.setattr(hclt_cli.tune.search, "connect", no_ray)
    (tmp_path / "a-file").write_text("")
    status, _, stderr = hclt_here("tune", "--root", str(data_root), "--sequences", "Crossing", "--rd",
                                  "nanotrack-v2", "--grid", "switching.agree_iou=0.7,0.8", "--out",
                                  str(tmp_path / "a-file"), "--model-dir", str(model_dir))
    assert status == 2 and stderr.count("\n") == 1 and "--out" in stderr and "Traceback" not in stderr, stderr


@pytest.mark.parametrize("extra, message", [
    ((), "holds another search's results (trials.csv, best.toml)"),
    (("--weights", "auc=1"), "--weights weighs the mix objective"),
    (("--objective", "mix"), "--objective mix needs --weights"),
])
def test_tune_refuses_what_it_would_replace_or_ignore_before_ray_starts(extra, message, monkeypatch, tmp_path,
                                                                        data_root, model_dir):
    """A folder holding an earlier search's results would have them replaced without a
    word; weights without the mix objective were ignored without one, and the mix
    objective without weights failed only after its first trial."""
    import hclt_cli.tune.search

    def no_ray(*_args: object) -> None:
        raise AssertionError("Ray was started")

    monkeypatch.setattr(hclt_cli.tune.search, "connect", no_ray)
    out = tmp_path / "tune"
    out.mkdir()
    if not extra:
        (out / "trials.csv").write_text("earlier\n")
        (out / "best.toml").write_text("# earlier\n")
    status, _, stderr = hclt_here("tune", "--root", str(data_root), "--sequences", "Crossing", "--rd",
                                  "nanotrack-v2", "--grid", "switching.agree_iou=0.7,0.8", "--out", str(out),
                                  "--model-dir", str(model_dir), *extra)
    assert status == 2 and stderr.count("\n") == 1 and message in stderr and "Traceback" not in stderr, stderr
    if not extra:
        assert (out / "trials.csv").read_text() == "earlier\n"
