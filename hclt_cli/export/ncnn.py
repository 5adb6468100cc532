"""ncnn → ONNX, for the layer types the LightFC graphs use and nothing else.

LightFC's fp32 weights exist upstream only as ncnn files (a ``.param`` text graph and a
``.bin`` of weights). This converter maps each ncnn layer onto opset-13 ONNX nodes:

=====================  =====================================================
ncnn layer             ONNX
=====================  =====================================================
Input                  a graph input (name and shape from the caller)
Convolution            Conv (+ Relu / Sigmoid / Clip for the fused activation)
ConvolutionDepthWise   Conv with ``group``
Split                  nothing: its outputs are its input
BinaryOp add/sub/mul/div  Add / Sub / Mul / Div (broadcasting)
Pooling, global average  GlobalAveragePool
Reshape                Reshape (ncnn ``w, h, c`` order → NCHW with the batch)
Permute 2-D swap       Transpose
MatMul                 MatMul
GELU (erf)             x · (1 + erf(x/√2)) / 2
Concat                 Concat
Clip                   Clip
=====================  =====================================================

Anything else — another layer type, a parameter that changes what a layer computes, a
weight blob stored in fp16 or int8 — stops the conversion with one line naming the file,
the layer and what is not supported, rather than producing a graph that computes
something else. Every byte of the ``.bin`` must be consumed, in layer order: a file that
is short, or longer than its graph needs, is not the file the graph was made with.

ncnn blobs have no batch axis: a ``(c, h, w)`` blob is an NCHW tensor ``(1, c, h, w)``, a
``(h, w)`` one is ``(1, h, w)``. The output is deterministic — the same files always
give the same bytes — so a converted graph can be checked by its sha256.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from hclt_cli.errors import ModelError

MAGIC = "7767517"
"""The first line of every ncnn ``.param`` file."""
OPSET = 13
PRODUCER = "hclt ncnn converter"

RAW_FP32 = 0x00000000
"""Weight storage tag of plain float32 data (the only one these files use)."""

Dim = int | str
"""A tensor dimension: a size, or a name for a dynamic one."""


class ConversionError(ModelError):
    """An ncnn graph or weight file this converter cannot turn into ONNX."""


@dataclass(frozen=True)
class Layer:
    """One line of a ``.param`` file."""

    type: str
    name: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    params: dict[int, int | float | tuple[float, ...]]
    line: int


@dataclass(frozen=True)
class TensorIO:
    """A graph input or output: its ONNX name and NCHW shape."""

    name: str
    shape: tuple[Dim, ...]


def parse_param(text: str, label: str) -> list[Layer]:
    """The layers of a ``.param`` file; a malformed one is one :class:`ConversionError`."""
    lines = [line.strip() for line in text.splitlines()]
    lines = [line for line in lines if line]
    if not lines or lines[0] != MAGIC:
        raise ConversionError(f"{label}: not an ncnn .param file (first line is not the magic {MAGIC})")
    try:
        layer_count, _blob_count = (int(v) for v in lines[1].split())
    except (IndexError, ValueError):
        raise ConversionError(f"{label}: line 2 must hold the layer and blob counts") from None
    layers = [_parse_layer(line, number, label) for number, line in enumerate(lines[2:], start=3)]
    if len(layers) != layer_count:
        raise ConversionError(f"{label}: header says {layer_count} layers, the file has {len(layers)}")
    return layers


def _parse_layer(line: str, number: int, label: str) -> Layer:
    fields = line.split()
    try:
        kind, name, n_in, n_out = fields[0], fields[1], int(fields[2]), int(fields[3])
        blobs = fields[4:4 + n_in + n_out]
        if len(blobs) != n_in + n_out:
            raise ValueError
        params = dict(_parse_param_value(item) for item in fields[4 + n_in + n_out:])
    except (IndexError, ValueError):
        raise ConversionError(f"{label}: line {number} is not an ncnn layer: {line[:60]!r}") from None
    return Layer(kind, name, tuple(blobs[:n_in]), tuple(blobs[n_in:]), params, number)


def _parse_param_value(item: str) -> tuple[int, int | float | tuple[float, ...]]:
    """``k=v``; an array is written ``-(23300 + k)=n,v1,...,vn``."""
    key_text, value = item.split("=", 1)
    key = int(key_text)
    if key <= -23300:
        count, *values = value.split(",")
        if int(count) != len(values):
            raise ValueError(item)
        return -23300 - key, tuple(float(v) for v in values)
    if any(c in value for c in ".eE"):
        return key, float(value)
    return key, int(value)


class WeightReader:
    """The ``.bin`` file, read in layer order as ncnn's model loader reads it."""

    def __init__(self, data: bytes, label: str) -> None:
        self.data, self.label, self.offset = data, label, 0

    def raw(self, count: int, what: str) -> np.ndarray:
        """``count`` float32 values with no storage tag (biases)."""
        end = self.offset + 4 * count
        if end > len(self.data):
            raise ConversionError(f"{self.label} ends early: {what} needs {4 * count} bytes at offset "
                                  f"{self.offset}, {len(self.data) - self.offset} are left")
        values = np.frombuffer(self.data, "<f4", count, self.offset).copy()
        self.offset = end
        return values

    def tagged(self, count: int, what: str) -> np.ndarray:
        """``count`` weights behind a 4-byte storage tag, which must say raw float32."""
        if self.offset + 4 > len(self.data):
            raise ConversionError(f"{self.label} ends early: no storage tag for {what} at offset {self.offset}")
        (tag,) = struct.unpack_from("<I", self.data, self.offset)
        if tag != RAW_FP32:
            raise ConversionError(f"{self.label}: {what} is stored with tag 0x{tag:08x}; only raw float32 "
                                  "(tag 0) is supported")
        self.offset += 4
        return self.raw(count, what)

    def finish(self) -> None:
        if self.offset != len(self.data):
            raise ConversionError(f"{self.label}: {len(self.data) - self.offset} bytes after the last layer's "
                                  "weights: the file does not belong to this graph")


