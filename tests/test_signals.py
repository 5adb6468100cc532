"""Ctrl-C at the edges of a run: before the command has loaded, and a second Ctrl-C while
a frame is being written to the outputs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

from hclt_cli import interrupts
from hclt_cli.cli.signals import GracefulStop


def _frame_in(filename: str, function: str, caller: object = None) -> SimpleNamespace:
    return SimpleNamespace(f_code=SimpleNamespace(co_filename=filename, co_name=function), f_back=caller)


def _inside_an_import() -> SimpleNamespace:
    """A frame of an extension's own Python code, run while the extension is imported."""
    statement = _frame_in(__file__, "<module>")
    machinery = _frame_in("<frozen importlib._bootstrap>", "_find_and_load", statement)
    return _frame_in("/site-packages/numpy/core/_internal.py", "<module>", machinery)


def test_a_frame_is_inside_an_import_when_the_import_system_called_it():
    assert interrupts.inside_import(_inside_an_import())  # type: ignore[arg-type]
    assert interrupts.inside_import(_frame_in("<frozen importlib._bootstrap_external>", "exec_module"))  # type: ignore[arg-type]
    assert not interrupts.inside_import(_frame_in(__file__, "run", _frame_in(__file__, "main")))  # type: ignore[arg-type]
    assert not interrupts.inside_import(None)


def test_a_ctrl_c_inside_an_import_is_held_and_handed_back_once_the_import_is_done(monkeypatch):
    """Raised inside an import, KeyboardInterrupt is swallowed by the import system or
    breaks a compiled extension's initialisation; the handler owes it instead, and the
    main thread — here outside any import — receives it from the watcher."""
    monkeypatch.setattr(interrupts, "_owed", False)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupts.install()
    try:
        with pytest.raises(KeyboardInterrupt):
            interrupts._on_interrupt(signal.SIGINT, _inside_an_import())  # type: ignore[arg-type]
            assert interrupts.pending()  # held, not raised
            for _ in range(10_000):  # the watcher hands it back at once; bounded, not timed
                time.sleep(0.01)
        assert not interrupts.pending()
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_anywhere_else_raises_as_pythons_own_handler_does(monkeypatch):
    monkeypatch.setattr(interrupts, "_owed", False)
    with pytest.raises(KeyboardInterrupt):
        interrupts._on_interrupt(signal.SIGINT, _frame_in(__file__, "run"))  # type: ignore[arg-type]
    assert not interrupts.pending()


def test_a_second_ctrl_c_inside_a_frame_write_aborts_after_it():
    written = []
    with GracefulStop() as stopper:
        with pytest.raises(KeyboardInterrupt):
            with stopper.deferred():
                os.kill(os.getpid(), signal.SIGINT)  # first: stop after this frame
                written.append("csv")
                os.kill(os.getpid(), signal.SIGINT)  # second: abort, but not mid-frame
                written.append("video")
                written.append("mcap")
    assert stopper.event.is_set() and stopper.cause == "SIGINT"
    assert written == ["csv", "video", "mcap"]


def test_a_second_ctrl_c_outside_a_frame_write_aborts_at_once():
    with GracefulStop() as stopper:
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the handler runs before this returns
    assert stopper.event.is_set()


def _interruptible() -> None:
    """Give the child a terminal's Ctrl-C: a run from a background job (as CI may be)
    inherits SIGINT ignored, and Python then installs no handler for it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
@pytest.mark.parametrize("delay_s", [0.05, 0.15, 0.3, 0.6])
def test_ctrl_c_while_the_command_loads_gives_one_line(delay_s, sample_dir, tmp_path):
    """Wherever the interrupt lands once hclt's code runs — its imports, model loading,
    the run — the user sees at most one line from hclt and an interrupted exit status.

    Before that, Python itself is still starting (``python -m`` locating the package)
    and answers a Ctrl-C with its own traceback through ``runpy`` alone; on a loaded
    machine the shortest delay can land there, so a traceback is allowed only if none of
    its frames is hclt's."""
    clip = sample_dir / "synthetic"
    proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "track", str(clip / "clip.mp4"),
                             "--init-from", str(clip / "groundtruth_rect.txt"), "--out", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_interruptible)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert "Traceback" not in stderr or "hclt_cli" not in stderr, stderr
    if stderr.startswith("Could not import runpy module"):
        # Python was still importing its own runpy: it exits 1, before hclt exists.
        assert proc.returncode == 1, (proc.returncode, stderr)
        return
    # 130 from hclt's handler; -SIGINT when Python itself re-raises the signal on exit
    # (the shell shows 130 for both).
    assert proc.returncode in (130, -signal.SIGINT), (proc.returncode, stderr)
