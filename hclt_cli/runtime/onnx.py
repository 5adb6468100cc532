"""onnxruntime sessions: the one place where they are made.

Every RD builds its sessions through :func:`make_session`, so the thread budget of a
:class:`RuntimeConfig` is the only one any ONNX model ever sees, and a model file that is
truncated or is not ONNX at all reaches the user as one :class:`ModelCorruptError` line
instead of an onnxruntime traceback.

:func:`load_with_dynamic_input` exists because the upstream NanoTrack backbones were
exported with a fixed 1×3×255×255 input, while the same backbone must also embed the
127×127 template. onnxruntime refuses a shape that contradicts the declared one, so the
declared input H and W are made symbolic while loading. The rewrite happens in memory:
the file on disk stays byte-identical to the upstream download and keeps matching its
sha256 in the model manifest. :func:`load_with_fixed_input` is the opposite rewrite, for
the RKNN path: the NPU compiler wants one fixed size per model, so the template backbone
is a copy of the same graph fixed at 127×127. :func:`load_with_map_side` re-sizes a graph
whose reshapes spell its input map's size as constants (LightFC's fusion), for a search
region narrower than the one it was exported for.

:class:`OnnxSession` is onnxruntime behind the backend-neutral
:class:`~hclt_cli.runtime.session.Session` contract.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
from google.protobuf.message import DecodeError
from onnxruntime.capi import onnxruntime_pybind11_state as _ort_errors

from hclt_cli.errors import ModelCorruptError, ModelMissingError, first_line
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.session import TensorInfo

_LOAD_ERRORS = (
    _ort_errors.Fail,
    _ort_errors.InvalidArgument,
    _ort_errors.InvalidGraph,
    _ort_errors.InvalidProtobuf,
    _ort_errors.NoModel,
    _ort_errors.NotImplemented,
    _ort_errors.RuntimeException,
)
"""What onnxruntime raises for a model it cannot parse or build (all plain ``Exception``
subclasses, so they have to be named)."""


STOP_SPINNING_AFTER_RUN = ("session.force_spinning_stop", "1")
"""onnxruntime's session option that sends a pool's threads to sleep as a run ends
(``kOrtSessionOptionsConfigForceSpinningStop``)."""
NEVER_SPIN = ("session.intra_op.allow_spinning", "0")
"""onnxruntime's session option that sends a pool's threads to sleep whenever they have
no work, within a run too (``kOrtSessionOptionsConfigAllowIntraOpSpinning``)."""


def session_options(runtime: RuntimeConfig) -> ort.SessionOptions:
    """Options for every hclt session: the thread budget of ``runtime``, all graph
    optimisations (constant folding also removes the Cast nodes of the fp16 converted
    models), and parallel operator execution only when more than one inter-op thread is
    granted — the sequential mode ignores the inter-op count.

    A session's pool threads stop spinning when its run returns
    (:data:`STOP_SPINNING_AFTER_RUN`). An RD call runs several sessions one after the
    other (a backbone, a fusion, heads), each with a pool of its own; by onnxruntime's
    default each pool's threads go on spinning for a while after its run, on the cores
    the next session's run, the decoder and the encoder need, and with two threads a
    LightFC call (five sessions) took longer than with one. Within a run the pool still
    spins between operators, where spinning is what saves time — unless the runtime's
    cores are shared with other calls running at once (``runtime.shared_cores``): then
    its threads never spin (:data:`NEVER_SPIN`): two calls of two threads each on two
    cores, spinning within their runs, took far longer than two calls of one thread."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = runtime.intra_op_threads
    opts.inter_op_num_threads = runtime.inter_op_threads
    opts.add_session_config_entry(*(NEVER_SPIN if runtime.shared_cores else STOP_SPINNING_AFTER_RUN))
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = (
        ort.ExecutionMode.ORT_PARALLEL
        if runtime.inter_op_threads > 1
        else ort.ExecutionMode.ORT_SEQUENTIAL
    )
    return opts