@dataclass
class _Builder:
    """The ONNX graph being built, and the rank of every ncnn blob so far."""

    label: str
    nodes: list[onnx.NodeProto] = field(default_factory=list)
    initializers: list[onnx.TensorProto] = field(default_factory=list)
    rank: dict[str, int] = field(default_factory=dict)
    """ncnn dims of each blob: 1 (w), 2 (h, w) or 3 (c, h, w)."""
    alias: dict[str, str] = field(default_factory=dict)
    """Blob → the ONNX value that holds it (Split outputs are their input)."""

    def value(self, blob: str) -> str:
        return self.alias.get(blob, blob)

    def const(self, name: str, array: np.ndarray) -> str:
        self.initializers.append(numpy_helper.from_array(array, name))
        return name

    def node(self, op: str, inputs: Sequence[str], output: str, name: str, **attrs: Any) -> str:
        self.nodes.append(helper.make_node(op, list(inputs), [output], name=name, **attrs))
        return output

    def number(self, layer: Layer, key: int, default: float | None = None) -> float:
        """Scalar parameter ``key`` of ``layer`` (``default`` when absent); an array or a
        missing required value there is a malformed file."""
        value = layer.params.get(key, default)
        if value is None or isinstance(value, tuple):
            raise self.fail(layer, f"parameter {key} must be one number")
        return value

    def fail(self, layer: Layer, what: str) -> ConversionError:
        return ConversionError(f"{self.label} line {layer.line}: {layer.type} {layer.name}: {what}")


