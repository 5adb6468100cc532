"""How one network's ``.rknn`` is built, and the record of it kept beside the file.

``rknn-toolkit2``'s PC simulator runs only a model built in the same session
(``load_onnx`` → ``build``), never a ``.rknn`` read back from disk. So that the
simulator backend runs the model the board gets, ``hclt models export-rknn`` writes
next to each ``<stem>.<precision>.rknn`` its :class:`BuildRecipe`
(``<file>.rknn.json``: the source ONNX and its sha256, the input size, the quantiser,
the toolkit's version) and, for an int8 build, the calibration crops themselves
(``<stem>.int8.calibration.npz``); :func:`build` is the one sequence of toolkit calls
both the export and the simulator make from them.

Calibration samples are whole pixel values in the ONNX layout (NCHW, batch of 1), as
the toolkit's dataset list takes them for an ONNX model (it refuses NHWC ``.npy``); they
are stored as ``uint8`` and written out as ``float32`` ``.npy`` files for the toolkit.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from hclt_cli.errors import HcltError, ModelMissingError
from hclt_cli.runtime.onnx import graph_tensors, load_model, load_with_fixed_input

TARGET_PLATFORM = "rk3588"


class BuildError(HcltError):
    """The toolkit refused a step of a build (``ret`` non-zero or an exception)."""


@dataclass(frozen=True)
class BuildRecipe:
    """What a ``.rknn`` was built from, as the file beside it records it.

    ``source``: the ONNX's file name in the model folder (the ``.rknn`` lives in its
    ``rknn/`` sub-folder); ``image_input``, ``image_side``: the input that takes pixels
    and the side it is fixed at (None for a part fed features); ``calibration``: the
    file of calibration crops beside the ``.rknn``, None for a float build.
    """

    source: str
    source_sha256: str
    image_input: str | None
    image_side: int | None
    quantize: bool
    quant_algorithm: str
    toolkit: str
    calibration: str | None = None


def recipe_path(rknn: Path) -> Path:
    return rknn.with_name(rknn.name + ".json")


def calibration_path(rknn: Path) -> Path:
    """``backbone_255.int8.rknn`` → ``backbone_255.int8.calibration.npz``."""
    return rknn.with_name(rknn.stem + ".calibration.npz")


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_recipe(rknn: Path, recipe: BuildRecipe) -> None:
    """Write the recipe beside ``rknn`` (atomically: a half-written one never loads)."""
    path = recipe_path(rknn)
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(asdict(recipe), indent=2) + "\n")
    os.replace(part, path)


def read_recipe(rknn: Path) -> BuildRecipe:
    """The recipe of ``rknn``; a missing or unreadable one names the export command."""
    path = recipe_path(rknn)
    remedy = f"convert it with `hclt models export-rknn {rknn.parent.parent.name}`"
    if not path.is_file():
        raise ModelMissingError(f"{path} not found: the simulator builds the model from it; {remedy}")
    try:
        return BuildRecipe(**json.loads(path.read_text()))
    except (ValueError, TypeError) as err:
        raise ModelMissingError(f"{path} is not a build recipe ({err}); {remedy}") from None


def save_calibration(rknn: Path, samples: list[np.ndarray]) -> str:
    """Store the calibration samples beside ``rknn``; the file's name for the recipe."""
    pixels = np.concatenate(samples).astype(np.uint8)
    if not np.array_equal(pixels, np.concatenate(samples)):
        raise ValueError("calibration samples must be whole pixel values 0-255")
    path = calibration_path(rknn)
    part = path.with_name(path.stem + ".part.npz")
    np.savez_compressed(part, samples=pixels)
    os.replace(part, path)
    return path.name


def load_calibration(rknn: Path, recipe: BuildRecipe) -> list[np.ndarray]:
    """The samples :func:`save_calibration` stored for ``rknn``, one batch of 1 each."""
    assert recipe.calibration is not None
    path = rknn.with_name(recipe.calibration)
    if not path.is_file():
        raise ModelMissingError(f"{path} not found: an int8 build is simulated from its calibration crops; "
                                f"convert it again with `hclt models export-rknn {rknn.parent.parent.name} --int8`")
    with np.load(path) as stored:
        pixels = stored["samples"]
    return [pixels[i : i + 1].astype(np.float32) for i in range(len(pixels))]


def write_dataset(samples: list[np.ndarray], folder: Path) -> Path:
    """The toolkit's calibration list in ``folder``: one ``.npy`` path per line."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = []
    for index, sample in enumerate(samples):
        path = folder / f"{index:04d}.npy"
        np.save(path, sample.astype(np.float32))
        lines.append(str(path))
    listing = folder / "dataset.txt"
    listing.write_text("\n".join(lines) + "\n")
    return listing


def fixed_source(onnx_path: Path, image_input: str | None, side: int | None, folder: Path) -> Path:
    """The ONNX to build: ``onnx_path`` itself when it has no image input or its image
    input already has ``side``, else a copy fixed at that size in ``folder`` (the NPU
    compiler wants fixed shapes; downloaded files are never modified)."""
    if image_input is None or side is None:
        return onnx_path
    inputs, _ = graph_tensors(load_model(onnx_path))
    shape = next(info.shape for info in inputs if info.name == image_input)
    if tuple(shape[2:]) == (side, side):
        return onnx_path
    path = folder / f"{onnx_path.stem}_{side}.onnx"
    onnx.save(load_with_fixed_input(onnx_path, image_input, side), path)
    return path


def build(rknn: Any, source: Path, recipe: BuildRecipe, dataset: Path | None) -> None:
    """``config`` → ``load_onnx`` → ``build`` on the toolkit object ``rknn``.

    Image parts are built with mean 0 and std 1 (the networks take raw pixels) and fed
    NHWC ``uint8`` at run time; feature parts keep the toolkit's defaults.
    """
    if recipe.image_side is not None:
        rknn.config(mean_values=[[0, 0, 0]], std_values=[[1, 1, 1]],
                    quantized_algorithm=recipe.quant_algorithm, target_platform=TARGET_PLATFORM)
    else:
        rknn.config(target_platform=TARGET_PLATFORM)
    _step(source, "load_onnx", lambda: rknn.load_onnx(model=str(source)))
    _step(source, "build", lambda: rknn.build(do_quantization=recipe.quantize,
                                               dataset=str(dataset) if recipe.quantize else None))


def _step(source: Path, name: str, call: Any) -> None:
    try:
        ret = call()
    except HcltError as err:
        raise BuildError(f"rknn-toolkit2 cannot build {source.name}: {name} failed: {err}") from None
    if ret != 0:
        raise BuildError(f"rknn-toolkit2 cannot build {source.name}: {name} returned {ret}")
