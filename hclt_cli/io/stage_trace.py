"""Opt-in accounting of where each pipeline thread's time goes (``HCLT_TRACE=1``).

A run with every output on reaches only part of the FPS its CPU time per frame allows
on the host's cores, and the FPS report cannot say why: it times the loop, not the
threads behind it. With tracing on, each thread of the pipeline (the tracking loop, the
read-ahead decoder, each sink thread) keeps a :class:`StageClock` that splits its wall
time into the states it moves through:

* ``in``: waiting for its input (the loop for a decoded frame, a sink for a queued one);
* ``work``: doing its job (decoding, a tracker step, a sink's write);
* ``out``: handing its result on, which blocks when the next stage's queue is full.

At each change of state the clock also reads what the kernel says of the thread
(``/proc/thread-self/schedstat``: CPU time, and time runnable but waiting for a core), so
each state's wall time splits into CPU, run queue (the cores were busy) and the rest,
time the thread slept: in ``in`` and ``out`` that is the queue wait itself, in ``work``
it is waiting for the GIL, a lock or the disk. :func:`report` adds every other thread of
the process (onnxruntime's, x264's and OpenCV's pools) from the loop's start on, so the
CPU a run spent can be laid against the threads that spent it.

Off (the default), :func:`stage` hands out :data:`OFF`, whose methods do nothing, so a run
pays one no-op call per state change (a few a frame) and reads no clock.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any

ENV = "HCLT_TRACE"
"""The environment variable that turns tracing on (any value but empty or ``0``)."""
STATES = ("in", "work", "out")


def _parse_schedstat(text: bytes) -> tuple[float, float]:
    """``(cpu_s, runqueue_s)`` from a ``schedstat``'s text: nanoseconds on the CPU, then
    runnable but waiting for one."""
    cpu_ns, wait_ns = text.split()[:2]
    return int(cpu_ns) / 1e9, int(wait_ns) / 1e9


def _read_schedstat(fd: int) -> tuple[float, float]:
    """``(cpu_s, runqueue_s)`` from an open ``schedstat``."""
    return _parse_schedstat(os.pread(fd, 64, 0))


def _schedstat(path: str) -> tuple[float, float] | None:
    """``(cpu_s, runqueue_s)`` of a thread from its ``schedstat``; None where there is none."""
    try:
        return _parse_schedstat(Path(path).read_bytes())
    except (OSError, ValueError):
        return None


def _tasks() -> dict[int, tuple[float, float]]:
    """Every live thread of the process: its ``(cpu_s, runqueue_s)`` by native id."""
    tasks = {}
    for task in Path("/proc/self/task").glob("*"):
        sched = _schedstat(str(task / "schedstat")) if task.name.isdigit() else None
        if sched is not None:
            tasks[int(task.name)] = sched
    return tasks


class StageClock:
    """One thread's time by state (see the module docstring). Every method but
    :meth:`add` and :meth:`summary` is called on the thread it accounts for."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.seconds: dict[str, dict[str, float]] = {
            state: {"wall": 0.0, "cpu": 0.0, "runqueue": 0.0} for state in STATES}
        """Each state's wall, CPU and run-queue seconds."""
        self.entries: dict[str, int] = dict.fromkeys(STATES, 0)
        """How often the thread entered each state: countable, unlike the durations."""
        self.caller: dict[str, dict[str, float]] = {}
        """Seconds (and times) other threads spent on this stage's account (:meth:`add`)."""
        self.native_id: int | None = None
        self._state: str | None = None
        self._since = (0.0, 0.0, 0.0)
        self._fd: int | None = None

    def _now(self) -> tuple[float, float, float]:
        wall = time.perf_counter()
        if self._fd is None:
            return wall, 0.0, 0.0
        return (wall, *_read_schedstat(self._fd))

    def enter(self, state: str) -> None:
        """The thread moves to ``state`` now; the time since the last change goes to the old one."""
        if self._state is None:
            self.native_id = threading.get_native_id()
            try:  # opened on this thread: /proc/thread-self resolves to it for good
                self._fd = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
            except OSError:  # no schedstat (not Linux): wall time only
                self._fd = None
        else:
            self._close_state()
        self._state, self._since = state, self._now()
        self.entries[state] += 1

    def _close_state(self) -> None:
        assert self._state is not None
        now, totals = self._now(), self.seconds[self._state]
        for key, begin, end in zip(("wall", "cpu", "runqueue"), self._since, now, strict=True):
            totals[key] += end - begin

    def add(self, key: str, seconds: float) -> None:
        """Time another thread spent on this stage's account, such as the loop blocked
        on this sink's full frame slots."""
        entry = self.caller.setdefault(key, {"seconds": 0.0, "count": 0})
        entry["seconds"] += seconds
        entry["count"] += 1

    def finish(self) -> None:
        """The thread's last state ends now."""
        if self._state is None:
            return
        self._close_state()
        self._state = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def summary(self) -> dict[str, Any]:
        return {"seconds": {state: dict(v) for state, v in self.seconds.items()}, "entries": dict(self.entries),
                **({"caller": {k: dict(v) for k, v in self.caller.items()}} if self.caller else {})}


class _Off(StageClock):
    """The clock handed out while tracing is off: it records nothing."""

    def enter(self, state: str) -> None:
        """Nothing to record."""

    def add(self, key: str, seconds: float) -> None:
        """Nothing to record."""

    def finish(self) -> None:
        """Nothing to record."""


OFF: StageClock = _Off("off")
_clocks: list[StageClock] = []
_baseline: tuple[dict[int, tuple[float, float]], float] = ({}, 0.0)
_lock = threading.Lock()


def enabled() -> bool:
    return os.environ.get(ENV, "") not in ("", "0")


def stage(name: str) -> StageClock:
    """A new clock for the stage ``name`` (:data:`OFF` unless tracing is on); a second
    stage of one name gets a numbered one."""
    if not enabled():
        return OFF
    with _lock:
        taken = {c.name for c in _clocks}
        unique, n = name, 1
        while unique in taken:
            n += 1
            unique = f"{name}#{n}"
        clock = StageClock(unique)
        _clocks.append(clock)
    return clock


def _process_cpu() -> float:
    times = os.times()
    return times.user + times.system


def reset() -> None:
    """Forget every clock: a new run starts (a process may make several)."""
    with _lock:
        _clocks.clear()


def loop_started() -> None:
    """The frame loop starts: the other threads' time counts from here (not their share
    of loading the models)."""
    global _baseline
    if enabled():
        _baseline = (_tasks(), _process_cpu())


def report() -> dict[str, Any] | None:
    """Every stage's summary, the process's CPU since :func:`loop_started` and that of
    its other threads alive now (the CPU of threads that ended untraced is the rest of
    the process's); None when tracing is off."""
    if not enabled():
        return None
    with _lock:
        clocks = list(_clocks)
    traced = {c.native_id for c in clocks}
    before, cpu_before = _baseline
    others = {"threads": 0, "cpu_s": 0.0, "runqueue_s": 0.0}
    for tid, (cpu, runqueue) in _tasks().items():
        if tid in traced:
            continue
        cpu0, runqueue0 = before.get(tid, (0.0, 0.0))
        others["threads"] += 1
        others["cpu_s"] += cpu - cpu0
        others["runqueue_s"] += runqueue - runqueue0
    return {"stages": {c.name: c.summary() for c in clocks}, "other_threads": others,
            "process_cpu_s": _process_cpu() - cpu_before}