def convert(param_text: str, weights: bytes, inputs: Sequence[TensorIO], outputs: Sequence[TensorIO],
            label: str) -> onnx.ModelProto:
    """The ONNX model of one ncnn graph. ``inputs`` name and shape the ``Input`` layers in
    file order; ``outputs`` name the graph's final blobs (those no layer reads), in file
    order. ``label`` names the graph in errors."""
    layers = parse_param(param_text, f"{label}.param")
    reader = WeightReader(weights, f"{label}.bin")
    b = _Builder(label)
    input_layers = [layer for layer in layers if layer.type == "Input"]
    if len(input_layers) != len(inputs):
        raise ConversionError(f"{label}: the graph has {len(input_layers)} inputs, {len(inputs)} were named")
    graph_inputs = []
    for layer, spec in zip(input_layers, inputs, strict=True):
        b.alias[layer.outputs[0]] = spec.name
        b.rank[layer.outputs[0]] = len(spec.shape) - 1
        graph_inputs.append(helper.make_tensor_value_info(spec.name, TensorProto.FLOAT, list(spec.shape)))
    for layer in layers:
        if layer.type != "Input":
            _LAYERS.get(layer.type, _unsupported)(b, layer, reader)
    reader.finish()
    consumed = {blob for layer in layers for blob in layer.inputs}
    finals = [blob for layer in layers for blob in layer.outputs if blob not in consumed]
    if len(finals) != len(outputs):
        raise ConversionError(f"{label}: the graph has {len(finals)} outputs, {len(outputs)} were named")
    graph_outputs = []
    for blob, spec in zip(finals, outputs, strict=True):
        b.node("Identity", [b.value(blob)], spec.name, f"output_{spec.name}")
        graph_outputs.append(helper.make_tensor_value_info(spec.name, TensorProto.FLOAT, list(spec.shape)))
    graph = helper.make_graph(b.nodes, label, graph_inputs, graph_outputs, b.initializers)
    model = helper.make_model(graph, producer_name=PRODUCER, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    try:
        onnx.checker.check_model(model)
    except onnx.checker.ValidationError as err:
        raise ConversionError(f"{label}: the converted graph is not valid ONNX ({str(err).splitlines()[0]})") from None
    return model


def convert_files(param: Path, weights: Path, out: Path, inputs: Sequence[TensorIO],
                  outputs: Sequence[TensorIO]) -> None:
    """Convert ``param``/``weights`` into ``out``, written beside it and moved into place
    so that a failed conversion leaves nothing behind."""
    label = param.name.removesuffix(".param")
    try:
        text = param.read_text(encoding="utf-8")
        data = weights.read_bytes()
    except (OSError, UnicodeDecodeError) as err:
        raise ConversionError(f"cannot read {label}: {getattr(err, 'strerror', None) or err}") from None
    model = convert(text, data, inputs, outputs, label)
    tmp = out.with_name(out.name + ".part")
    try:
        tmp.write_bytes(model.SerializeToString(deterministic=True))
        tmp.replace(out)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise ConversionError(f"cannot write {out}: {err.strerror or err}") from None


# -- layers --------------------------------------------------------------------------------

def _unsupported(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    raise b.fail(layer, f"layer type {layer.type} is not supported (supported: {', '.join(sorted(_LAYERS))})")


def _only(b: _Builder, layer: Layer, allowed: dict[int, object]) -> None:
    """Refuse parameters this converter does not model: any key not in ``allowed`` whose
    value is not the default given there (``None``: any value is handled)."""
    for key, value in layer.params.items():
        if key not in allowed:
            raise b.fail(layer, f"parameter {key}={value} is not supported")
        expected = allowed[key]
        if expected is not None and value != expected:
            raise b.fail(layer, f"parameter {key}={value} is not supported (only {expected})")


def _convolution(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: None, 1: None, 11: None, 2: None, 12: None, 3: None, 13: None, 4: None, 14: None,
                     15: None, 16: None, 5: None, 6: None, 7: None, 8: 0, 9: None, 10: None, 18: 0.0, 19: 0})
    out_c = int(b.number(layer, 0))
    kw = int(b.number(layer, 1, 0))
    kh = int(b.number(layer, 11, kw))
    group = int(b.number(layer, 7, 1)) if layer.type == "ConvolutionDepthWise" else 1
    size = int(b.number(layer, 6))
    if kw <= 0 or out_c <= 0 or size % (out_c * kw * kh):
        raise b.fail(layer, f"weight_data_size {size} does not fit {out_c} outputs of {kh}×{kw}")
    in_c = size // (out_c * kw * kh)  # per group
    pad_l, pad_t = int(b.number(layer, 4, 0)), int(b.number(layer, 14, b.number(layer, 4, 0)))
    pad_r, pad_b = int(b.number(layer, 15, pad_l)), int(b.number(layer, 16, pad_t))
    if min(pad_l, pad_t, pad_r, pad_b) < 0:
        raise b.fail(layer, "automatic ('same') padding is not supported")
    weight = reader.tagged(size, f"{layer.name} weights").reshape(out_c, in_c, kh, kw)
    inputs = [b.value(layer.inputs[0]), b.const(f"{layer.name}.weight", weight)]
    if int(b.number(layer, 5, 0)):
        inputs.append(b.const(f"{layer.name}.bias", reader.raw(out_c, f"{layer.name} bias")))
    conv = layer.outputs[0] if int(b.number(layer, 9, 0)) == 0 else f"{layer.name}.conv"
    b.node("Conv", inputs, conv, layer.name, kernel_shape=[kh, kw], group=group,
           dilations=[int(b.number(layer, 12, b.number(layer, 2, 1))), int(b.number(layer, 2, 1))],
           strides=[int(b.number(layer, 13, b.number(layer, 3, 1))), int(b.number(layer, 3, 1))],
           pads=[pad_t, pad_l, pad_b, pad_r])
    _activation(b, layer, conv, layer.outputs[0])
    b.rank[layer.outputs[0]] = 3


def _activation(b: _Builder, layer: Layer, src: str, dst: str) -> None:
    kind = int(b.number(layer, 9, 0))
    if kind == 0:
        return
    if kind == 1:
        b.node("Relu", [src], dst, f"{layer.name}.relu")
    elif kind == 4:
        b.node("Sigmoid", [src], dst, f"{layer.name}.sigmoid")
    elif kind == 3:
        bounds = layer.params.get(10)
        if not isinstance(bounds, tuple) or len(bounds) != 2:
            raise b.fail(layer, "a clip activation needs its two bounds")
        _clip(b, f"{layer.name}.clip", src, dst, bounds[0], bounds[1])
    else:
        raise b.fail(layer, f"activation type {kind} is not supported (only none, ReLU, clip, sigmoid)")


def _clip(b: _Builder, name: str, src: str, dst: str, low: float, high: float) -> None:
    b.node("Clip", [src, b.const(f"{name}.min", np.array(low, np.float32)),
                    b.const(f"{name}.max", np.array(high, np.float32))], dst, name)


def _split(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {})
    for out in layer.outputs:
        b.alias[out] = b.value(layer.inputs[0])
        b.rank[out] = b.rank[layer.inputs[0]]


_BINARY = {0: "Add", 1: "Sub", 2: "Mul", 3: "Div"}


def _binary(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: None})
    op = _BINARY.get(int(b.number(layer, 0, 0)))
    if op is None or len(layer.inputs) != 2:
        raise b.fail(layer, f"only add, sub, mul and div of two blobs are supported (op {layer.params.get(0, 0)})")
    b.node(op, [b.value(i) for i in layer.inputs], layer.outputs[0], layer.name)
    b.rank[layer.outputs[0]] = max(b.rank[i] for i in layer.inputs)


