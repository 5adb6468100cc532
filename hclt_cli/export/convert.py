"""Convert a detector's networks to ``.rknn`` for the RK3588 and check them.

One ``RKNN`` toolkit object per part (:class:`~hclt_cli.runtime.backends.ModelPart`),
built by :func:`~hclt_cli.runtime.rknn_build.build` and exported, its build recipe
written beside it (so the simulator backend can build the same model); then, when the
toolkit's PC simulator starts, ``init_runtime`` → ``inference`` on sample crops,
compared with onnxruntime on the very same ONNX (:mod:`~hclt_cli.export.compare`), the
toolkit's own per-layer analysis of the worst sample (:mod:`~hclt_cli.export.analysis`),
and ``release``.

* Image parts are built with ``mean 0, std 1``: NanoTrack takes raw pixels, and the
  runtime feeds NHWC ``uint8`` (:mod:`hclt_cli.runtime.rknn`). The check feeds the
  simulator through the same conversion, so it tests the runtime's convention too. The
  toolkit's ``inference`` takes no ``data_type`` (the board's ``RKNNLite`` does): it
  reads the arrays' own dtype.
* The NPU compiler wants fixed shapes. The upstream backbone is fixed at 255; the
  template part gets a copy fixed at 127 in the work folder. The downloaded files are
  never modified.
* ``int8`` applies to the search backbone only, calibrated on crops of the user's own
  frames (:mod:`~hclt_cli.export.samples`); the check then uses other frames of the same
  folder.

Each ``.rknn`` is written beside its final name and moved into place, so a failed build
never leaves a half-written model the runtime could load.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hclt_cli.detectors.base import ModelFiles
from hclt_cli.detectors.nanotrack import crop_blob, model_parts
from hclt_cli.errors import InputError, ModelError, OutputError, first_line
from hclt_cli.export.analysis import Blame, blamed_layer
from hclt_cli.export.compare import ANALYSE_BELOW, Agreement, agreement, cosine, passes
from hclt_cli.export.samples import CropPair, crop_pairs, read_frames, synthetic_frames
from hclt_cli.export.toolkit import ExportError
from hclt_cli.runtime.backends import ModelPart, rknn_precision
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import graph_tensors, load_model, load_with_dynamic_input, make_session
from hclt_cli.runtime.rknn import input_data_type, nhwc_inputs, rknn_file
from hclt_cli.runtime.rknn_build import (
    BuildError,
    BuildRecipe,
    build,
    fixed_source,
    save_calibration,
    sha256_of,
    write_dataset,
    write_recipe,
)

QUANT_ALGORITHMS = ("normal", "mmse")

RKNN_MODELS: dict[str, Callable[[ModelFiles], tuple[ModelPart, ...]]] = {
    "nanotrack_v1": model_parts,
    "nanotrack_v2": model_parts,
    "nanotrack_v3": model_parts,
}
"""The models ``export-rknn`` converts, and how each splits into parts (a model is
added here once its detector asks :func:`~hclt_cli.runtime.backends.open_sessions` for
its sessions)."""

NO_NPU_PATH = {
    "lightfc_w8a8": "rknn-toolkit2 2.5.0 refuses its quantised (QDQ) graph: \"E build: Missing quantization "
    "parameters for /backbone/features/features.1/conv/conv.1/Conv_output_0_quantized, leading to ambiguity\"",
    "lighttrack_m": "rknn-toolkit2 2.5.0 aborts while building its backbones, whose input is uint8 NHWC: "
    "\"E RKNN: Not Support Dtype: 2. please check precision!\" (its head builds)",
    "lightfc_fp32": "its five networks build with rknn-toolkit2 2.5.0 (fp16; simulator cosine >= 0.999998 "
    "against onnxruntime on random inputs), but its detector does not run on the NPU backends yet",
    "vittrack_2023": "its network builds with rknn-toolkit2 2.5.0 (fp16; simulator cosine >= 0.999998 against "
    "onnxruntime on random inputs), but its detector does not run on the NPU backends yet",
    "fear_xs": "its two networks build with rknn-toolkit2 2.5.0 (fp16; simulator cosine >= 0.999999 against "
    "onnxruntime on random inputs), but its detector does not run on the NPU backends yet",
}
"""Why each other model has no ``.rknn`` builds: the toolkit's own words where it refuses
the model, as measured with the pinned toolkit."""

Feed = dict[str, np.ndarray]


@dataclass(frozen=True)
class ExportOptions:
    """What ``export-rknn`` was asked for.

    ``calibration``: a folder of the user's frames; required for ``int8``, and when
    given also the source of the check crops. ``quant_algorithm``: the toolkit's
    quantiser (``mmse`` takes minutes to build where ``normal`` takes seconds).
    ``frames``: most frames read from the folder.
    """

    int8: bool = False
    calibration: Path | None = None
    quant_algorithm: str = "mmse"
    check: bool = True
    frames: int = 60
    crops_per_frame: int = 2

    def __post_init__(self) -> None:
        if self.int8 and self.calibration is None:
            raise InputError("--int8 needs --calibration DIR: a folder of your own frames")
        if self.quant_algorithm not in QUANT_ALGORITHMS:
            raise InputError(f"quantisation algorithm must be one of {', '.join(QUANT_ALGORITHMS)}")


@dataclass(frozen=True)
class Check:
    """The simulator check of one part: agreements, or why it did not run."""

    samples: str
    """Where the sample inputs came from, as the report says it."""
    agreements: tuple[Agreement, ...] = ()
    skipped: str | None = None
    blamed: Blame | None = None
    """The layer the toolkit's accuracy analysis blames, on the worst sample."""


