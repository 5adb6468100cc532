"""Clocks for live input that do not read the machine's time (:mod:`hclt_cli.io.clock`),
so that a live test gives the same answer on a busy machine as on an idle one and never
sleeps."""

from __future__ import annotations

import threading


class VirtualClock:
    """Modelled time that moves only when something waits: a wait of ``s`` seconds
    returns at once, ``s`` later. A replay stamped by it is stamped exactly at the file's
    rate; a reconnection's delay costs nothing."""

    modelled = True

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._now = 0.0

    def now(self) -> float:
        with self._lock:
            return self._now

    def wait(self, stop: threading.Event, seconds: float) -> bool:
        with self._lock:
            self._now += max(seconds, 0.0)
        return stop.is_set()


class CameraClock(VirtualClock):
    """A camera at ``fps``: every reading of the clock is one frame interval after the
    last, as a live source reads it once per frame it grabs. A stream stamped by it runs
    at exactly ``fps``, however fast its frames really come."""

    def __init__(self, fps: float) -> None:
        super().__init__()
        self.interval = 1.0 / fps

    def now(self) -> float:
        with self._lock:
            now, self._now = self._now, self._now + self.interval
            return now


class RushedClock:
    """The machine's speed without its time: waits return at once but nothing waits for
    a slow reader (not modelled), so a producer runs ahead of its consumer as fast as it
    can and the frames the consumer misses are lost as they would be live."""

    modelled = False

    def __init__(self) -> None:
        self._clock = VirtualClock()

    def now(self) -> float:
        return self._clock.now()

    def wait(self, stop: threading.Event, seconds: float) -> bool:
        return self._clock.wait(stop, seconds)
