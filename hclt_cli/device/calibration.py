"""The calibration file: what a board run measured, saved so a host can estimate from it.

A board-mode profile run saves the reference kernels' times on that board
(:mod:`~hclt_cli.device.kernels`), the NPU stages' median latencies it measured, and the
board's state (:class:`~hclt_cli.device.probe.DeviceInfo`). On a host, that file turns
estimates from a borrowed benchmark into ones based on the user's own board
(:func:`~hclt_cli.device.estimate.calibrated_estimator`). Only board runs write one: a
"calibration" measured on a host would be a host number passed off as a board's.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from hclt_cli.errors import InputError
from hclt_cli.io.json_out import write_json
from hclt_cli.version import __version__

FORMAT = "hclt-calibration"
VERSION = 2
READABLE = (1, 2)
"""Versions this hclt reads: 1 had no ``detector_ms``."""


@dataclass(frozen=True)
class Calibration:
    """One board's reference timings.

    ``kernels_ms``: median ms per reference kernel. ``npu_ms``: median ms per NPU stage
    of the profile run, keyed by the report's stage names. ``device``: the probe's facts
    (:meth:`DeviceInfo.as_dict`) at the time. ``detector_ms``: median ms per call of each
    detector the run used and of the loop's own work per step (``loop``), which the
    modelled scheduling clock charges, so that a host schedules as this board did.
    ``created``: ISO-8601 UTC timestamp.
    """

    kernels_ms: dict[str, float]
    npu_ms: dict[str, float]
    device: dict[str, Any]
    profile: str
    created: str = field(default_factory=lambda: datetime.now(UTC).isoformat(timespec="seconds"))
    hclt_version: str = __version__
    detector_ms: dict[str, float] = field(default_factory=dict)

    @property
    def date(self) -> str:
        """The day it was measured (``2026-12-13``), as estimates cite it."""
        return self.created[:10]


def save_calibration(calibration: Calibration, path: Path) -> None:
    """Write ``calibration`` as JSON at ``path`` (parents created)."""
    write_json(path, {"format": FORMAT, "version": VERSION, **asdict(calibration)}, sort_keys=True)


def load_calibration(path: Path) -> Calibration:
    """Read a file written by :func:`save_calibration`; anything else is one
    :class:`InputError` line saying what is wrong with it."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_no_constant)
    except OSError as err:
        raise InputError(f"cannot read calibration {path}: {err.strerror or err}") from None
    except UnicodeDecodeError:
        raise InputError(f"calibration {path} is not JSON (not UTF-8 text)") from None
    except json.JSONDecodeError as err:
        raise InputError(f"calibration {path} is not JSON ({err.msg}, line {err.lineno})") from None
    except RecursionError:
        raise InputError(f"calibration {path} is not a calibration (nested too deeply)") from None
    except ValueError as err:  # from _no_constant
        raise InputError(f"calibration {path}: {err}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f'{path} is not an hclt calibration file (no "format": "{FORMAT}")')
    if data.get("version") not in READABLE:
        raise InputError(
            f"calibration {path} has version {data.get('version')!r}; this hclt reads "
            f"{', '.join(map(str, READABLE))}"
        )
    try:
        return Calibration(
            kernels_ms=_times(data["kernels_ms"]),
            npu_ms=_times(data["npu_ms"]),
            device=dict(data["device"]),
            profile=str(data["profile"]),
            detector_ms=_times(data.get("detector_ms", {})),
            created=str(data["created"]),
            hclt_version=str(data["hclt_version"]),
        )
    except KeyError as err:
        raise InputError(f"calibration {path} lacks {err.args[0]!r}") from None
    except (TypeError, ValueError) as err:
        raise InputError(f"calibration {path}: {err}") from None


def _no_constant(name: str) -> Any:
    """``NaN`` and ``Infinity`` are not JSON: Python's reader takes them, hclt does not."""
    raise ValueError(f"{name} is not a time (strict JSON has no {name})")


def _times(raw: Any) -> dict[str, float]:
    """Milliseconds by name: finite and positive (an infinite cost would stall the
    modelled clock)."""
    times = {str(name): float(ms) for name, ms in dict(raw).items()}
    bad = [name for name, ms in times.items() if not 0 < ms < math.inf]
    if bad:
        raise ValueError(f"non-positive or infinite times for {', '.join(bad)}")
    return times
