"""The backend factory and the RKNNLite session adapter, against a fake RKNNLite with the
documented method signatures that runs onnxruntime underneath (tests/rknn_fakes.py).

Nothing here touches an NPU: these tests prove what hclt sends to RKNNLite and what it
does with the answers, not how fast or how exactly a real RK3588 computes them.
"""

from __future__ import annotations

import gc
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pytest
import rknn_fakes

from hclt_cli.detectors.base import get_spec
from hclt_cli.detectors.nanotrack import model_parts
from hclt_cli.errors import ConfigError, ModelCorruptError, ModelMissingError
from hclt_cli.geometry import Box
from hclt_cli.params import HCLTParams, load_profile
from hclt_cli.runtime.backends import open_sessions
from hclt_cli.runtime.config import NpuCores, RuntimeConfig
from hclt_cli.runtime.onnx import OnnxSession
from hclt_cli.runtime.rknn import NpuError, RknnSession

RKNN = RuntimeConfig(backend="rknn", intra_op_threads=1)
ORT = RuntimeConfig(intra_op_threads=1)
TARGET = Box(160, 83, 56, 65)


def copy_model(model_dir: Path, tmp_path: Path, model: str = "nanotrack_v2") -> dict[str, Path]:
    """A writable copy of a NanoTrack folder with fake fp16 builds in its rknn/."""
    folder = tmp_path / model
    folder.mkdir()
    for name in ("backbone.onnx", "head.onnx"):
        shutil.copyfile(model_dir / model / name, folder / name)
    rknn_fakes.write_builds(folder)
    return {"backbone": folder / "backbone.onnx", "head": folder / "head.onnx"}


@pytest.fixture
def files(model_dir: Path, tmp_path: Path) -> dict[str, Path]:
    return copy_model(model_dir, tmp_path)


@pytest.fixture
def lite(monkeypatch: pytest.MonkeyPatch) -> type[rknn_fakes.FakeRKNNLite]:
    cls = rknn_fakes.lite_class()
    rknn_fakes.install_lite(monkeypatch, cls)
    return cls


@pytest.fixture(scope="module")
def frame(data_root: Path) -> np.ndarray:
    image = cv2.imread(str(data_root / "otb" / "DragonBaby" / "img" / "0001.jpg"), cv2.IMREAD_COLOR)
    if image is None:
        pytest.fail("cannot read DragonBaby frame 1", pytrace=False)
    return image


def assert_one_line(err: pytest.ExceptionInfo, *fragments: str) -> None:
    text = str(err.value)
    assert "\n" not in text, text
    for fragment in fragments:
        assert fragment in text, text