def make_session(
    model: Path | bytes, runtime: RuntimeConfig, *, label: str | None = None
) -> ort.InferenceSession:
    """A CPU session for a model file or serialised model bytes.

    ``label`` names the model in error messages (defaults to the path). Raises
    :class:`ModelMissingError` for a path that does not exist and
    :class:`ModelCorruptError` for bytes onnxruntime cannot load.
    """
    label = label or (str(model) if isinstance(model, Path) else "ONNX model")
    source = str(_existing(model, label)) if isinstance(model, Path) else model
    try:
        return ort.InferenceSession(
            source, sess_options=session_options(runtime), providers=["CPUExecutionProvider"]
        )
    except _LOAD_ERRORS as err:
        raise ModelCorruptError(
            f"{label}: cannot load the ONNX model ({first_line(err)})"
        ) from err


def load_with_dynamic_input(path: Path, input_name: str, axes: Sequence[int] = (2, 3)) -> bytes:
    """The model at ``path`` with the given ``axes`` of input ``input_name`` symbolic.

    Besides the input, the cached shapes that were inferred from the fixed size are
    dropped — every intermediate ``value_info`` and the shapes of the graph outputs — so
    that onnxruntime infers them again for whatever size it is fed. Nodes and weights
    are untouched. Returns the serialised model, ready for :func:`make_session`.
    """
    model = load_model(path)
    dims = _input_dims(model, input_name, max(axes) + 1, str(path))
    for axis in axes:
        dims[axis].ClearField("dim_value")
        dims[axis].dim_param = f"{input_name}_{axis}"
    _forget_shapes(model)
    return model.SerializeToString()


def load_with_map_side(path: Path, input_name: str, side: int) -> bytes:
    """The model at ``path`` fed a square map of ``side`` cells in NCHW input
    ``input_name`` instead of the size it was exported for: the input's H and W, and every
    Reshape target that spells the old side (``[…, C, H, W]``) or the old area
    (``[…, C, H·W]``) in its trailing axes, set for ``side``; the inferred shapes are
    dropped as in :func:`load_with_dynamic_input`. A graph none of whose Reshape targets
    spells the map is not the expected model (:class:`ModelCorruptError`)."""
    model = load_model(path)
    dims = _input_dims(model, input_name, 4, str(path))
    old = dims[2].dim_value
    if old <= 0 or dims[3].dim_value != old:
        raise ModelCorruptError(f"{path}: input {input_name!r} is not a fixed square map")
    targets = {node.input[1] for node in model.graph.node if node.op_type == "Reshape" and len(node.input) > 1}
    changed = 0
    for init in model.graph.initializer:
        if init.name not in targets:
            continue
        shape = onnx.numpy_helper.to_array(init).copy()
        if shape.ndim != 1:
            continue
        if len(shape) >= 4 and shape[-2] == old and shape[-1] == old:
            shape[-2:] = side
        elif len(shape) >= 3 and shape[-1] == old * old:
            shape[-1] = side * side
        else:
            continue
        init.CopyFrom(onnx.numpy_helper.from_array(shape, init.name))
        changed += 1
    if not changed:
        raise ModelCorruptError(f"{path}: no reshape spells the {old}×{old} map of {input_name!r}")
    for axis in (2, 3):
        dims[axis].dim_value = side
    _forget_shapes(model)
    return model.SerializeToString()


def load_with_fixed_input(path: Path, input_name: str, side: int) -> onnx.ModelProto:
    """The model at ``path`` with the H and W of NCHW input ``input_name`` fixed to
    ``side``, and every shape inferred again for that size (so its outputs declare the
    feature-map size the NPU model will produce: 8×8 for a 127 NanoTrack template)."""
    model = load_model(path)
    dims = _input_dims(model, input_name, 4, str(path))
    for axis in (2, 3):
        dims[axis].ClearField("dim_param")
        dims[axis].dim_value = side
    _forget_shapes(model)
    try:
        return onnx.shape_inference.infer_shapes(model, strict_mode=True)
    except onnx.shape_inference.InferenceError as err:
        raise ModelCorruptError(
            f"{path}: does not take a {side}×{side} input ({first_line(err)})"
        ) from err


