"""A Ctrl-C during an import, held until the import is done.

Python's own Ctrl-C handler raises ``KeyboardInterrupt`` wherever the main thread is.
Inside an import that is harmful in two ways. In the import system's clean-up of a
module lock the exception is printed as "ignored" with a traceback and the program goes
on as if no key had been pressed. In a compiled extension's initialisation (numpy,
OpenCV, onnxruntime import Python code while they set themselves up) the extension sees
an error it does not expect: onnxruntime then fails with "initialization failed", and
some extensions crash the process outright.

The handler installed here therefore never raises inside an import. It owes the
interrupt instead, and a watcher thread hands it back to the main thread the moment no
import is on the main thread's stack any more, as if the key had been pressed then: to
this handler, which raises, or to whatever handler the program has installed in the
meantime (:class:`~hclt_cli.cli.signals.GracefulStop`, which stops the run). Everywhere
else the handler raises as Python's would.
"""

from __future__ import annotations

import _thread
import signal
import sys
import threading
import time
from types import FrameType

_owed = False
_wake = threading.Event()
"""Set by the handler when it owes a Ctrl-C, for the watcher."""
_watching = False

_IMPORT_MACHINERY = "<frozen importlib._bootstrap"
"""Prefix of the file names of the import system's own frames (``_bootstrap`` and
``_bootstrap_external``), present on the stack for as long as any import runs."""

_POLL_S = 0.01
"""How often the watcher looks whether the main thread's imports are done."""


def install() -> None:
    """Take over SIGINT, unless the process was started with it ignored (a background job),
    and start the watcher that hands an owed Ctrl-C back (started here, once, so that the
    handler itself starts no thread)."""
    global _watching
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return
    signal.signal(signal.SIGINT, _on_interrupt)
    if not _watching:
        _watching = True
        threading.Thread(target=_hand_back_after_imports, name="hclt-owed-interrupt", daemon=True).start()


def pending() -> bool:
    """Whether a Ctrl-C arrived during an import and has not been handed back yet."""
    return _owed


def inside_import(frame: FrameType | None) -> bool:
    """Whether ``frame`` or any frame that called it belongs to the import system."""
    while frame is not None:
        if frame.f_code.co_filename.startswith(_IMPORT_MACHINERY):
            return True
        frame = frame.f_back
    return False


def _on_interrupt(signum: int, frame: FrameType | None) -> None:
    global _owed
    if inside_import(frame):
        if not _owed:  # a second Ctrl-C before the hand-back is the same request
            _owed = True
            _wake.set()
        return
    _owed = False
    raise KeyboardInterrupt


def _hand_back_after_imports() -> None:
    global _owed
    main = threading.main_thread().ident
    while True:
        _wake.wait()
        _wake.clear()
        while main is not None and inside_import(sys._current_frames().get(main)):
            time.sleep(_POLL_S)
        # Cleared before the hand-back, so that a handler receiving it inside a new
        # import owes it afresh; a no-op once the program ignores SIGINT (it is exiting).
        _owed = False
        _thread.interrupt_main(signal.SIGINT)