def test_importing_hclt_never_imports_the_rknn_wheels():
    code = (
        "import sys, hclt_cli.cli, hclt_cli.runtime.backends, hclt_cli.detectors.nanotrack, "
        "hclt_cli.device.mode, hclt_cli.export.convert; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rknn', 'rknnlite')))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_rknn_without_the_wheel_is_one_config_error_naming_it(files, monkeypatch):
    monkeypatch.setitem(sys.modules, "rknnlite", None)  # makes the import fail, as off-board
    with pytest.raises(ConfigError) as err:
        open_sessions(model_parts(files), RKNN)
    assert_one_line(err, "rknn-toolkit-lite2", "pip install rknn-toolkit-lite2", "aarch64")


def test_unknown_backends_and_cores_are_config_errors(files):
    with pytest.raises(ConfigError, match="not one of onnxruntime, rknn"):
        open_sessions(model_parts(files), RuntimeConfig(backend="tensorrt"))
    with pytest.raises(ConfigError, match="backend 'npu'"):
        HCLTParams().with_values({"backend": "npu"})
    with pytest.raises(ConfigError, match="npu_core_search '3'"):
        HCLTParams().with_values({"npu_core_search": "3"})


def test_onnxruntime_shares_one_backbone_session_between_template_and_search(files):
    sessions = open_sessions(model_parts(files), ORT)
    assert sessions["template"] is sessions["search"]
    assert isinstance(sessions["head"], OnnxSession)
    assert sessions["search"].inputs[0].shape[2:] == ("input_2", "input_3")


def test_a_missing_build_names_the_export_command(files, lite):
    (files["backbone"].parent / "rknn" / "head.fp16.rknn").unlink()
    with pytest.raises(ModelMissingError) as err:
        open_sessions(model_parts(files), RKNN)
    assert_one_line(err, "head.fp16.rknn not found", "`hclt models export-rknn nanotrack_v2`")
    assert all(instance.released == 1 for instance in lite.instances)  # the two opened
    with pytest.raises(ModelMissingError) as err:
        open_sessions(model_parts(files), RuntimeConfig(backend="rknn", rknn_int8_search=True))
    assert_one_line(
        err, "backbone_255.int8.rknn", "export-rknn nanotrack_v2 --int8 --calibration DIR"
    )


def test_the_rk3588_profile_pins_each_network_to_its_own_core(files, lite):
    params = load_profile("rk3588").params()
    runtime = params.runtime.config()
    assert runtime.backend == "rknn"
    sessions = open_sessions(model_parts(files), runtime)
    assert all(isinstance(s, RknnSession) for s in sessions.values())
    masks = {Path(i.path).name: i.core_mask for i in lite.instances}
    assert masks == {"backbone_127.fp16.rknn": 1, "backbone_255.fp16.rknn": 2, "head.fp16.rknn": 4}


@pytest.mark.parametrize(
    ("core", "mask"), [("auto", 0), ("0", 1), ("1", 2), ("2", 4), ("0_1", 3), ("0_1_2", 7)]
)
def test_core_names_map_to_rknnlite_masks(files, lite, core, mask):
    runtime = RuntimeConfig(
        backend="rknn", npu_cores=NpuCores(template=core, search=core, head=core)
    )
    open_sessions(model_parts(files), runtime)
    assert [i.core_mask for i in lite.instances] == [mask] * 3


def test_images_go_nhwc_uint8_and_features_nhwc_float32(files, lite):
    sessions = open_sessions(model_parts(files), RKNN)
    crop = np.random.default_rng(0).integers(0, 256, (255, 255, 3), dtype=np.uint8)
    blob = crop.transpose(2, 0, 1)[None].astype(np.float32)
    (features,) = sessions["search"].run({"input": blob})
    assert features.shape == (1, 48, 16, 16) and features.dtype == np.float32
    call = lite.instances[1].calls[-1]
    assert call["data_type"] == "uint8" and call["data_format"] == "nhwc"
    (sent,) = call["inputs"]
    assert sent.dtype == np.uint8 and sent.shape == (1, 255, 255, 3)
    np.testing.assert_array_equal(sent[0], crop)  # exact: whole pixel values survive

    template = np.random.default_rng(1).normal(size=(1, 48, 8, 8)).astype(np.float32)
    logits, ltrb = sessions["head"].run({"input2": features, "input1": template})
    assert logits.shape == (1, 2, 16, 16) and ltrb.shape == (1, 4, 16, 16)
    head_call = lite.instances[2].calls[-1]
    assert head_call["data_type"] == "float32" and head_call["data_format"] == "nhwc"
    z, x = head_call["inputs"]  # graph order, whatever the order of the feeds
    np.testing.assert_array_equal(z, template.transpose(0, 2, 3, 1))
    np.testing.assert_array_equal(x, features.transpose(0, 2, 3, 1))
    assert z.flags.c_contiguous and x.flags.c_contiguous


def test_template_session_declares_the_127_shapes(files, lite):
    sessions = open_sessions(model_parts(files), RKNN)
    assert sessions["template"].inputs[0].shape == (1, 3, 127, 127)
    assert sessions["template"].outputs[0].shape == (1, 48, 8, 8)
    assert sessions["search"].outputs[0].shape == (1, 48, 16, 16)


def test_load_failure_is_one_line_and_releases(files, monkeypatch):
    cls = rknn_fakes.lite_class(load_ret=-1)
    rknn_fakes.install_lite(monkeypatch, cls)
    with pytest.raises(ModelCorruptError) as err:
        open_sessions(model_parts(files), RKNN)
    assert_one_line(
        err, "backbone_127.fp16.rknn", "load_rknn returned -1", "export-rknn nanotrack_v2"
    )
    assert [i.released for i in cls.instances] == [1]


def test_init_failure_is_one_npu_error_and_releases_what_was_opened(files, monkeypatch):
    class FailsOnHead(rknn_fakes.FakeRKNNLite):
        instances: ClassVar[list] = []

        def init_runtime(self, target=None, device_id=None, async_mode=False, core_mask=0):
            return (
                -1
                if self.path.endswith("head.fp16.rknn")
                else super().init_runtime(core_mask=core_mask)
            )

    rknn_fakes.install_lite(monkeypatch, FailsOnHead)
    with pytest.raises(NpuError) as err:
        open_sessions(model_parts(files), RKNN)
    assert_one_line(err, "head.fp16.rknn", "init_runtime returned -1", "core mask 4", "renderD129")
    assert [i.released for i in FailsOnHead.instances] == [1, 1, 1]


def test_inference_returning_none_is_one_npu_error(files, monkeypatch):
    rknn_fakes.install_lite(monkeypatch, rknn_fakes.lite_class(inference_none=True))
    sessions = open_sessions(model_parts(files), RKNN)
    with pytest.raises(NpuError) as err:
        sessions["search"].run({"input": np.zeros((1, 3, 255, 255), np.float32)})
    assert_one_line(err, "backbone_255.fp16.rknn", "inference failed (returned None)")


def test_outputs_in_an_unexpected_layout_are_refused(files, monkeypatch):
    nhwc = rknn_fakes.lite_class(
        output_transform=lambda outs: [o.transpose(0, 2, 3, 1) for o in outs]
    )
    rknn_fakes.install_lite(monkeypatch, nhwc)
    sessions = open_sessions(model_parts(files), RKNN)
    with pytest.raises(NpuError) as err:
        sessions["search"].run({"input": np.zeros((1, 3, 255, 255), np.float32)})
    assert_one_line(err, "'output' has shape (1, 16, 16, 48), expected (1, 48, 16, 16)")


def test_close_releases_once_and_garbage_collection_releases_too(files, lite):
    sessions = open_sessions(model_parts(files), RKNN)
    sessions["template"].close()
    sessions["template"].close()
    assert lite.instances[0].released == 1
    with pytest.raises(RuntimeError, match="after close"):
        sessions["template"].run({"input": np.zeros((1, 3, 127, 127), np.float32)})
    del sessions
    gc.collect()
    assert [i.released for i in lite.instances] == [1, 1, 1]


def test_sdk_version_comes_from_the_initialised_runtime(files, lite):
    session = open_sessions(model_parts(files), RKNN)["head"]
    assert isinstance(session, RknnSession)
    assert session.sdk_version() == "API: 2.3.2 (fake)\nDriver: 0.9.8"


def shifted(frame: np.ndarray, dx: float, dy: float) -> np.ndarray:
    shift = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(
        frame, shift, (frame.shape[1], frame.shape[0]), borderMode=cv2.BORDER_REFLECT
    )


@pytest.mark.parametrize(
    ("rd", "model"),
    [
        ("nanotrack-v1", "nanotrack_v1"),
        ("nanotrack-v2", "nanotrack_v2"),
        ("nanotrack-v3", "nanotrack_v3"),
    ],
)
def test_nanotrack_on_the_rknn_adapter_matches_onnxruntime(
    model_dir, tmp_path, lite, frame, rd, model
):
    """Same detector code, the two backends: the fake NPU runs the fixed-127 and 255
    graphs onnxruntime runs dynamically, fed through the NHWC uint8 conversion, so any
    layout or dtype slip in the adapter would move these boxes."""
    model_files = copy_model(model_dir, tmp_path, model)
    spec = get_spec(rd)
    on_ort, on_npu = spec.build(model_files, ORT), spec.build(model_files, RKNN)
    assert on_npu.score_size == on_ort.score_size == (15 if model == "nanotrack_v3" else 16)
    on_ort.init(frame, TARGET)
    on_npu.init(frame, TARGET)
    for dx, dy, scale in ((12, -8, 1.0), (-20, 15, 1.0), (60, 40, 1.5)):
        image = shifted(frame, dx, dy)
        a = on_ort.detect(image, TARGET.center, TARGET.size, search_scale=scale)
        b = on_npu.detect(image, TARGET.center, TARGET.size, search_scale=scale)
        assert np.allclose(a.box.as_tuple(), b.box.as_tuple(), atol=1e-3), (a.box, b.box)
        assert math.isclose(a.score, b.score, abs_tol=1e-5)
        assert math.isclose(a.penalized_score, b.penalized_score, abs_tol=1e-5)
    assert math.hypot(a.box.cx - TARGET.cx - 60, a.box.cy - TARGET.cy - 40) < 10  # really tracked
    calls = [len(i.calls) for i in lite.instances]
    assert calls == [1, 3, 3]  # template once; search backbone and head per detect