def load_model(path: Path) -> onnx.ModelProto:
    """The parsed ONNX graph at ``path``; a missing or unparsable file is a model error."""
    label = str(path)
    try:
        return onnx.load_from_string(_existing(path, label).read_bytes())
    except DecodeError as err:
        raise ModelCorruptError(f"{label}: not a readable ONNX file ({first_line(err)})") from err


def graph_tensors(model: onnx.ModelProto) -> tuple[tuple[TensorInfo, ...], tuple[TensorInfo, ...]]:
    """The declared inputs and outputs of ``model`` (initialisers excluded)."""
    weights = {init.name for init in model.graph.initializer}
    inputs = tuple(_value_info(v) for v in model.graph.input if v.name not in weights)
    return inputs, tuple(_value_info(v) for v in model.graph.output)


class OnnxSession:
    """An onnxruntime session as a :class:`~hclt_cli.runtime.session.Session`: feeds go
    through unchanged, every output is returned in graph order."""

    def __init__(self, session: ort.InferenceSession) -> None:
        self._session = session
        self._inputs = tuple(_node_info(arg) for arg in session.get_inputs())
        self._outputs = tuple(_node_info(arg) for arg in session.get_outputs())

    @property
    def inputs(self) -> tuple[TensorInfo, ...]:
        return self._inputs

    @property
    def outputs(self) -> tuple[TensorInfo, ...]:
        return self._outputs

    def run(self, feeds: Mapping[str, np.ndarray]) -> list[np.ndarray]:
        return self._session.run(None, dict(feeds))

    def close(self) -> None:
        """Nothing to give back: onnxruntime memory goes with the Python object."""


_ORT_TYPES = {
    "tensor(float)": "float32",
    "tensor(float16)": "float16",
    "tensor(double)": "float64",
    "tensor(uint8)": "uint8",
    "tensor(int8)": "int8",
    "tensor(int32)": "int32",
    "tensor(int64)": "int64",
}


def _node_info(arg: ort.NodeArg) -> TensorInfo:
    return TensorInfo(arg.name, tuple(arg.shape), _ORT_TYPES.get(arg.type, arg.type))


def _value_info(value: onnx.ValueInfoProto) -> TensorInfo:
    tensor = value.type.tensor_type
    shape = tuple(
        d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in tensor.shape.dim
    )
    dtype = np.dtype(onnx.helper.tensor_dtype_to_np_dtype(tensor.elem_type)).name
    return TensorInfo(value.name, shape, dtype)


def _input_dims(model: onnx.ModelProto, input_name: str, rank: int, label: str) -> Any:
    """The mutable dims of input ``input_name``, which must have at least ``rank`` axes."""
    inputs = {value.name: value for value in model.graph.input}
    if input_name not in inputs:
        raise ModelCorruptError(
            f"{label}: no input {input_name!r} (inputs: {', '.join(inputs) or 'none'}); "
            "the file is truncated or not the expected model"
        )
    dims = inputs[input_name].type.tensor_type.shape.dim
    if len(dims) < rank:
        raise ModelCorruptError(f"{label}: input {input_name!r} has rank {len(dims)}, not an image")
    return dims


def _forget_shapes(model: onnx.ModelProto) -> None:
    """Drop the shapes inferred from the old input size — every intermediate
    ``value_info`` and the graph outputs' shapes — so they are inferred again."""
    del model.graph.value_info[:]
    for output in model.graph.output:
        output.type.tensor_type.ClearField("shape")


def _existing(path: Path, label: str) -> Path:
    if not path.is_file():
        raise ModelMissingError(f"{label}: model file not found")
    return path

