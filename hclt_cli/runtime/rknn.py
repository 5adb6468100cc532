"""Sessions on the RK3588 NPU through ``rknnlite.api.RKNNLite`` (``rknn-toolkit-lite2``).

``rknn-toolkit-lite2`` exists only for aarch64 Linux, so it is imported when the
``rknn`` backend is asked for and never before: hclt must install and import on every
PC. Without it, asking for the backend is one :class:`~hclt_cli.errors.ConfigError` line
naming the wheel.

Layout and dtype at the NPU edge. Detectors feed the ONNX layout (NCHW ``float32``).
The ``.rknn`` files of ``hclt models export-rknn`` were built with ``mean 0, std 1``
(NanoTrack takes raw 0–255 BGR pixels), and their native input layout is NHWC, so:

* an **image** input (named by the part, see :class:`~hclt_cli.runtime.backends.ModelPart`)
  is transposed to NHWC and sent as ``uint8``. The values must be whole pixel values
  0–255 — they are: the crops are ``uint8`` images cast to float — so the cast is
  exact, and the NPU receives a quarter of the bytes float32 would take;
* a **feature** input (the head's template and search features) is transposed to NHWC
  and sent as ``float32``; the runtime converts it to the model's fp16 or int8.

This is the layout the public RK3588 NanoTrack code feeds (Try2ChangeX's tracker sends
every input NHWC), and it works on every lite2 version, including those before 1.6
that had no ``nchw`` option. Outputs come back NCHW ``float32``, as the ONNX declares
them; one of another shape is reported rather than silently reinterpreted.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hclt_cli.errors import ConfigError, HcltError, ModelCorruptError
from hclt_cli.runtime.session import TensorInfo

LITE_WHEEL_HINT = (
    "the rknn backend needs the rknn-toolkit-lite2 wheel (aarch64 Linux, Python 3.7–3.12: "
    "`pip install rknn-toolkit-lite2`) and Rockchip's librknnrt.so in /usr/lib"
)


class NpuError(HcltError):
    """The NPU runtime refused to start a model or failed a run (a driver, runtime
    library or device-node problem on the board, not a bug in hclt)."""


def rknnlite_class() -> Any:
    """``RKNNLite``, imported now; its absence is a one-line :class:`ConfigError`."""
    try:
        from rknnlite.api import RKNNLite
    except ImportError as err:
        raise ConfigError(f"{LITE_WHEEL_HINT} ({err})") from None
    return RKNNLite


def core_mask(lite_class: Any, core: str) -> int:
    """The mask of RKNNLite's ``NPU_CORE_<core>`` constant (``"1"`` → ``NPU_CORE_1``,
    ``"auto"`` → ``NPU_CORE_AUTO``), read from the class so it is the installed
    runtime's own value."""
    return int(getattr(lite_class, f"NPU_CORE_{core.upper()}"))


def rknn_file(onnx: Path, stem: str, precision: str) -> Path:
    """Where the ``.rknn`` converted from ``onnx`` lives: ``<model dir>/rknn/
    <stem>.<precision>.rknn``, next to the ONNX it came from, so a model folder carries
    its NPU builds and a different model folder cannot pick them up by mistake."""
    return onnx.parent / "rknn" / f"{stem}.{precision}.rknn"


