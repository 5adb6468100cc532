"""A Ctrl-C that Python would swallow, remembered.

Python's own Ctrl-C handler raises ``KeyboardInterrupt`` wherever the main thread is.
When that is a callback the interpreter runs for itself — the import system's clean-up
of a module lock, which runs while hclt's modules load — the exception is printed as
"ignored" with a traceback and the program goes on as if no key had been pressed. The
handler installed here does not raise there: it only remembers the interrupt, and
:class:`~hclt_cli.cli.signals.GracefulStop` and the entry point act on it as soon as they
can. Everywhere else it raises as Python's would.
"""

from __future__ import annotations

import signal
from types import FrameType

_pending = False

_SWALLOWING_CALLBACKS = {("<frozen importlib._bootstrap>", "cb")}
"""(file, function) of callbacks whose exceptions the interpreter prints and ignores."""


def install() -> None:
    """Take over SIGINT, unless the process was started with it ignored (a background job)."""
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_interrupt)


def pending() -> bool:
    """Whether a Ctrl-C arrived where it could not be raised."""
    return _pending


def _on_interrupt(signum: int, frame: FrameType | None) -> None:
    global _pending
    if frame is not None and (frame.f_code.co_filename, frame.f_code.co_name) in _SWALLOWING_CALLBACKS:
        _pending = True
        return
    raise KeyboardInterrupt
