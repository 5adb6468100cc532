"""The scheduling clock: what the switch is told a loop step cost.

The speed-aware rule (:mod:`hclt_cli.loop.switching`) turns step times into a schedule.
Read from the wall clock, the schedule — and with it every box — depends on what else
the machine is doing: a busy core makes the RD look slow, the switch runs the FD more,
and the same evaluation gives other results than on an idle machine. That is right for a
live camera, where the tracker must keep up with the frames it really gets, and wrong
for a benchmark or a recorded file, which must give the same boxes every time.

So the loop reads one of two clocks:

- :class:`MeasuredClock` passes the measured step time through (live input);
- :class:`ModelledClock` charges each step a fixed cost per detector call plus a fixed
  cost for the loop's own work, from a cost table (a device profile's ``[costs]``, a
  board's calibration file, or a measurement at start-up that is then frozen). The
  schedule is then a function of the frames alone, and with the costs of another device
  the host schedules exactly as that device would.

Plain arithmetic, no knowledge of files or devices: the wiring decides which clock a run
gets and where its costs come from.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from hclt_cli.loop.switching import Choice
from hclt_cli.params import NARROW_SUFFIX


class Clock(Protocol):
    """Turns one loop step into the time the switch accounts for it."""

    modelled: bool
    """True when the time does not depend on the machine's load."""

    def step_seconds(self, rd_calls: int, fd_calls: int, measured_s: float, narrow_calls: int = 0) -> float:
        """The time to account for a step that made ``rd_calls`` RD calls (every cause:
        the schedule's, a replaced FD detection's, the recovery's...), ``narrow_calls``
        of them over the RD's narrower region, and ``fd_calls`` FD calls, and took
        ``measured_s``."""
        ...

    def seed(self, choice: Choice, measured_s: float) -> None:
        """A timed detector call at start-up (:meth:`HCLTracker.init`)."""
        ...

    def describe(self) -> dict[str, Any]:
        """What the reports record about this clock."""
        ...


class MeasuredClock:
    """The wall clock: every step is charged what it took."""

    modelled = False

    def step_seconds(self, rd_calls: int, fd_calls: int, measured_s: float, narrow_calls: int = 0) -> float:
        return measured_s

    def seed(self, choice: Choice, measured_s: float) -> None:
        """Nothing to keep: the first measured steps inform the schedule."""

    def describe(self) -> dict[str, Any]:
        return {"kind": "measured"}


@dataclass
class ModelledClock:
    """Fixed costs in milliseconds: ``rd_ms`` per RD call, ``fd_ms`` per FD call and
    ``loop_ms`` per step for everything else; ``narrow_ms`` per RD call over the RD's
    narrower region (None: what a usual call costs, the conservative guess for an RD
    whose narrow calls were never timed). A cost given as None is measured at start-up —
    the median of the seed calls — and frozen from the first step on; ``sources`` says
    where each cost came from, for the reports."""

    rd_ms: float | None
    fd_ms: float | None
    loop_ms: float
    sources: dict[str, str] = field(default_factory=dict)
    narrow_ms: float | None = None
    modelled = True
    _seeds: dict[Choice, list[float]] = field(default_factory=dict, repr=False)

    def step_seconds(self, rd_calls: int, fd_calls: int, measured_s: float, narrow_calls: int = 0) -> float:
        total = self.loop_ms
        for choice, count in ((Choice.RD, rd_calls), (Choice.FD, fd_calls)):
            if count:
                cost = self._frozen(choice)
                if cost is None:  # no cost and no seed: nothing to model yet
                    return measured_s
                total += count * cost
        if narrow_calls and self.narrow_ms is not None:
            rd = self._frozen(Choice.RD)
            assert rd is not None  # the RD calls above were charged
            total += narrow_calls * (self.narrow_ms - rd)
        return total / 1000.0

    def seed(self, choice: Choice, measured_s: float) -> None:
        if self._given(choice) is None:
            self._seeds.setdefault(choice, []).append(measured_s * 1000.0)

    def describe(self) -> dict[str, Any]:
        return {"kind": "modelled", "rd_ms": self._given(Choice.RD), "fd_ms": self._given(Choice.FD),
                "loop_ms": self.loop_ms, "narrow_ms": self.narrow_ms, "sources": dict(self.sources)}

    def _given(self, choice: Choice) -> float | None:
        return self.rd_ms if choice is Choice.RD else self.fd_ms

    def _frozen(self, choice: Choice) -> float | None:
        """The cost of ``choice``, freezing the seeds' median the first time it is asked."""
        given = self._given(choice)
        seeds = sorted(self._seeds.pop(choice, []))
        if given is not None or not seeds:
            return given
        frozen = seeds[len(seeds) // 2]
        if choice is Choice.RD:
            self.rd_ms = frozen
        else:
            self.fd_ms = frozen
        self.sources[choice.value.lower()] = "measured at start-up"
        return frozen


def modelled_clock(tables: Sequence[tuple[str, Mapping[str, float]]], rd: str, fd: str) -> ModelledClock:
    """A modelled clock for the detectors named ``rd`` and ``fd`` from cost tables
    (``(source, {detector name → ms per call, "<rd>-narrow" → ms per narrow RD call,
    "loop" → ms per step})``, later tables overriding earlier ones); a detector no table
    has is measured at start-up, a loop cost no table has is 0, a narrow call no table
    has costs a usual one — and so does a narrow call priced by an earlier table than the
    RD's usual call (a board's calibration that timed the RD but not its narrow calls)."""
    costs: dict[str, float] = {}
    sources: dict[str, str] = {}
    for source, table in tables:
        if rd in table:
            costs.pop("narrow", None)
            sources.pop("narrow", None)
        for role, name in (("rd", rd), ("fd", fd), ("loop", "loop"), ("narrow", rd + NARROW_SUFFIX)):
            if name in table:
                costs[role], sources[role] = float(table[name]), source
    return ModelledClock(costs.get("rd"), costs.get("fd"), costs.get("loop", 0.0), sources, costs.get("narrow"))
