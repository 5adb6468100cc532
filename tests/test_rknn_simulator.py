"""The ``rknn-sim`` backend against the fake toolkit (tests/rknn_fakes.py): the builds
``export-rknn`` wrote are built again from their recipes, fed through the board
session's own NHWC conversion, and reused across detectors; a recipe that does not fit
its ONNX or is missing is one line naming the export command.

tests/test_rknn_toolkit.py runs the same backend on the real simulator.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
import rknn_fakes

from hclt_cli.detectors.base import get_spec
from hclt_cli.detectors.nanotrack import model_parts
from hclt_cli.errors import ModelCorruptError, ModelMissingError
from hclt_cli.export.convert import ExportOptions, export_parts
from hclt_cli.geometry import Box
from hclt_cli.runtime.backends import open_sessions
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.rknn_build import recipe_path

SIM = RuntimeConfig(backend="rknn-sim", intra_op_threads=1)
SIM_INT8 = RuntimeConfig(backend="rknn-sim", intra_op_threads=1, rknn_int8_search=True)
ORT = RuntimeConfig(intra_op_threads=1)
TARGET = Box(160, 83, 56, 65)


@pytest.fixture
def files(model_dir: Path, tmp_path: Path) -> dict[str, Path]:
    folder = tmp_path / "nanotrack_v2"
    folder.mkdir()
    for name in ("backbone.onnx", "head.onnx"):
        shutil.copyfile(model_dir / "nanotrack_v2" / name, folder / name)
    return {"backbone": folder / "backbone.onnx", "head": folder / "head.onnx"}


@pytest.fixture
def frames_dir(data_root: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "frames"
    folder.mkdir()
    for n in range(1, 9):
        shutil.copyfile(data_root / "otb" / "DragonBaby" / "img" / f"{n:04d}.jpg", folder / f"{n:04d}.jpg")
    return folder


@pytest.fixture
def toolkit(monkeypatch: pytest.MonkeyPatch) -> type[rknn_fakes.FakeRKNN]:
    cls = rknn_fakes.toolkit_class()
    rknn_fakes.install_toolkit(monkeypatch, cls)
    return cls


def export(files: dict[str, Path], tmp_path: Path) -> None:
    options = ExportOptions(check=False)
    export_parts(model_parts(files), rknn_fakes.toolkit_class(), options, tmp_path / "work", "2.5.0 (fake)")


def test_the_simulator_tracks_like_onnxruntime_and_builds_each_network_once(files, tmp_path, toolkit, data_root):
    export(files, tmp_path)
    frame = cv2.imread(str(data_root / "otb" / "DragonBaby" / "img" / "0001.jpg"))
    moved = np.roll(frame, (9, -7), axis=(0, 1))
    spec = get_spec("nanotrack-v2")
    boxes = []
    for runtime in (ORT, SIM, SIM):
        detector = spec.build(files, runtime)
        detector.init(frame, TARGET)
        boxes.append(detector.detect(moved, TARGET.center, TARGET.size).box.as_tuple())
    assert np.allclose(boxes[0], boxes[1], atol=1e-3) and boxes[1] == boxes[2]
    # two detectors, one build per network: template (fixed at 127), search, head
    assert len(toolkit.instances) == 3
    template, search, head = toolkit.instances
    assert [t.build_args["do_quantization"] for t in toolkit.instances] == [False, False, False]
    assert template.config_args["mean_values"] == [[0, 0, 0]] and head.config_args["mean_values"] is None
    assert template.inferences == 2 and search.inferences == head.inferences == 2
    assert template.released == 0  # kept for the next detector


def test_the_int8_simulation_is_calibrated_on_the_exports_own_crops(files, tmp_path, toolkit, frames_dir):
    exporter = rknn_fakes.toolkit_class()
    options = ExportOptions(int8=True, calibration=frames_dir, quant_algorithm="normal", check=False)
    export_parts(model_parts(files), exporter, options, tmp_path / "work", "2.5.0 (fake)")
    sessions = open_sessions(model_parts(files), SIM_INT8)
    assert set(sessions) == {"template", "search", "head"}
    search = next(t for t in toolkit.instances if t.build_args["do_quantization"])
    assert search.config_args["quantized_algorithm"] == "normal"
    exported = exporter.instances[1].dataset
    assert len(search.dataset) == len(exported) == 12
    assert all(np.array_equal(a, b) and a.dtype == np.float32 for a, b in zip(search.dataset, exported, strict=True))


def test_a_build_from_another_onnx_is_refused(files, tmp_path, toolkit):
    export(files, tmp_path)
    head = onnx.load(str(files["head"]))
    head.doc_string = "re-exported"
    onnx.save(head, str(files["head"]))
    with pytest.raises(ModelCorruptError) as err:
        open_sessions(model_parts(files), SIM)
    assert "head.fp16.rknn was built from another head.onnx" in str(err.value)
    assert "`hclt models export-rknn nanotrack_v2`" in str(err.value) and "\n" not in str(err.value)


def test_a_build_without_its_recipe_names_the_export_command(files, tmp_path, toolkit):
    export(files, tmp_path)
    recipe_path(files["backbone"].parent / "rknn" / "backbone_255.fp16.rknn").unlink()
    with pytest.raises(ModelMissingError) as err:
        open_sessions(model_parts(files), SIM)
    assert "backbone_255.fp16.rknn.json not found: the simulator builds the model from it" in str(err.value)
    assert "`hclt models export-rknn nanotrack_v2`" in str(err.value)


def test_no_build_at_all_names_the_export_command(files, toolkit):
    with pytest.raises(ModelMissingError, match="export-rknn nanotrack_v2"):
        open_sessions(model_parts(files), SIM)
    assert toolkit.instances == []


def test_stored_results_of_an_rd_alone_follow_its_backend_and_its_builds(files, tmp_path):
    """An RD alone on onnxruntime and on the simulator (fp16 or int8) are three
    configurations, and a new conversion makes the simulator's results again."""
    from hclt_cli.eval.runner import EvalSetup, tracker_config
    from hclt_cli.trackers import TrackerBuilder

    export(files, tmp_path)
    builder = TrackerBuilder(tmp_path)

    def config(runtime: RuntimeConfig) -> dict:
        return tracker_config("nanotrack-v2", EvalSetup("otb", tmp_path / "results", builder, runtime))

    configs = [config(ORT), config(SIM), config(SIM_INT8)]
    assert "runtime" not in configs[0]  # onnxruntime results made before NPU backends stay valid
    assert configs[0] != configs[1] != configs[2] != configs[0]
    assert sorted(configs[1]["runtime"]["builds"]) == [
        "nanotrack-v2/backbone_127.fp16.rknn.json",
        "nanotrack-v2/backbone_255.fp16.rknn.json",
        "nanotrack-v2/head.fp16.rknn.json",
    ]
    recipe = recipe_path(files["head"].parent / "rknn" / "head.fp16.rknn")
    recipe.write_text(recipe.read_text().replace('"toolkit": "2.5.0 (fake)"', '"toolkit": "2.5.1"'))
    assert config(SIM) != configs[1]
