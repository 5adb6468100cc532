"""The ``rknn-sim`` backend: the board's models in ``rknn-toolkit2``'s PC simulator.

:class:`SimulatorLite` has the interface of the board runtime's ``RKNNLite``, so the
``rknn`` backend's own session (:class:`~hclt_cli.runtime.rknn.RknnSession`) runs on it
unchanged: the same NHWC ``uint8`` images, NHWC ``float32`` features, output checks and
release. What differs is underneath. The simulator cannot run a ``.rknn`` read from
disk, so "loading" a file builds its model again in the toolkit's worker
(:func:`~hclt_cli.runtime.toolkit_process.shared_toolkit`) from the recipe
``export-rknn`` wrote beside it (:mod:`~hclt_cli.runtime.rknn_build`): the same ONNX,
checked by sha256, the same fixed input size, quantiser and, for int8, the same
calibration crops. Builds are kept for the life of the process, so an evaluation
builds each network once however many sequences it runs (an int8 build with the
``mmse`` quantiser takes minutes).

NPU cores mean nothing in the simulator; the constants are the toolkit's, so the
profile's core choices still resolve as they would on the board.
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path
from typing import Any

from hclt_cli.errors import ModelCorruptError
from hclt_cli.runtime.rknn_build import (
    BuildRecipe,
    build,
    fixed_source,
    load_calibration,
    read_recipe,
    sha256_of,
    write_dataset,
)
from hclt_cli.runtime.toolkit_process import RemoteRKNN, shared_toolkit

_built: dict[tuple[str, str], RemoteRKNN] = {}
_build_lock = threading.Lock()


class SimulatorLite:
    """``RKNNLite`` on the simulator (see the module docstring)."""

    NPU_CORE_AUTO = 0x0
    NPU_CORE_0 = 0x1
    NPU_CORE_1 = 0x2
    NPU_CORE_2 = 0x4
    NPU_CORE_0_1 = 0x3
    NPU_CORE_0_1_2 = 0x7
    NPU_CORE_ALL = 0xFFFF

    def __init__(self, verbose: bool = False) -> None:
        self._model: RemoteRKNN | None = None

    def load_rknn(self, path: str) -> int:
        self._model = simulated_model(Path(path))
        return 0

    def init_runtime(self, core_mask: int = NPU_CORE_AUTO) -> int:
        return 0

    def inference(self, inputs: list[Any], data_type: str | None = None, data_format: str | None = None) -> Any:
        assert self._model is not None
        return self._model.inference(inputs=inputs, data_format=data_format)

    def get_sdk_version(self) -> str:
        return f"rknn-toolkit2 {shared_toolkit().version} simulator (no board)"

    def release(self) -> None:
        """Nothing to give back: the build stays in the worker for the next session."""


def simulated_model(rknn: Path) -> RemoteRKNN:
    """The simulator's model of ``rknn``, built on first use and then reused."""
    recipe = read_recipe(rknn)
    key = (str(rknn.resolve()), repr(recipe))
    with _build_lock:
        model = _built.get(key)
        if model is None:
            model = _build(rknn, recipe)
            _built[key] = model
        return model


def _build(rknn: Path, recipe: BuildRecipe) -> RemoteRKNN:
    source = rknn.parent.parent / recipe.source
    if not source.is_file() or sha256_of(source) != recipe.source_sha256:
        raise ModelCorruptError(f"{rknn} was built from another {recipe.source} than the one in "
                                f"{source.parent}; convert it again with `hclt models export-rknn "
                                f"{source.parent.name}`")
    toolkit = shared_toolkit()
    model = toolkit.rknn_class()(verbose=False)
    with tempfile.TemporaryDirectory(prefix="hclt-rknn-sim-") as folder:
        work = Path(folder)
        source = fixed_source(source, recipe.image_input, recipe.image_side, work)
        dataset = write_dataset(load_calibration(rknn, recipe), work / "dataset") if recipe.quantize else None
        build(model, source, recipe, dataset)
        model.init_runtime()
    return model

