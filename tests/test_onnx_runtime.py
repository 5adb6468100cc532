"""Session creation, the load-time dynamic-input rewrite, and unreadable model files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from hclt_cli.errors import ModelCorruptError, ModelMissingError
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import load_with_dynamic_input, load_with_map_side, make_session

RUNTIME = RuntimeConfig(intra_op_threads=1, inter_op_threads=1)


@pytest.fixture
def fixed_conv(tmp_path: Path) -> Path:
    """A stride-2 3×3 conv declared for 1×3×8×8 only, with cached intermediate shapes."""
    weight = numpy_helper.from_array(
        np.random.default_rng(0).normal(size=(2, 3, 3, 3)).astype(np.float32), "w"
    )
    nodes = [
        helper.make_node("Conv", ["x", "w"], ["c"], strides=[2, 2], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c"], ["y"]),
    ]
    graph = helper.make_graph(
        nodes,
        "fixed",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 8, 8])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 2, 4, 4])],
        initializer=[weight],
        value_info=[helper.make_tensor_value_info("c", TensorProto.FLOAT, [1, 2, 4, 4])],
    )
    path = tmp_path / "fixed.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), path)
    return path


def test_rewrite_accepts_other_sizes(fixed_conv: Path):
    x = np.ones((1, 3, 5, 7), np.float32)
    with pytest.raises(Exception, match="dimension"):
        make_session(fixed_conv, RUNTIME).run(None, {"x": x})
    session = make_session(load_with_dynamic_input(fixed_conv, "x"), RUNTIME)
    assert session.run(None, {"x": x})[0].shape == (1, 2, 3, 4)


def flattening(tmp_path: Path, side: int = 4) -> Path:
    """A graph that flattens a ``side``² map and folds it back, both reshapes constants
    spelling the map, as the converted LightFC fusion does."""
    flat = numpy_helper.from_array(np.array([1, 2, side * side], np.int64), "flat")
    back = numpy_helper.from_array(np.array([1, 2, side, side], np.int64), "back")
    nodes = [helper.make_node("Reshape", ["x", "flat"], ["f"]),
             helper.make_node("Relu", ["f"], ["r"]),
             helper.make_node("Reshape", ["r", "back"], ["y"])]
    graph = helper.make_graph(
        nodes, "flattening",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 2, side, side])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 2, side, side])],
        initializer=[flat, back],
        value_info=[helper.make_tensor_value_info("f", TensorProto.FLOAT, [1, 2, side * side])],
    )
    path = tmp_path / "flattening.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), path)
    return path


def test_a_graph_whose_reshapes_spell_its_map_is_set_for_another_side(tmp_path: Path):
    x = np.arange(-9, 9, dtype=np.float32).reshape(1, 2, 3, 3)
    session = make_session(load_with_map_side(flattening(tmp_path), "x", 3), RUNTIME)
    assert np.array_equal(session.run(None, {"x": x})[0], np.maximum(x, 0))


def test_a_graph_with_no_reshape_of_its_map_is_not_the_expected_model(fixed_conv: Path):
    with pytest.raises(ModelCorruptError, match="no reshape"):
        load_with_map_side(fixed_conv, "x", 6)


def test_session_takes_the_thread_budget(fixed_conv: Path):
    opts = make_session(
        fixed_conv, RuntimeConfig(intra_op_threads=1, inter_op_threads=1)
    ).get_session_options()
    assert opts.intra_op_num_threads == 1 and opts.inter_op_num_threads == 1


def test_a_session_s_threads_stop_spinning_when_its_run_ends(fixed_conv: Path):
    """An RD call runs several sessions in turn; a pool left spinning after its run takes
    the cores from the next one (with two threads LightFC's call took longer than with one)."""
    opts = make_session(fixed_conv, RuntimeConfig(intra_op_threads=2)).get_session_options()
    assert opts.get_session_config_entry("session.force_spinning_stop") == "1"


def test_a_session_on_cores_shared_with_other_calls_never_spins(fixed_conv: Path):
    """Several targets' RD calls at once, each on every core: a thread spinning within its
    run holds a core another call's thread needs."""
    opts = make_session(fixed_conv, RuntimeConfig(intra_op_threads=2, shared_cores=True)).get_session_options()
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"


@pytest.mark.parametrize("version", ["v1", "v2", "v3"])
def test_nanotrack_backbone_rewrite(model_dir: Path, version: str):
    path = model_dir / f"nanotrack_{version}" / "backbone.onnx"
    if not path.is_file():
        pytest.fail(f"{path} is missing", pytrace=False)
    fixed = make_session(path, RUNTIME)
    dynamic = make_session(load_with_dynamic_input(path, "input"), RUNTIME)
    rng = np.random.default_rng(1)
    template = rng.uniform(0, 255, (1, 3, 127, 127)).astype(np.float32)
    search = rng.uniform(0, 255, (1, 3, 255, 255)).astype(np.float32)
    channels = fixed.get_outputs()[0].shape[1]
    assert dynamic.run(None, {"input": template})[0].shape == (1, channels, 8, 8)
    ours = dynamic.run(None, {"input": search})[0]
    assert ours.shape == (1, channels, 16, 16)
    np.testing.assert_allclose(ours, fixed.run(None, {"input": search})[0], rtol=0, atol=2e-5)


def test_garbage_bytes_raise_model_corrupt():
    with pytest.raises(ModelCorruptError, match="cannot load"):
        make_session(b"this is not an ONNX model" * 10, RUNTIME)


def test_truncated_file_raises_model_corrupt(fixed_conv: Path, tmp_path: Path):
    data = fixed_conv.read_bytes()
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(data[: len(data) // 2])
    for load in (
        lambda: make_session(truncated, RUNTIME),
        lambda: load_with_dynamic_input(truncated, "x"),
    ):
        with pytest.raises(ModelCorruptError) as err:
            load()
        assert "truncated.onnx" in str(err.value) and "\n" not in str(err.value)


def test_wrong_input_name_raises_model_corrupt(fixed_conv: Path):
    with pytest.raises(ModelCorruptError, match="no input 'input'"):
        load_with_dynamic_input(fixed_conv, "input")


def test_missing_file_raises_model_missing(tmp_path: Path):
    with pytest.raises(ModelMissingError):
        make_session(tmp_path / "absent.onnx", RUNTIME)
    with pytest.raises(ModelMissingError):
        load_with_dynamic_input(tmp_path / "absent.onnx", "input")
