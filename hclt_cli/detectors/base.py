"""The detector contract shared by the Reliable Detectors (Siamese, ONNX) and the Fast
Detector (KCF).

A detector is tracking-by-detection reduced to one step: given a frame, a centre and a
target size, find the target in the search region those define. It keeps its template
(set by :meth:`Detector.init`, refreshed by :meth:`Detector.update`) but no motion state of
its own beyond what it needs to post-process, so the closed loop can point it anywhere —
at the observer's prediction, or at a recovery candidate far from the last box.

Registering: a detector module decorates its factory with :func:`register`; the CLI and
``hclt eval`` find it by name, so a new RD is one new file in this package.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from hclt_cli.errors import ConfigError
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig

Frame = np.ndarray
"""A BGR ``uint8`` image of shape ``(H, W, 3)``; grayscale sources are converted on read."""


@dataclass(slots=True)
class Detection:
    """What one detector call found.

    ``score`` is the raw response peak at the chosen location — the Siamese
    classification score for an RD, the correlation peak for the FD — never a score
    already shaped by motion or size penalties (those go to ``penalized_score``).

    ``confidence`` is what that detection is worth on a scale shared by every detector:
    the probability that the box is right, from the detector's own calibrated
    :class:`~hclt_cli.detectors.confidence.ScoreScale`. It is the paper's ``c_det`` in the
    closed loop, so that the loop's thresholds mean the same with any RD.

    ``time_s`` is the whole call. The network RDs also split it in ``extras``:
    ``crop_s``, cutting and preparing the search crop, and ``infer_s``, the networks
    themselves; the rest of ``time_s`` is post-processing. ``hclt profile`` reports the
    three apart, because on an RK3588 only ``infer_s`` moves to the NPU.
    """

    box: Box
    score: float
    confidence: float
    penalized_score: float | None = None
    time_s: float = 0.0
    extras: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Detector(Protocol):
    """Anything that can be pointed at a region and asked where the target is."""

    name: str

    def init(self, frame: Frame, box: Box) -> None:
        """Take the template from ``box`` in ``frame`` (and reset any smoothing state)."""

    def detect(self, frame: Frame, center: tuple[float, float], size: tuple[float, float]) -> Detection:
        """Search around ``center`` for a target of about ``size`` = (w, h).

        The search region is the detector's usual multiple of ``size`` around ``center``.
        """

    def update(self, frame: Frame, box: Box) -> None:
        """Adapt the model to the target at ``box`` (the FD re-trains; Siamese RDs,
        whose template upstream is taken once, do nothing)."""


class ReliableDetector(Detector, Protocol):
    """An RD: a :class:`Detector` whose search region can also be widened, which the
    recovery search uses to re-check a candidate that may have moved a little, and
    sometimes narrowed, for a cheaper check where the loop knows about where to look."""

    narrow_region: float | None
    """The ``search_scale`` below 1 at which this RD searches a narrower region at its
    usual resolution, a smaller network input that costs less than a usual call; None
    where it has none (networks that take one input size, or no graphs made for a
    smaller map yet)."""

    def detect(self, frame: Frame, center: tuple[float, float], size: tuple[float, float], *,
               search_scale: float = 1.0, elapsed: int = 1) -> Detection:
        """As :meth:`Detector.detect`, over a search region ``search_scale`` times wider
        (resized to the network's input, so beyond ~1.5 localisation degrades), or at
        :attr:`narrow_region` the narrower one.

        ``elapsed``: frames since ``size`` was this RD's own estimate (more than 1 when
        another detector tracked in between). An RD that smooths its size from frame to
        frame takes as much of the new size as that many of its own steps would have."""


class FastDetector(Detector, Protocol):
    """An FD: a :class:`Detector` whose model the loop re-trains at a rate it chooses
    (fully on the box of an RD frame, not at all on its own frames)."""

    def update(self, frame: Frame, box: Box, rate: float | None = None) -> None:
        """Re-train on the target at ``box``, blending the new model in at ``rate``
        (``1.0`` replaces the model; ``None`` takes the detector's own rate)."""

    def footprint(self, box: Box) -> Box:
        """The part of a frame that :meth:`update` on ``box`` reads (unclipped): a caller
        that trains later, on a frame it does not own, keeps a copy of just that (of the
        whole frame for an FD without this method)."""


DetectorKind = Literal["rd", "fd"]
ModelFiles = Mapping[str, Path]
"""A model's files by role (the file stem in the manifest: ``backbone``, ``head``...)."""


@dataclass(frozen=True)
class DetectorSpec:
    """A registered detector: its CLI name, the manifest model it needs, and a factory."""

    name: str
    kind: DetectorKind
    model: str | None
    build: Callable[[ModelFiles | None, RuntimeConfig], Detector]
    summary: str = ""


_REGISTRY: dict[str, DetectorSpec] = {}


def register(name: str, *, kind: DetectorKind, model: str | None = None, summary: str = ""):
    """Decorator for a factory ``(files, runtime) -> Detector`` under a CLI name."""

    def wrap(build: Callable[[ModelFiles | None, RuntimeConfig], Detector]):
        if name in _REGISTRY:
            raise RuntimeError(f"detector {name!r} registered twice")
        _REGISTRY[name] = DetectorSpec(name, kind, model, build, summary)
        return build

    return wrap


def _load_all() -> None:
    """Import every module of this package once so that their ``register`` calls run."""
    import hclt_cli.detectors as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name != "base" and not info.name.startswith("_"):
            importlib.import_module(f"{pkg.__name__}.{info.name}")


def detector_specs() -> dict[str, DetectorSpec]:
    _load_all()
    return dict(sorted(_REGISTRY.items()))


def get_spec(name: str) -> DetectorSpec:
    specs = detector_specs()
    if name not in specs:
        raise ConfigError(f"unknown detector {name!r}; known: {', '.join(specs)}")
    return specs[name]
