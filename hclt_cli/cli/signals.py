"""Ending a run cleanly on Ctrl-C or SIGTERM.

The first signal only asks the run to stop after the current frame, so that the video,
CSV and MCAP files are closed properly and the report is written. A second Ctrl-C is
the user insisting: it raises KeyboardInterrupt (the outputs are still closed by the
caller's ``finally``). It is held back while a frame is being written to the outputs
(:meth:`GracefulStop.deferred`), so every output ends on the same frame, and ignored
once the run is over and its outputs are being completed (:meth:`GracefulStop.hold`).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

from hclt_cli.errors import Interrupted, Terminated

SIGNAL_EXIT = {"SIGINT": 130, "SIGTERM": 143}
"""Exit status after a run that a signal ended cleanly (the shell's 128 + signal), so
scripts can tell an interrupted run from a finished one."""


class GracefulStop:
    """Context manager that turns SIGINT/SIGTERM into ``event`` (and ``on_stop()``)."""

    def __init__(self, on_stop: Callable[[], None] = lambda: None) -> None:
        self.event = threading.Event()
        self.cause: str | None = None
        self._on_stop = on_stop
        self._previous: dict[int, object] = {}
        self._deferring = False
        self._abort_pending = False
        self._holding = False

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.event.is_set() and signum == signal.SIGINT:
            if self._holding:
                return
            if self._deferring:
                self._abort_pending = True
                return
            raise KeyboardInterrupt
        self.cause = signal.Signals(signum).name
        self.event.set()
        self._on_stop()

    def __enter__(self) -> GracefulStop:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Run the block whole: a second Ctrl-C arriving inside it aborts at its end.

        Python runs signal handlers in the main thread between bytecodes, so without this
        the abort could land between two outputs' writes of one frame."""
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False
            if self._abort_pending:
                self._abort_pending = False
                raise KeyboardInterrupt

    def hold(self) -> None:
        """From now on no signal aborts: the run is over and its outputs are being
        completed, which is what an abort would cut short."""
        self._holding = True

    def __exit__(self, *exc: object) -> None:
        if self._holding and self.event.is_set():
            return  # still ignoring: what remains is closing down after a requested stop
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]


@contextmanager
def stopped_by_signals(kept: str) -> Iterator[None]:
    """For a command that keeps its finished work rather than a run's outputs: Ctrl-C and
    SIGTERM (a service manager, ``kill``, a cluster's pre-emption) end it at once, as
    :class:`~hclt_cli.errors.Interrupted` and :class:`~hclt_cli.errors.Terminated`, whose
    one line says what is ``kept``. Without this, SIGTERM's default action ends the
    process before any ``finally`` has run, so whatever a command was making part-way
    stays where it was, and Ctrl-C says only "Aborted!"."""

    def terminate(_signum: int, _frame: FrameType | None) -> None:
        raise Terminated(f"terminated by SIGTERM; {kept}")

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    except KeyboardInterrupt:
        raise Interrupted(f"interrupted by Ctrl-C; {kept}") from None
    finally:
        signal.signal(signal.SIGTERM, previous)