class RknnSession:
    """One ``.rknn`` model on the NPU, as a :class:`~hclt_cli.runtime.session.Session`.

    ``inputs`` and ``outputs`` are the ONNX graph's tensors at the size the model was
    built for; ``image_inputs`` names the inputs that carry pixels (see the module
    docstring). The NPU context is released by :meth:`close`, or when the session is
    garbage-collected. One RKNN context must not run from two threads at once (the
    recovery worker and the targets of a multi-target run share the session), so its
    runs take turns under a lock.
    """

    def __init__(
        self,
        path: Path,
        inputs: tuple[TensorInfo, ...],
        outputs: tuple[TensorInfo, ...],
        *,
        image_inputs: frozenset[str],
        core_mask: int,
        lite_class: Any,
    ) -> None:
        self._data_type = input_data_type(inputs, image_inputs)
        self._path = path
        self._inputs = inputs
        self._outputs = outputs
        lite = lite_class(verbose=False)
        ret = lite.load_rknn(str(path))
        if ret != 0:
            lite.release()
            raise ModelCorruptError(
                f"{path}: RKNNLite cannot load it (load_rknn returned {ret}); {_reconvert(path)}"
            )
        ret = lite.init_runtime(core_mask=core_mask)
        if ret != 0:
            lite.release()
            raise NpuError(
                f"{path}: the NPU runtime did not start (init_runtime returned {ret}, core "
                f"mask {core_mask}); check /usr/lib/librknnrt.so and /dev/dri/renderD129"
            )
        self._lite = lite
        self._lock = threading.Lock()
        self._release = weakref.finalize(self, lite.release)

    @property
    def inputs(self) -> tuple[TensorInfo, ...]:
        return self._inputs

    @property
    def outputs(self) -> tuple[TensorInfo, ...]:
        return self._outputs

    def run(self, feeds: Mapping[str, np.ndarray]) -> list[np.ndarray]:
        if not self._release.alive:
            raise RuntimeError(f"{self._path}: session used after close()")
        arrays = nhwc_inputs(feeds, self._inputs, self._data_type)
        with self._lock:
            result = self._lite.inference(inputs=arrays, data_type=self._data_type, data_format="nhwc")
        if result is None:
            raise NpuError(f"{self._path}: RKNNLite inference failed (returned None)")
        if len(result) != len(self._outputs):
            raise NpuError(
                f"{self._path}: the model gave {len(result)} outputs, its ONNX declares "
                f"{len(self._outputs)}; {_reconvert(self._path)}"
            )
        return [
            self._checked(np.asarray(out, np.float32), info)
            for out, info in zip(result, self._outputs, strict=True)
        ]

    def sdk_version(self) -> str:
        """RKNNLite's ``get_sdk_version()``: the librknnrt and driver versions a board
        report must record (only an initialised runtime can tell them)."""
        return str(self._lite.get_sdk_version()).strip()

    def close(self) -> None:
        self._release()

    def _checked(self, out: np.ndarray, info: TensorInfo) -> np.ndarray:
        expected = tuple(d if isinstance(d, int) else None for d in info.shape)
        if len(out.shape) != len(expected) or any(
            e is not None and e != got for e, got in zip(expected, out.shape, strict=True)
        ):
            raise NpuError(
                f"{self._path}: output {info.name!r} has shape {tuple(out.shape)}, expected "
                f"{info.shape}; {_reconvert(self._path)}"
            )
        return out


def input_data_type(inputs: tuple[TensorInfo, ...], image_inputs: frozenset[str]) -> str:
    """``uint8`` for a model fed pixels, ``float32`` for one fed features.

    lite2's ``inference`` takes one ``data_type`` per call, so a model must not mix the
    two (none of the Siamese networks does)."""
    kinds = {info.name in image_inputs for info in inputs}
    if len(kinds) != 1:
        raise ValueError("an RKNN model's inputs must be all images or all features")
    return "uint8" if kinds == {True} else "float32"


def nhwc_inputs(
    feeds: Mapping[str, np.ndarray], inputs: tuple[TensorInfo, ...], data_type: str
) -> list[np.ndarray]:
    """``feeds`` (ONNX layout) as the list ``inference`` takes: in graph order, NHWC,
    cast to ``data_type`` (exact for the whole-number pixels of a crop)."""
    dtype = np.dtype(data_type)
    return [to_nhwc(feeds[info.name]).astype(dtype, copy=False) for info in inputs]


def to_nhwc(array: np.ndarray) -> np.ndarray:
    """A C-contiguous NHWC copy of a 4-D NCHW array; other ranks pass unchanged."""
    if array.ndim != 4:
        return array
    return np.ascontiguousarray(array.transpose(0, 2, 3, 1))


def _reconvert(path: Path) -> str:
    """The remedy for a ``.rknn`` that does not fit its ONNX: build it again."""
    return f"convert it again with `hclt models export-rknn {path.parent.parent.name}`"
