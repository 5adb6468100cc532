"""The one factory that turns a detector's networks into sessions on the chosen backend.

A detector describes its networks once, as :class:`ModelPart` values — which role each
plays, which ONNX file it comes from, and which input carries pixels at what size — and
asks :func:`open_sessions` for them. ``RuntimeConfig.backend`` (from the device profile)
decides what that means:

* ``onnxruntime``: every part is its ONNX file; parts of one file share one session,
  with the image input made dynamic, so NanoTrack's single upstream backbone embeds both
  the 127 template and the 255 search crop, as upstream does;
* ``rknn``: every part is its own fixed-size ``.rknn`` (:func:`rknn_path`), pinned to
  the NPU core the profile gives its role. Names and shapes still come from the ONNX,
  which the store has already verified, so the detector sees the same tensors;
* ``rknn-sim``: the same ``.rknn`` builds, through the same session, in the toolkit's
  PC simulator (:mod:`~hclt_cli.runtime.simulator`), so the board's models can be
  scored without a board.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hclt_cli.errors import ConfigError, ModelMissingError
from hclt_cli.runtime.config import BACKENDS, Role, RuntimeConfig
from hclt_cli.runtime.onnx import (
    OnnxSession,
    graph_tensors,
    load_model,
    load_with_dynamic_input,
    load_with_fixed_input,
    make_session,
)
from hclt_cli.runtime.rknn import RknnSession, core_mask, rknn_file, rknnlite_class
from hclt_cli.runtime.session import Session


@dataclass(frozen=True)
class ImageInput:
    """The input of a part that takes a square crop of pixels, and the crop's side."""

    name: str
    side: int


@dataclass(frozen=True)
class ModelPart:
    """One network of a detector, described so that either backend can load it.

    ``rknn_stem`` names its ``.rknn`` build (``backbone_127``); ``image`` is None for a
    part whose inputs are features computed by other parts — by convention its inputs
    are, in graph order, the first outputs of the image parts listed before it (the
    export check builds the head's sample inputs that way).
    """

    role: Role
    onnx: Path
    rknn_stem: str
    image: ImageInput | None = None


def rknn_precision(role: Role, int8_search: bool) -> str:
    """``int8`` for the search backbone when asked for, else ``fp16``.

    Only the search backbone is ever quantised: the template runs once per
    initialisation, and the head gains nothing measurable from int8.
    """
    return "int8" if role == "search" and int8_search else "fp16"


def rknn_path(part: ModelPart, runtime: RuntimeConfig) -> Path:
    """The ``.rknn`` the ``rknn`` backend loads for ``part``."""
    precision = rknn_precision(part.role, runtime.rknn_int8_search)
    return rknn_file(part.onnx, part.rknn_stem, precision)


def open_sessions(parts: Sequence[ModelPart], runtime: RuntimeConfig) -> dict[Role, Session]:
    """A ready session per role of ``parts`` on ``runtime.backend``.

    Raises :class:`ConfigError` for an unknown backend or a missing
    ``rknn-toolkit-lite2``, :class:`ModelMissingError` for a ``.rknn`` not yet
    converted (or its build recipe, for the simulator), and the backends' own load
    errors.
    """
    if runtime.backend == "onnxruntime":
        return _onnxruntime_sessions(parts, runtime)
    if runtime.backend == "rknn":
        return _rknn_sessions(parts, runtime, rknnlite_class())
    if runtime.backend == "rknn-sim":
        from hclt_cli.runtime.simulator import SimulatorLite

        return _rknn_sessions(parts, runtime, SimulatorLite)
    raise ConfigError(f"backend {runtime.backend!r} is not one of {', '.join(BACKENDS)}")


def _onnxruntime_sessions(
    parts: Sequence[ModelPart], runtime: RuntimeConfig
) -> dict[Role, Session]:
    by_file: dict[Path, Session] = {}
    sessions: dict[Role, Session] = {}
    for part in parts:
        if part.onnx not in by_file:
            model = load_with_dynamic_input(part.onnx, part.image.name) if part.image else part.onnx
            by_file[part.onnx] = OnnxSession(make_session(model, runtime, label=str(part.onnx)))
        sessions[part.role] = by_file[part.onnx]
    return sessions


def _rknn_sessions(parts: Sequence[ModelPart], runtime: RuntimeConfig, lite_class: object) -> dict[Role, Session]:
    sessions: dict[Role, Session] = {}
    try:
        for part in parts:
            sessions[part.role] = _rknn_session(part, runtime, lite_class)
    except BaseException:
        for session in sessions.values():
            session.close()
        raise
    return sessions


def _rknn_session(part: ModelPart, runtime: RuntimeConfig, lite_class: object) -> RknnSession:
    path = rknn_path(part, runtime)
    if not path.is_file():
        flags = " --int8 --calibration DIR" if path.name.endswith(".int8.rknn") else ""
        raise ModelMissingError(
            f"{path} not found: convert the model for the NPU with "
            f"`hclt models export-rknn {part.onnx.parent.name}{flags}`"
        )
    graph = (
        load_with_fixed_input(part.onnx, part.image.name, part.image.side)
        if part.image
        else load_model(part.onnx)
    )
    inputs, outputs = graph_tensors(graph)
    return RknnSession(
        path,
        inputs,
        outputs,
        image_inputs=frozenset([part.image.name]) if part.image else frozenset(),
        core_mask=core_mask(lite_class, runtime.npu_cores.for_role(part.role)),
        lite_class=lite_class,
    )