@dataclass(frozen=True)
class PartExport:
    part: ModelPart
    precision: str
    path: Path
    size: int
    check: Check | None
    """None when the check was not asked for."""

    @property
    def passed(self) -> bool | None:
        """Whether the check passed; None when it did not run."""
        if self.check is None or self.check.skipped is not None:
            return None
        return passes(self.check.agreements, self.precision)


def parts_of(name: str) -> Callable[[ModelFiles], tuple[ModelPart, ...]]:
    """How manifest model ``name`` splits into parts; a model without an NPU path is a
    user error, raised before any file is read or any toolkit imported."""
    if name not in RKNN_MODELS:
        raise ModelError(f"export-rknn converts {', '.join(RKNN_MODELS)}, not {name}: {npu_status(name)}")
    return RKNN_MODELS[name]


def npu_status(name: str) -> str:
    """``converts`` for a model ``export-rknn`` converts, else why it does not."""
    if name in RKNN_MODELS:
        return "converts"
    return NO_NPU_PATH.get(name, "it has no NPU path")


def export_parts(
    parts: Sequence[ModelPart], rknn_class: Any, options: ExportOptions, workdir: Path, toolkit_version: str
) -> list[PartExport]:
    """Convert every part (in order), writing ``<model dir>/rknn/<stem>.<precision>.rknn``
    and its build recipe.

    ``rknn_class`` makes ``rknn.api.RKNN`` objects (in the toolkit's worker; a stand-in
    with its methods in tests); ``workdir`` holds the fixed-size ONNX copies, the
    calibration dataset and the toolkit's analyses; ``toolkit_version`` goes into the
    recipes.
    """
    workdir.mkdir(parents=True, exist_ok=True)
    calib_frames, check_frames, samples_from = _frames(options)
    check_pairs = crop_pairs(check_frames, options.crops_per_frame, seed=11)
    samples = _sample_feeds(parts, check_pairs) if options.check else {}
    results = []
    for part in parts:
        precision = rknn_precision(part.role, options.int8)
        image_input = part.image.name if part.image else None
        image_side = part.image.side if part.image else None
        source = fixed_source(part.onnx, image_input, image_side, workdir)
        calibration = (
            [crop_blob(getattr(pair, part.role)) for pair in crop_pairs(calib_frames, options.crops_per_frame, seed=5)]
            if precision == "int8"
            else []
        )
        recipe = BuildRecipe(
            source=part.onnx.name,
            source_sha256=sha256_of(part.onnx),
            image_input=image_input,
            image_side=image_side,
            quantize=precision == "int8",
            quant_algorithm=options.quant_algorithm,
            toolkit=toolkit_version,
        )
        out = rknn_file(part.onnx, part.rknn_stem, precision)
        check = _convert(
            rknn_class,
            part,
            source,
            out,
            recipe,
            calibration,
            workdir,
            samples.get(part.role),
            f"{len(check_pairs)} {samples_from}",
        )
        results.append(PartExport(part, precision, out, out.stat().st_size, check))
    return results


def _frames(options: ExportOptions) -> tuple[list[np.ndarray], list[np.ndarray], str]:
    """``(calibration frames, check frames, what the check samples are)``.

    With the user's frames, every fourth is held out for the check, so int8 builds are
    judged on frames they were not calibrated on; without them, seeded synthetic scenes.
    """
    if options.calibration is None:
        return [], synthetic_frames(4, seed=7), "synthetic crops"
    frames = read_frames(options.calibration, options.frames)
    calibration = [f for i, f in enumerate(frames) if i % 4] or frames
    return calibration, frames[::4], f"crops of frames in {options.calibration}"


