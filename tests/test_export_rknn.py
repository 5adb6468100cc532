"""``hclt models export-rknn``: the missing-toolkit messages as a user sees them, and the
conversion and check flow against a fake ``rknn.api.RKNN`` (tests/rknn_fakes.py) whose
"compiled" models are the ONNX graphs it was given, run by onnxruntime.

These pin what hclt asks the toolkit for and what it does with the answers, in
milliseconds; tests/test_rknn_toolkit.py converts with the real toolkit and runs its
simulator.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import hclt_process
import numpy as np
import onnx
import pytest
import rknn_fakes

from hclt_cli.cli import main
from hclt_cli.detectors.base import get_spec
from hclt_cli.detectors.nanotrack import model_parts
from hclt_cli.errors import InputError
from hclt_cli.export.convert import ExportOptions, export_parts
from hclt_cli.export.toolkit import ExportError, start_toolkit
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.rknn_build import read_recipe
from hclt_cli.runtime.toolkit_process import ToolkitMissingError

FAKE_VERSION = rknn_fakes.FakeToolkitProcess.version


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def models(model_dir: Path, tmp_path: Path) -> Path:
    """A writable model dir holding a copy of nanotrack_v2's upstream files."""
    root = tmp_path / "models"
    (root / "nanotrack_v2").mkdir(parents=True)
    for name in ("backbone.onnx", "head.onnx"):
        shutil.copyfile(model_dir / "nanotrack_v2" / name, root / "nanotrack_v2" / name)
    return root


@pytest.fixture
def files(models: Path) -> dict[str, Path]:
    folder = models / "nanotrack_v2"
    return {"backbone": folder / "backbone.onnx", "head": folder / "head.onnx"}


@pytest.fixture
def frames_dir(data_root: Path, tmp_path: Path) -> Path:
    """Eight real frames (DragonBaby), one in a sub-folder, plus a non-image file."""
    folder = tmp_path / "frames"
    (folder / "more").mkdir(parents=True)
    source = data_root / "otb" / "DragonBaby" / "img"
    for n in range(1, 9):
        dest = folder / ("more" if n == 8 else "") / f"{n:04d}.jpg"
        shutil.copyfile(source / f"{n:04d}.jpg", dest)
    (folder / "notes.txt").write_text("not a frame")
    return folder


def hclt_subprocess(*args: str, model_dir: Path) -> subprocess.CompletedProcess[str]:
    env = {"HCLT_MODEL_DIR": str(model_dir), "HCLT_CACHE_DIR": str(model_dir / ".cache")}
    return hclt_process.hclt_here("models", *args, env=env, clean=True)


def test_without_the_toolkit_the_command_says_how_to_get_it(models: Path):
    result = hclt_subprocess("export-rknn", "nanotrack_v2", model_dir=models)
    assert result.returncode == 2
    assert result.returncode == 2
    assert result.stderr.startswith("hclt: error: ") and result.stderr.count("\n") == 1, (
        result.stderr
    )
    assert "Traceback" not in result.stderr and result.stdout == ""
    for fragment in (
        "rknn-toolkit2 is not installed here and HCLT_RKNN_TOOLKIT is not set",
        "python -m hclt_cli.runtime.toolkit_env DIR",
        "set HCLT_RKNN_TOOLKIT=DIR",
    ):
        assert fragment in result.stderr
    assert not (models / "nanotrack_v2" / "rknn").exists()


