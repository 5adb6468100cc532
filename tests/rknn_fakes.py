"""Stand-ins for Rockchip's ``RKNNLite`` (board runtime) and ``RKNN`` (converter) that
run onnxruntime underneath.

Their methods have the signatures of rknn-toolkit-lite2 2.5.0 (``rknn_lite.py``) and of
rknn-toolkit2 2.5.0's ``rknn/api/rknn.py`` as installed from PyPI (whose ``inference``
has no ``data_type``: it reads the arrays' dtype), with no ``**kwargs``, so a call hclt
makes with a wrong keyword fails here as it would with the real ones. A fake
"compiled" model is simply the ONNX bytes the converter loaded: ``FakeRKNN.export_rknn``
writes them and ``FakeRKNNLite.load_rknn`` reads them back, so a conversion followed by
a board run executes the very graphs hclt produced (the fixed-127 copy included).

Like the real runtime, inference takes NHWC inputs and returns NCHW ``float32`` outputs;
the fakes convert and refuse any other ``data_format``.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import ClassVar

import numpy as np
import onnxruntime as ort
import pytest


def _ort(model_bytes: bytes) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(model_bytes, sess_options=opts, providers=["CPUExecutionProvider"])


def _run_nhwc(
    session: ort.InferenceSession,
    inputs: list[np.ndarray],
    data_type: str | None,
    data_format: str | None,
) -> list[np.ndarray]:
    if data_format != "nhwc":
        raise AssertionError(f"hclt must feed NHWC, got data_format={data_format!r}")
    if data_type not in ("uint8", "float32") or any(x.dtype != np.dtype(data_type) for x in inputs):
        raise AssertionError(f"data_type {data_type!r} does not match {[x.dtype for x in inputs]}")
    names = [arg.name for arg in session.get_inputs()]
    feeds = {
        name: (x.transpose(0, 3, 1, 2) if x.ndim == 4 else x).astype(np.float32)
        for name, x in zip(names, inputs, strict=True)
    }
    return session.run(None, feeds)


class FakeRKNNLite:
    """``rknnlite.api.RKNNLite``. Class attributes set behaviour per test (subclass it
    with :func:`lite_class`); every instance is appended to ``instances``."""

    NPU_CORE_AUTO = 0
    NPU_CORE_0 = 1
    NPU_CORE_1 = 2
    NPU_CORE_2 = 4
    NPU_CORE_0_1 = 3
    NPU_CORE_0_1_2 = 7
    NPU_CORE_ALL = 0xFFFF

    load_ret = 0
    init_ret = 0
    inference_none = False
    output_transform = staticmethod(lambda outputs: outputs)
    instances: ClassVar[list[FakeRKNNLite]] = []

    def __init__(self, verbose=False, verbose_file=None):
        self.path: str | None = None
        self.core_mask: int | None = None
        self.calls: list[dict] = []
        self.released = 0
        self._session: ort.InferenceSession | None = None
        self._model: bytes | None = None
        type(self).instances.append(self)

    def load_rknn(self, path, key_path=None):
        self.path = path
        if self.load_ret != 0:
            return self.load_ret
        self._model = Path(path).read_bytes()
        return 0

    def init_runtime(self, target=None, device_id=None, async_mode=False, core_mask=NPU_CORE_AUTO):
        self.core_mask = core_mask
        if self.init_ret != 0:
            return self.init_ret
        self._session = _ort(self._model)
        return 0

    def inference(
        self,
        inputs,
        data_type=None,
        data_format=None,
        inputs_pass_through=None,
        get_frame_id=False,
        reuse_outputs=False,
    ):
        self.calls.append(
            {
                "inputs": [x.copy() for x in inputs],
                "data_type": data_type,
                "data_format": data_format,
            }
        )
        if self.inference_none:
            return None
        return self.output_transform(_run_nhwc(self._session, inputs, data_type, data_format))

    def get_sdk_version(self):
        return "API: 2.3.2 (fake)\nDriver: 0.9.8\n"

    def release(self):
        self.released += 1


def lite_class(**behaviour) -> type[FakeRKNNLite]:
    """A fresh :class:`FakeRKNNLite` subclass with its own ``instances`` list."""
    if "output_transform" in behaviour:
        behaviour["output_transform"] = staticmethod(behaviour["output_transform"])
    return type("FakeRKNNLite", (FakeRKNNLite,), {"instances": [], **behaviour})


def identity_model() -> bytes:
    """The smallest model the fakes can load: ``y = x`` on a 1×3×4×4 tensor."""
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("Identity", ["x"], ["y"])],
        "identity",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 4, 4])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, 4, 4])],
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]).SerializeToString()


def write_builds(model_folder: Path) -> None:
    """Fake fp16 builds of a NanoTrack folder, as :class:`FakeRKNN` would export them:
    the backbone fixed at 127, the backbone at 255, the head."""
    from hclt_cli.runtime.onnx import load_with_fixed_input

    rknn = model_folder / "rknn"
    rknn.mkdir(exist_ok=True)
    backbone = model_folder / "backbone.onnx"
    fixed = load_with_fixed_input(backbone, "input", 127).SerializeToString()
    (rknn / "backbone_127.fp16.rknn").write_bytes(fixed)
    (rknn / "backbone_255.fp16.rknn").write_bytes(backbone.read_bytes())
    (rknn / "head.fp16.rknn").write_bytes((model_folder / "head.onnx").read_bytes())


class FakeRKNN:
    """``rknn.api.RKNN``: the converter with its PC simulator."""

    NPU_CORE_AUTO = 0x0
    NPU_CORE_0 = 0x1
    NPU_CORE_1 = 0x2
    NPU_CORE_2 = 0x4
    NPU_CORE_0_1 = 0x3
    NPU_CORE_0_1_2 = 0x7
    NPU_CORE_ALL = 0xFFFF

    build_ret = 0
    simulator_ret = 0
    output_noise = 0.0
    instances: ClassVar[list[FakeRKNN]] = []

    def __init__(self, verbose=False, verbose_file=None):
        self.config_args: dict | None = None
        self.onnx: bytes | None = None
        self.build_args: dict | None = None
        self.dataset: list[np.ndarray] = []
        self.exported: str | None = None
        self.analysed: list[np.ndarray] | None = None
        self.inferences = 0
        self.released = 0
        self._session: ort.InferenceSession | None = None
        type(self).instances.append(self)

    def config(
        self,
        mean_values=None,
        std_values=None,
        quantized_dtype="w8a8",
        quantized_algorithm="normal",
        quantized_method="channel",
        quantized_hybrid_level=0,
        target_platform=None,
        quant_img_RGB2BGR=False,
        float_dtype="float16",
        optimization_level=3,
    ):
        self.config_args = {
            "mean_values": mean_values,
            "std_values": std_values,
            "quantized_algorithm": quantized_algorithm,
            "target_platform": target_platform,
        }

    def load_onnx(
        self, model, inputs=None, input_size_list=None, input_initial_val=None, outputs=None
    ):
        self.onnx = Path(model).read_bytes()
        return 0

    def build(self, do_quantization=True, dataset=None, rknn_batch_size=None, auto_hybrid=False):
        self.build_args = {"do_quantization": do_quantization, "dataset": dataset}
        if do_quantization:
            lines = Path(dataset).read_text().split()
            self.dataset = [np.load(line) for line in lines]
        return self.build_ret

    def export_rknn(self, export_path):
        Path(export_path).write_bytes(self.onnx)
        self.exported = export_path
        return 0

    def accuracy_analysis(self, inputs, output_dir="./snapshot", target=None, device_id=None):
        """Writes ``error_analysis.txt`` in the toolkit's layout: one layer, whose
        single-layer cosine falls with ``output_noise``."""
        self.analysed = [np.load(path) for path in inputs]
        single = 0.9995 - self.output_noise / 10
        folder = Path(output_dir)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "error_analysis.txt").write_text(
            "layer_name    simulator_error\n"
            "[Input] input                  1.00000 | 0.00000   1.00000 | 0.00000\n"
            "[Conv] /fake/Conv_output_0     \n"
            f"[Relu] /fake/Relu_output_0     {single:.5f} | 4.20000   {single:.5f} | 4.20000\n"
        )
        return 0

    def init_runtime(
        self,
        target=None,
        device_id=None,
        perf_debug=False,
        eval_mem=False,
        async_mode=False,
        core_mask=NPU_CORE_AUTO,
        fallback_prior_device="cpu",
    ):
        if self.simulator_ret != 0:
            return self.simulator_ret
        self._session = _ort(self.onnx)
        return 0

    def inference(self, inputs, data_format=None, inputs_pass_through=None, get_frame_id=False):
        self.inferences += 1
        outputs = _run_nhwc(self._session, inputs, inputs[0].dtype.name, data_format)
        if not self.output_noise:
            return outputs
        rng = np.random.default_rng(self.inferences)
        return [
            o + rng.normal(0, self.output_noise * np.abs(o).max(), o.shape).astype(np.float32)
            for o in outputs
        ]

    def release(self):
        self.released += 1


def toolkit_class(**behaviour) -> type[FakeRKNN]:
    return type("FakeRKNN", (FakeRKNN,), {"instances": [], **behaviour})


def install(monkeypatch: pytest.MonkeyPatch, package: str, attribute: str, cls: type) -> None:
    """Make ``from <package>.api import <attribute>`` return ``cls``."""
    pkg = types.ModuleType(package)
    api = types.ModuleType(f"{package}.api")
    setattr(api, attribute, cls)
    pkg.api = api  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, package, pkg)
    monkeypatch.setitem(sys.modules, f"{package}.api", api)


def install_lite(monkeypatch: pytest.MonkeyPatch, cls: type) -> None:
    install(monkeypatch, "rknnlite", "RKNNLite", cls)


class FakeToolkitProcess:
    """:class:`~hclt_cli.runtime.toolkit_process.ToolkitProcess` with the fake toolkit
    in this process instead of a worker."""

    version = "2.5.0 (fake)"

    def __init__(self, cls: type) -> None:
        self._cls = cls

    def rknn_class(self) -> type:
        return self._cls

    def __enter__(self) -> FakeToolkitProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def install_toolkit(monkeypatch: pytest.MonkeyPatch, cls: type) -> None:
    """``export-rknn`` and the simulator backend get ``cls`` as their toolkit."""
    monkeypatch.setattr("hclt_cli.cli.models_cmd.start_toolkit", lambda: FakeToolkitProcess(cls))
    monkeypatch.setattr("hclt_cli.runtime.simulator.shared_toolkit", lambda: FakeToolkitProcess(cls))
