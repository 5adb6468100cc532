"""Estimates of RK3588 stage times from host measurements, each saying where it comes from.

A host cannot measure an RK3588 (``docs/rk3588.md``, What a host can say about the
board). What it can do honestly:

* **CPU stages**: multiply the host time by a host→board slowdown. Without a calibration
  that factor is a band from a public benchmark (:data:`NCNN_BAND`). With a board's
  calibration file it is the measured ratio of the reference kernel that stands for the
  stage.
* **NPU stages**: never derived from a host time — onnxruntime on a Xeon says nothing
  about an NPU. They are ``unavailable off-board`` unless the calibration carries the
  board's own measured latency for that stage.

Every :class:`Estimate` carries its provenance string, which the report prints next to
the number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hclt_cli.device.calibration import Calibration
from hclt_cli.errors import InputError

Cluster = Literal["A76", "A55"]
Where = Literal["cpu", "npu"]

UNAVAILABLE = "unavailable off-board"


@dataclass(frozen=True)
class Factor:
    """A host→board slowdown band (``low == high`` for a measured ratio)."""

    low: float
    high: float
    provenance: str


NCNN_BAND: dict[Cluster, Factor] = {
    "A76": Factor(3.3, 3.8, "estimated(factor 3.3–3.8×, ncnn RK3588 benchmark)"),
    "A55": Factor(11.0, 13.0, "estimated(factor 11–13×, ncnn RK3588 benchmark)"),
}
"""Per-core slowdown of an RK3588 core against the development host: ncnn's published
RK3588 timings of its benchmark graphs over the same graphs run on that host
single-threaded (``docs/rk3588.md`` has the timings). Only as good as the transfer from
ncnn kernels to OpenCV and onnxruntime ones, and only for a host like that one."""


@dataclass(frozen=True)
class Estimate:
    """A board time range in ms, or no number (``low_ms is None``) with the reason."""

    low_ms: float | None
    high_ms: float | None
    provenance: str

    @property
    def available(self) -> bool:
        return self.low_ms is not None


class Estimator:
    """Turns a stage's host median into a board estimate.

    ``cpu``: factor per reference kernel; ``fallback``: the factor of a CPU stage whose
    kernel is unnamed or not calibrated; ``npu_ms``: board-measured NPU stage latencies
    with their provenance, keyed by stage name.
    """

    def __init__(
        self,
        cpu: Mapping[str, Factor],
        fallback: Factor,
        npu_ms: Mapping[str, float] | None = None,
        npu_provenance: str = UNAVAILABLE,
    ) -> None:
        self.cpu = dict(cpu)
        self.fallback = fallback
        self.npu_ms = dict(npu_ms or {})
        self.npu_provenance = npu_provenance

    def estimate(self, stage: str, where: Where, kernel: str | None, host_ms: float) -> Estimate:
        """The estimate for ``stage`` (run on ``where``, its work like ``kernel``) whose
        host median is ``host_ms``."""
        if where == "npu":
            measured = self.npu_ms.get(stage)
            if measured is None:
                return Estimate(None, None, UNAVAILABLE)
            return Estimate(measured, measured, self.npu_provenance)
        factor = self.cpu.get(kernel, self.fallback) if kernel else self.fallback
        return Estimate(host_ms * factor.low, host_ms * factor.high, factor.provenance)


def default_estimator(cluster: Cluster = "A76") -> Estimator:
    """The ncnn band for CPU stages on ``cluster``; NPU stages unavailable."""
    band = NCNN_BAND[cluster]
    return Estimator({}, band)


def calibrated_estimator(
    board: Calibration, host_kernels_ms: Mapping[str, float], source: Path
) -> Estimator:
    """Ratios board/host per reference kernel both machines timed, and the board's NPU
    latencies, all cited as ``estimated(calibration <source>, <date>)``.

    A CPU stage whose kernel only one side timed takes the geometric mean of the common
    ratios (the kernels disagree by a few tens of percent, far less than they agree).
    """
    provenance = f"estimated(calibration {source}, {board.date})"
    ratios = {
        name: board.kernels_ms[name] / host_ms
        for name, host_ms in host_kernels_ms.items()
        if name in board.kernels_ms and host_ms > 0
    }
    if not ratios:
        raise InputError(f"calibration {source} shares no reference kernel with this host's run")
    mean = math.exp(sum(math.log(r) for r in ratios.values()) / len(ratios))
    return Estimator(
        {name: Factor(r, r, provenance) for name, r in ratios.items()},
        Factor(mean, mean, provenance),
        board.npu_ms,
        f"board-measured(calibration {source}, {board.date})",
    )
