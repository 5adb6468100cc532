"""What one step of a tracker costs on a device, modelled: the clock ``hclt eval
--realtime`` schedules the frames' arrivals against (:mod:`hclt_cli.eval.realtime`).

The costs are those of the modelled scheduling clock (:mod:`hclt_cli.loop.clock`): a
fixed time per detector call and per loop step from the device profile's ``[costs]``
table, with a board's calibration file over it. A step is charged

* decoding its frame: ``decode_per_megapixel`` (ms per megapixel of the input) from
  the same tables, so a 720p frame costs more than a 320×240 one;
* for a detector on its own (``lightfc``, ``kcf``...), its cost per call, one call a frame;
* for the hybrid ``hclt:<rd>``, what its clock charges for the calls the step made
  (every RD call by any cause, every FD call) plus the loop's own work;
* for ``skip:<rd>`` the RD on its frames and nothing between, for ``interleave:<rd>``
  the RD on its frames and the FD between.

The init frame is charged as one step that calls each of the tracker's detectors once.
A tracker none of whose work has a modelled cost (OpenCV's ``cv2-*`` trackers, or a
detector the tables lack) cannot be scored this way: measuring its wall clock instead
would make the result depend on the machine's load, so it is refused by name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from hclt_cli.detectors.base import detector_specs
from hclt_cli.errors import ConfigError
from hclt_cli.loop.clock import ModelledClock
from hclt_cli.params import DECODE_COST
from hclt_cli.sparse import INTERLEAVE_PREFIX, is_sparse, parse_sparse_name
from hclt_cli.trackers import HYBRID_PREFIX, TrackerBuilder
from hclt_cli.tracking import TrackResult

CostTables = Sequence[tuple[str, dict[str, float]]]


@dataclass(frozen=True)
class StepCosts:
    """The modelled cost of each step of one tracker. ``kind`` is how its calls are
    counted: ``rd`` or ``fd`` (a detector alone), ``hybrid``, ``skip``, ``interleave``."""

    tracker: str
    kind: str
    clock: ModelledClock
    decode_ms_per_mp: float
    sources: dict[str, str] = field(default_factory=dict)

    def init_seconds(self, shape: tuple[int, ...]) -> float:
        """The init frame: decoded, and each detector called once."""
        rd, fd = {"rd": (1, 0), "fd": (0, 1), "skip": (1, 0)}.get(self.kind, (1, 1))
        return self._decode_s(shape) + self.clock.step_seconds(rd, fd, math.nan)

    def step_seconds(self, result: TrackResult, shape: tuple[int, ...]) -> float:
        """A tracked frame of ``shape`` whose answer was ``result``."""
        rd, fd = self._calls(result)
        narrow = result.record.rd_narrow if self.kind == "hybrid" and result.record is not None else 0
        return self._decode_s(shape) + self.clock.step_seconds(rd, fd, math.nan, narrow)

    def describe(self) -> dict[str, Any]:
        """What the config and the report record: every cost charged and its source."""
        clock = self.clock.describe()
        return {"kind": self.kind, "rd_ms": clock["rd_ms"], "fd_ms": clock["fd_ms"], "loop_ms": clock["loop_ms"],
                "decode_ms_per_megapixel": self.decode_ms_per_mp, "sources": dict(sorted(self.sources.items()))}

    def _calls(self, result: TrackResult) -> tuple[int, int]:
        if self.kind == "hybrid":
            assert result.record is not None, "a hybrid answers with its record"
            return result.record.rd_calls, result.record.fd_calls
        if self.kind in ("skip", "interleave"):
            if result.info["rd_frame"]:
                return 1, 0
            return (0, 1) if self.kind == "interleave" else (0, 0)
        return (1, 0) if self.kind == "rd" else (0, 1)

    def _decode_s(self, shape: tuple[int, ...]) -> float:
        return self.decode_ms_per_mp * shape[0] * shape[1] / 1e6 / 1000.0


def step_costs(name: str, builder: TrackerBuilder) -> StepCosts:
    """The modelled step costs of the tracker ``name`` with ``builder``'s device profile
    and calibration; a :class:`ConfigError` naming what is missing when a cost is."""
    tables = builder.cost_tables()
    where = " or ".join(source for source, _ in tables)
    decode = _lookup(tables, DECODE_COST)
    if decode is None:
        raise ConfigError(f"--realtime: no {DECODE_COST} in the [costs] of {where}: the cost of decoding a frame "
                          "must be modelled too")
    sources = {"decode": decode[1]}
    if name.startswith(HYBRID_PREFIX):
        params = builder.hybrid_params(name)
        if params.switching.clock == "measured":
            raise ConfigError(f"--realtime: {name} schedules on the wall clock (clock=measured), so its boxes "
                              "would depend on the machine's load; use the modelled clock")
        clock = builder.clock(params)
        for role, detector in (("rd", params.runtime.rd), ("fd", params.runtime.fd)):
            if clock.describe()[f"{role}_ms"] is None:
                raise _no_cost(name, detector, where)
        return StepCosts(name, "hybrid", clock, decode[0], {**sources, **clock.sources})
    if is_sparse(name):
        parsed = parse_sparse_name(name)
        rd = _cost(name, parsed.rd, tables, where)
        fd = None
        if name.startswith(INTERLEAVE_PREFIX):
            fd = _cost(name, builder.detectors_of(name)[1], tables, where)
        clock = ModelledClock(rd[0], None if fd is None else fd[0], 0.0)
        sources.update(rd=rd[1], **({} if fd is None else {"fd": fd[1]}))
        return StepCosts(name, parsed.kind, clock, decode[0], sources)
    spec = detector_specs().get(name)
    if spec is None:
        raise ConfigError(f"--realtime: {name} has no modelled cost (it is not one of hclt's detectors), and "
                          "timing it on the wall clock would make the score depend on the machine's load")
    cost = _cost(name, name, tables, where)
    if spec.kind == "rd":
        return StepCosts(name, "rd", ModelledClock(cost[0], None, 0.0), decode[0], {**sources, "rd": cost[1]})
    return StepCosts(name, "fd", ModelledClock(None, cost[0], 0.0), decode[0], {**sources, "fd": cost[1]})


def _cost(tracker: str, detector: str, tables: CostTables, where: str) -> tuple[float, str]:
    found = _lookup(tables, detector)
    if found is None:
        raise _no_cost(tracker, detector, where)
    return found


def _no_cost(tracker: str, detector: str, where: str) -> ConfigError:
    return ConfigError(f"--realtime: no cost for {detector} (run by {tracker}) in the [costs] of {where}; "
                       "--realtime scores trackers from modelled costs only")


def _lookup(tables: CostTables, key: str) -> tuple[float, str] | None:
    """``key``'s cost in the last table that has it, with that table's source."""
    found = None
    for source, table in tables:
        if key in table:
            found = (float(table[key]), source)
    return found