def _pooling(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: 1, 4: 1})
    if layer.params.get(0) != 1 or layer.params.get(4) != 1:
        raise b.fail(layer, "only global average pooling is supported")
    b.node("GlobalAveragePool", [b.value(layer.inputs[0])], layer.outputs[0], layer.name)
    b.rank[layer.outputs[0]] = 3  # ncnn's 1-D (c) result, read as (c, 1, 1) by what follows


def _reshape(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: None, 1: None, 2: None})
    dims = [int(b.number(layer, k)) for k in (2, 1, 0) if k in layer.params]  # c, h, w present
    if not dims or 0 in dims or any(d < -1 for d in dims):
        raise b.fail(layer, "only explicit sizes and -1 are supported")
    shape = b.const(f"{layer.name}.shape", np.array([1, *dims], np.int64))
    b.node("Reshape", [b.value(layer.inputs[0]), shape], layer.outputs[0], layer.name)
    b.rank[layer.outputs[0]] = len(dims)


def _permute(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: 1})
    if b.rank[layer.inputs[0]] != 2 or layer.params.get(0) != 1:
        raise b.fail(layer, "only swapping the two axes of a 2-D blob is supported")
    b.node("Transpose", [b.value(layer.inputs[0])], layer.outputs[0], layer.name, perm=[0, 2, 1])
    b.rank[layer.outputs[0]] = 2


def _matmul(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {})
    if len(layer.inputs) != 2:
        raise b.fail(layer, "only the product of two blobs is supported")
    b.node("MatMul", [b.value(i) for i in layer.inputs], layer.outputs[0], layer.name)
    b.rank[layer.outputs[0]] = max(b.rank[i] for i in layer.inputs)


def _gelu(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: 0})
    x, n = b.value(layer.inputs[0]), layer.name
    scaled = b.node("Div", [x, b.const(f"{n}.sqrt2", np.array(math.sqrt(2.0), np.float32))], f"{n}.scaled", f"{n}.div")
    erf = b.node("Erf", [scaled], f"{n}.erf", f"{n}.erf")
    one = b.node("Add", [erf, b.const(f"{n}.one", np.array(1.0, np.float32))], f"{n}.one_plus", f"{n}.add")
    both = b.node("Mul", [x, one], f"{n}.product", f"{n}.mul")
    b.node("Mul", [both, b.const(f"{n}.half", np.array(0.5, np.float32))], layer.outputs[0], f"{n}.half_mul")
    b.rank[layer.outputs[0]] = b.rank[layer.inputs[0]]


def _concat(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: None})
    axis = int(b.number(layer, 0, 0))
    rank = b.rank[layer.inputs[0]]
    if not 0 <= axis < rank:
        raise b.fail(layer, f"axis {axis} is not one of the blob's {rank} axes")
    b.node("Concat", [b.value(i) for i in layer.inputs], layer.outputs[0], layer.name, axis=axis + 1)
    b.rank[layer.outputs[0]] = rank


def _clip_layer(b: _Builder, layer: Layer, reader: WeightReader) -> None:
    _only(b, layer, {0: None, 1: None})
    _clip(b, layer.name, b.value(layer.inputs[0]), layer.outputs[0],
          float(b.number(layer, 0, -math.inf)), float(b.number(layer, 1, math.inf)))
    b.rank[layer.outputs[0]] = b.rank[layer.inputs[0]]


_LAYERS = {
    "Convolution": _convolution,
    "ConvolutionDepthWise": _convolution,
    "Split": _split,
    "BinaryOp": _binary,
    "Pooling": _pooling,
    "Reshape": _reshape,
    "Permute": _permute,
    "MatMul": _matmul,
    "GELU": _gelu,
    "Concat": _concat,
    "Clip": _clip_layer,
}
