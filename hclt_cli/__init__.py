"""hclt: the Hybrid Closed-Loop Tracker (Wei, Li, Lu, Electronics 2026, 15, 2276) as a
command line and a Python library (:mod:`hclt_cli.api`).

Data flows one way: source -> sampler -> closed loop -> sinks. Detectors know nothing of
the loop, the loop knows nothing of files or terminals, :mod:`hclt_cli.runner` wires one
run of them, and :mod:`hclt_cli.cli` and :mod:`hclt_cli.api` parse what they are asked
and present what it gives. The layers are stated in ``pyproject.toml``
(``[tool.importlinter]``) and CI refuses an import that goes up them.
"""

import os

from hclt_cli.version import __version__

TYPE_CHECKING = False
"""``typing.TYPE_CHECKING`` without importing ``typing``: ``python -m hclt_cli`` runs this
file before hclt's Ctrl-C handling is in place, so it must take no time worth landing in."""

# onnxruntime writes a device id and a telemetry database under ~/.cache/Microsoft when
# it is imported, unless told not to; hclt sends nothing anywhere and writes only what
# the user asked for. A user who wants the telemetry sets ORT_DISABLE_TELEMETRY=0.
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")

if TYPE_CHECKING:  # what a type checker sees; at run time the names load on first use
    from hclt_cli.api import (
        Box,
        BoxLike,
        HybridTracker,
        MultiTracker,
        TrackerHandle,
        TrackResult,
        as_box,
        create_tracker,
        track,
        track_targets,
    )

_API = ("Box", "BoxLike", "HybridTracker", "MultiTracker", "TrackResult", "TrackerHandle", "as_box", "create_tracker",
        "track", "track_targets")
"""The library API (:mod:`hclt_cli.api`), loaded on first use: ``import hclt_cli`` (and
so the ``hclt`` command's start-up) must not pull in OpenCV and onnxruntime."""


def __getattr__(name: str) -> object:
    if name in _API:
        from hclt_cli import api

        return getattr(api, name)
    raise AttributeError(f"module 'hclt_cli' has no attribute {name!r}")


__all__ = ["Box", "BoxLike", "HybridTracker", "MultiTracker", "TrackResult", "TrackerHandle", "__version__", "as_box",
           "create_tracker", "track", "track_targets"]