def test_a_toolkit_that_cannot_import_torch_is_reported_as_such(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """The worker really starts (in an "environment" whose rknn.api fails to import torch,
    as an install without torch does) and its import error becomes the one line."""
    site = tmp_path / "site" / "rknn"
    site.mkdir(parents=True)
    (site / "__init__.py").write_text("")
    (site / "api.py").write_text("raise ModuleNotFoundError(\"No module named 'torch'\", name='torch')\n")
    venv = tmp_path / "toolkit-env"
    (venv / "bin").mkdir(parents=True)
    python = venv / "bin" / "python"
    python.write_text(f"#!/bin/sh\nPYTHONPATH={site.parent} exec {sys.executable} \"$@\"\n")
    python.chmod(0o755)
    monkeypatch.setenv("HCLT_RKNN_TOOLKIT", str(venv))
    with pytest.raises(ToolkitMissingError) as err:
        start_toolkit()
    message = str(err.value)
    assert message.startswith(f"rknn-toolkit2 does not start with {python} (")
    assert "ModuleNotFoundError: No module named 'torch'" in message and "\n" not in message


def test_a_toolkit_path_that_is_not_an_environment_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("HCLT_RKNN_TOOLKIT", str(tmp_path / "nowhere"))
    with pytest.raises(ToolkitMissingError, match="is neither a virtualenv nor a Python"):
        start_toolkit()
    not_a_program = tmp_path / "python"
    not_a_program.write_text("")
    monkeypatch.setenv("HCLT_RKNN_TOOLKIT", str(not_a_program))
    with pytest.raises(ToolkitMissingError, match="cannot start .*python: Permission denied"):
        start_toolkit()


def test_fp16_export_writes_three_builds_and_checks_them(files: dict[str, Path], tmp_path: Path):
    toolkit = rknn_fakes.toolkit_class()
    before = {role: sha256(path) for role, path in files.items()}
    results = export_parts(model_parts(files), toolkit, ExportOptions(), tmp_path / "work", FAKE_VERSION)
    rknn_dir = files["backbone"].parent / "rknn"
    assert sorted(p.name for p in rknn_dir.iterdir()) == [
        "backbone_127.fp16.rknn",
        "backbone_127.fp16.rknn.json",
        "backbone_255.fp16.rknn",
        "backbone_255.fp16.rknn.json",
        "head.fp16.rknn",
        "head.fp16.rknn.json",
    ]  # and no .part left over
    template_recipe = read_recipe(rknn_dir / "backbone_127.fp16.rknn")
    assert (template_recipe.source, template_recipe.image_input, template_recipe.image_side) == (
        "backbone.onnx", "input", 127)
    assert template_recipe.source_sha256 == before["backbone"] and template_recipe.toolkit == FAKE_VERSION
    assert not template_recipe.quantize and template_recipe.calibration is None
    head_recipe = read_recipe(rknn_dir / "head.fp16.rknn")
    assert (head_recipe.source, head_recipe.image_input, head_recipe.image_side) == ("head.onnx", None, None)
    assert [(r.part.role, r.precision, r.path.name) for r in results] == [
        ("template", "fp16", "backbone_127.fp16.rknn"),
        ("search", "fp16", "backbone_255.fp16.rknn"),
        ("head", "fp16", "head.fp16.rknn"),
    ]
    assert {role: sha256(path) for role, path in files.items()} == before  # upstream untouched

    template, search, head = toolkit.instances
    for image_part in (template, search):
        assert image_part.config_args == {
            "mean_values": [[0, 0, 0]],
            "std_values": [[1, 1, 1]],
            "quantized_algorithm": "mmse",
            "target_platform": "rk3588",
        }
        assert image_part.build_args == {"do_quantization": False, "dataset": None}
    assert (
        head.config_args["target_platform"] == "rk3588" and head.config_args["mean_values"] is None
    )
    fixed = onnx.load_from_string(template.onnx)
    assert [d.dim_value for d in fixed.graph.input[0].type.tensor_type.shape.dim] == [
        1,
        3,
        127,
        127,
    ]
    assert [d.dim_value for d in fixed.graph.output[0].type.tensor_type.shape.dim] == [1, 48, 8, 8]
    assert search.onnx == files["backbone"].read_bytes()  # already fixed at 255: converted as is
    assert all(t.released == 1 for t in toolkit.instances)

    for result in results:
        assert result.passed is True and result.size == result.path.stat().st_size > 0
        assert result.check.samples == "8 synthetic crops"
        for agreement in result.check.agreements:
            assert agreement.samples == 8
            assert agreement.cosine_min > 0.999999 and agreement.max_abs_diff < 1e-3
    assert [a.output for a in results[2].check.agreements] == ["output1", "output2"]
    assert search.inferences == 8
    # builds that agree this well are not sent to the toolkit's (slow) analysis
    assert all(t.analysed is None for t in toolkit.instances)
    assert all(r.check.blamed is None for r in results)


def test_exported_builds_run_the_detector_like_onnxruntime(
    files: dict[str, Path], tmp_path: Path, frames_dir: Path, monkeypatch: pytest.MonkeyPatch
):
    """Conversion → board runtime, end to end through the fakes."""
    export_parts(
        model_parts(files), rknn_fakes.toolkit_class(), ExportOptions(check=False), tmp_path / "w", FAKE_VERSION
    )
    rknn_fakes.install_lite(monkeypatch, rknn_fakes.lite_class())
    frame = cv2.imread(str(frames_dir / "0001.jpg"))
    box = Box(160, 83, 56, 65)
    spec = get_spec("nanotrack-v2")
    detectors = [
        spec.build(files, RuntimeConfig(backend=b, intra_op_threads=1))
        for b in ("onnxruntime", "rknn")
    ]
    moved = np.roll(frame, (9, -7), axis=(0, 1))
    boxes = []
    for detector in detectors:
        detector.init(frame, box)
        boxes.append(detector.detect(moved, box.center, box.size).box.as_tuple())
    assert np.allclose(boxes[0], boxes[1], atol=1e-3)


def test_int8_quantises_only_the_search_backbone_on_crops_of_the_users_frames(
    files: dict[str, Path], tmp_path: Path, frames_dir: Path
):
    toolkit = rknn_fakes.toolkit_class()
    options = ExportOptions(int8=True, calibration=frames_dir, quant_algorithm="normal")
    results = export_parts(model_parts(files), toolkit, options, tmp_path / "work", FAKE_VERSION)
    assert [r.path.name for r in results] == [
        "backbone_127.fp16.rknn",
        "backbone_255.int8.rknn",
        "head.fp16.rknn",
    ]
    template, search, head = toolkit.instances
    assert (
        template.build_args["do_quantization"] is False
        and head.build_args["do_quantization"] is False
    )
    assert (
        search.build_args["do_quantization"] is True
        and search.config_args["quantized_algorithm"] == "normal"
    )
    # 8 frames: every 4th (2) is kept for the check, the other 6 give 2 crops each
    assert len(search.dataset) == 12
    for blob in search.dataset:
        assert blob.shape == (1, 3, 255, 255) and blob.dtype == np.float32
        assert np.array_equal(blob, np.round(blob)) and 0 <= blob.min() and blob.max() <= 255
    assert len({blob.tobytes() for blob in search.dataset}) == 12
    assert results[1].check.samples == f"4 crops of frames in {frames_dir}"
    assert search.inferences == 4
    # the crops it was calibrated on are kept beside the build, for the simulator
    recipe = read_recipe(results[1].path)
    assert recipe.quantize and recipe.quant_algorithm == "normal"
    assert recipe.calibration == "backbone_255.int8.calibration.npz"
    with np.load(results[1].path.with_name(recipe.calibration)) as stored:
        kept = stored["samples"]
    assert kept.dtype == np.uint8 and np.array_equal(kept.astype(np.float32), np.concatenate(search.dataset))


def test_a_build_that_disagrees_fails_the_command(
    models: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
):
    toolkit = rknn_fakes.toolkit_class(output_noise=0.5)
    rknn_fakes.install_toolkit(monkeypatch, toolkit)
    monkeypatch.setenv("HCLT_MODEL_DIR", str(models))
    monkeypatch.setenv("COLUMNS", "250")
    with pytest.raises(SystemExit) as exit_:
        main(["models", "export-rknn", "nanotrack_v2"])
    out, err = capsys.readouterr()
    assert exit_.value.code == 2
    assert (
        err.startswith("hclt: error: 3 of 3 builds disagree with onnxruntime")
        and err.count("\n") == 1
    )
    assert "FAILED" in out and "backbone_127.fp16.rknn" in out
    blame = "backbone_255.fp16.rknn: the toolkit's analysis (worst sample) loses most at [Relu] /fake/Relu_output_0"
    assert blame in out
    # the analysis ran on one sample of each build, fed in the ONNX layout
    template, search, head = toolkit.instances
    assert [a.shape for a in search.analysed] == [(1, 3, 255, 255)]
    assert [a.shape for a in head.analysed] == [(1, 48, 8, 8), (1, 48, 16, 16)]


def test_without_a_simulator_the_builds_are_written_and_the_check_says_skipped(
    models: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
):
    toolkit = rknn_fakes.toolkit_class(simulator_ret=-1)
    rknn_fakes.install_toolkit(monkeypatch, toolkit)
    monkeypatch.setenv("HCLT_MODEL_DIR", str(models))
    monkeypatch.setenv("COLUMNS", "250")
    main(["models", "export-rknn", "nanotrack_v2"])
    out, err = capsys.readouterr()
    assert err == ""
    assert out.count("skipped: the simulator did not start (init_runtime returned -1)") == 3
    assert "not checked" in out
    assert len(list((models / "nanotrack_v2" / "rknn").glob("*.fp16.rknn"))) == 3


def test_a_refused_build_is_one_line_and_leaves_no_file(files: dict[str, Path], tmp_path: Path):
    with pytest.raises(ExportError) as err:
        export_parts(
            model_parts(files),
            rknn_fakes.toolkit_class(build_ret=-1),
            ExportOptions(),
            tmp_path / "w",
            FAKE_VERSION,
        )
    assert str(err.value) == (
        "cannot make backbone_127.fp16.rknn: rknn-toolkit2 cannot build backbone_127.onnx: build returned -1"
    )
    assert not list((files["backbone"].parent).rglob("*.rknn*"))


def test_option_errors(frames_dir: Path, tmp_path: Path):
    with pytest.raises(InputError, match="--int8 needs --calibration DIR"):
        ExportOptions(int8=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no images"):
        export_parts([], rknn_fakes.toolkit_class(), ExportOptions(calibration=empty), tmp_path, FAKE_VERSION)
    with pytest.raises(InputError, match="is not a directory"):
        export_parts(
            [],
            rknn_fakes.toolkit_class(),
            ExportOptions(calibration=frames_dir / "0001.jpg"),
            tmp_path,
            FAKE_VERSION,
        )


def test_models_without_an_npu_path_are_refused_before_the_toolkit(models: Path):
    result = hclt_subprocess("export-rknn", "vittrack_2023", model_dir=models)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert "not vittrack_2023: its network builds with rknn-toolkit2 2.5.0" in result.stderr
    assert "its detector does not run on the NPU backends yet" in result.stderr
    result = hclt_subprocess("export-rknn", "lightfc_w8a8", model_dir=models)
    assert result.returncode == 2 and "E build: Missing quantization parameters" in result.stderr


def test_the_toolkits_error_analysis_names_the_worst_single_layer():
    """Rows as rknn-toolkit2 2.5.0 writes them: fused layers without numbers, colour
    codes around the cosines it flags, entire then single cosine and distance."""
    from hclt_cli.export.analysis import parse_error_analysis

    text = (
        "layer_name    simulator_error\n"
        "                 entire              single\n"
        "                 cos      euc        cos      euc\n"
        "-----------------------------------------------------\n"
        "[Input] input                                  1.00000 | 0.00000   1.00000 | 0.00000\n"
        "[Conv] /features/features.0/features.0.0/Conv_output_0\n"
        "[HardSwish] /features/features.0/hard_swish_output_0   0.99992 | 41.46248  0.99992 | 41.46248\n"
        "[Mul] /features/features.5/conv/conv.5/Mul_output_0    0.98035 | 47.87376  \x1b[1;33m0.98231\x1b[0m | 32.5\n"
        "[Add] output                                   0.95539 | 56.99765  0.99987 | 6.21501\n"
    )
    blamed = parse_error_analysis(text)
    assert blamed is not None
    assert blamed.layer == "[Mul] /features/features.5/conv/conv.5/Mul_output_0"
    assert (blamed.single_cosine, blamed.output_cosine) == (0.98231, 0.95539)
    assert parse_error_analysis("no rows here\n") is None