def _sample_feeds(parts: Sequence[ModelPart], pairs: list[CropPair]) -> dict[str, list[Feed]]:
    """ONNX-layout inputs per role: image parts get their crops, feature parts the
    onnxruntime outputs of the image parts before them (the ModelPart convention)."""
    feeds: dict[str, list[Feed]] = {}
    features: list[list[np.ndarray]] = []
    for part in parts:
        if part.image is not None:
            crops = [getattr(pair, part.role) for pair in pairs]
            feeds[part.role] = [{part.image.name: crop_blob(crop)} for crop in crops]
            backbone = load_with_dynamic_input(part.onnx, part.image.name)
            session = make_session(backbone, RuntimeConfig(intra_op_threads=1))
            features.append([session.run(None, feed)[0] for feed in feeds[part.role]])
        else:
            inputs, _ = graph_tensors(load_model(part.onnx))
            names = [info.name for info in inputs]
            samples = zip(*features[: len(names)], strict=True)
            feeds[part.role] = [dict(zip(names, sample, strict=True)) for sample in samples]
    return feeds


def _convert(
    rknn_class: Any,
    part: ModelPart,
    source: Path,
    out: Path,
    recipe: BuildRecipe,
    calibration: list[np.ndarray],
    workdir: Path,
    samples: list[Feed] | None,
    samples_from: str,
) -> Check | None:
    rknn = rknn_class(verbose=False)
    try:
        dataset = write_dataset(calibration, workdir / f"dataset_{part.rknn_stem}") if recipe.quantize else None
        try:
            build(rknn, source, recipe, dataset)
        except BuildError as err:
            raise ExportError(f"cannot make {out.name}: {err}") from None
        _export(rknn, out)
        if recipe.quantize:
            recipe = replace(recipe, calibration=save_calibration(out, calibration))
        write_recipe(out, recipe)
        if samples is None:
            return None
        return _check(rknn, part, source, samples, samples_from, workdir / f"analysis_{part.rknn_stem}")
    finally:
        rknn.release()


def _export(rknn: Any, out: Path) -> None:
    part_file = out.with_name(out.name + ".part")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        ret = rknn.export_rknn(str(part_file))
        if ret != 0:
            raise ExportError(f"rknn-toolkit2 failed to write {out.name}: export_rknn returned {ret}")
        os.replace(part_file, out)
    except OSError as err:
        raise OutputError(
            f"cannot write {out}: {err.strerror or err}; copy the model to a writable "
            "--model-dir, or `hclt models pull` it into the cache"
        ) from None


def _check(
    rknn: Any, part: ModelPart, source: Path, samples: list[Feed], samples_from: str, analysis: Path
) -> Check:
    """Run ``samples`` through the simulator and through onnxruntime on ``source``, and,
    where they part (:data:`~hclt_cli.export.compare.ANALYSE_BELOW`), the toolkit's
    analysis on the sample whose first output agrees least."""
    try:
        ret = rknn.init_runtime()
    except Exception as err:  # noqa: BLE001 - the toolkit raises bare RuntimeErrors (no adb...)
        return Check(samples_from, skipped=f"the simulator did not start ({first_line(err)})")
    if ret != 0:
        return Check(
            samples_from, skipped=f"the simulator did not start (init_runtime returned {ret})"
        )
    inputs, outputs = graph_tensors(load_model(source))
    image_inputs = frozenset([part.image.name]) if part.image else frozenset()
    data_type = input_data_type(inputs, image_inputs)
    reference = make_session(source, RuntimeConfig(intra_op_threads=1))
    ref_outputs, got_outputs = [], []
    for feed in samples:
        ref_outputs.append(reference.run(None, feed))
        got = rknn.inference(inputs=nhwc_inputs(feed, inputs, data_type), data_format="nhwc")
        if got is None or len(got) != len(outputs):
            raise ExportError(
                f"the simulator gave no usable outputs for {source.name} ({part.role})"
            )
        got_outputs.append([np.asarray(o, np.float32) for o in got])
    try:
        agreements = tuple(
            agreement(info.name, [r[i] for r in ref_outputs], [g[i] for g in got_outputs])
            for i, info in enumerate(outputs)
        )
    except ValueError as err:
        raise ExportError(f"{part.rknn_stem}: {err}") from None
    if min(a.cosine_min for a in agreements) >= ANALYSE_BELOW:
        return Check(samples_from, agreements)
    worst = int(np.argmin([cosine(r[0], g[0]) for r, g in zip(ref_outputs, got_outputs, strict=True)]))
    blamed = blamed_layer(rknn, samples[worst], [info.name for info in inputs], analysis)
    return Check(samples_from, agreements, blamed=blamed)
