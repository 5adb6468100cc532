"""The runtime a tracker actually gets from a profile on this machine.

A profile states what its device should use (``rk3588`` says RKNN on the NPU). On any
other machine there is no NPU, so ``track``, ``eval`` and the library run the same profile — its
parameters, thread budget and detectors — with the RD on onnxruntime, and say so, rather
than refusing. ``hclt profile`` makes the same decision explicit with ``--mode``.
"""

from __future__ import annotations

from hclt_cli.device.mode import runtime_for_mode
from hclt_cli.device.probe import probe_device
from hclt_cli.params import HCLTParams
from hclt_cli.runtime.config import RuntimeConfig


def runtime_for_here(params: HCLTParams) -> tuple[RuntimeConfig, str | None]:
    """(runtime, note): the profile's runtime, with ``rknn`` replaced by onnxruntime off an
    RK3588; ``note`` says when that happened."""
    runtime = params.runtime.config()
    if runtime.backend != "rknn":
        return runtime, None
    device = probe_device()
    soc = device.soc or ""
    if device.machine == "aarch64" and soc.startswith("rk3588"):
        return runtime, None
    note = (f"profile asks for the RKNN NPU backend, but this is {device.machine} "
            f"({soc or 'no RK3588'}): the RD runs on onnxruntime here")
    return runtime_for_mode(runtime, "host"), note
