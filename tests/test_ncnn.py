"""hclt's ncnn → ONNX converter: the LightFC graphs as upstream ships them, small graphs
written by hand, every way a pair of files can be wrong, and ``hclt models pull`` of a
converted model from a mirror."""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
from hclt_process import hclt_here

from hclt_cli.export.ncnn import ConversionError, TensorIO, convert, convert_files
from hclt_cli.modelstore import ModelStore
from hclt_cli.modelstore.manifest import load_manifest
from hclt_cli.modelstore.pull import pull_model
from tests.test_download import FileServer

REFERENCE = {  # hclt's converted graph → the reference conversion in ../shared/models
    "lightfc_search": "backbone", "lightfc_fusion": "fusion", "lightfc_score": "score",
    "lightfc_size": "size", "lightfc_offset": "offset",
}


def _specs(stem: str) -> tuple[list[TensorIO], list[TensorIO]]:
    spec = next(f for f in load_manifest().get("lightfc_fp32").files if f.stem == stem)
    return ([TensorIO(t.name, t.shape) for t in spec.inputs], [TensorIO(t.name, t.shape) for t in spec.outputs])


def _session(path: Path) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("stem", list(REFERENCE))
def test_every_lightfc_graph_computes_what_the_reference_conversion_computes(stem, model_dir, tmp_path):
    """On random inputs (the backbone at both its sizes, 128 and 256), within 1e-5."""
    ins, outs = _specs(stem)
    source = model_dir / "lightfc_fp32" / "ncnn" / f"{stem}.ncnn"
    out = tmp_path / f"{stem}.onnx"
    convert_files(source.with_suffix(".ncnn.param"), source.with_suffix(".ncnn.bin"), out, ins, outs)
    ours, reference = _session(out), _session(model_dir / "lightfc_fp32" / f"{REFERENCE[stem]}.onnx")
    rng = np.random.default_rng(7)
    for side in ((128, 256) if stem == "lightfc_search" else (None,)):
        shapes = [tuple(side if isinstance(d, str) else d for d in spec.shape) for spec in ins]
        feeds = [rng.standard_normal(shape).astype(np.float32) for shape in shapes]
        got = ours.run(None, {spec.name: x for spec, x in zip(ins, feeds, strict=True)})[0]
        want = reference.run(None, {i.name: x for i, x in zip(reference.get_inputs(), feeds, strict=False)})[0]
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


def test_the_conversion_is_byte_stable_and_gives_the_manifest_sha256(model_dir, tmp_path):
    spec = next(f for f in load_manifest().get("lightfc_fp32").files if f.stem == "lightfc_fusion")
    ins, outs = _specs("lightfc_fusion")
    source = model_dir / "lightfc_fp32" / "ncnn" / "lightfc_fusion.ncnn"
    digests = set()
    for run in range(2):
        out = tmp_path / f"run{run}.onnx"
        convert_files(source.with_suffix(".ncnn.param"), source.with_suffix(".ncnn.bin"), out, ins, outs)
        digests.add(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests == {spec.sha256}


# -- small graphs by hand -------------------------------------------------------------------

PARAM = """7767517
3 3
Input            in0      0 1 in0
Convolution      conv     1 1 in0 c 0=2 1=1 11=1 5=1 6=6 9=1
Pooling          gap      1 1 c out0 0=1 4=1
"""
WEIGHT = np.array([[1.0, -2.0, 0.5], [0.0, 1.0, -1.0]], np.float32)
BIAS = np.array([0.25, -0.5], np.float32)
IO = ([TensorIO("x", (1, 3, 4, 4))], [TensorIO("y", (1, 2, 1, 1))])


def _bin(tag: int = 0, weight: np.ndarray = WEIGHT, extra: bytes = b"") -> bytes:
    return struct.pack("<I", tag) + weight.astype("<f4").tobytes() + BIAS.astype("<f4").tobytes() + extra


def test_a_hand_written_graph_computes_relu_conv_then_average():
    model = convert(PARAM, _bin(), *IO, "tiny")
    x = np.random.default_rng(1).standard_normal((1, 3, 4, 4)).astype(np.float32)
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    got = session.run(None, {"x": x})[0]
    conv = np.einsum("oc,bchw->bohw", WEIGHT, x) + BIAS[None, :, None, None]
    np.testing.assert_allclose(got, np.maximum(conv, 0).mean(axis=(2, 3), keepdims=True), atol=1e-6)


@pytest.mark.parametrize(
    ("param", "weights", "message"),
    [
        (PARAM.replace("7767517", "7767518"), _bin(), "not an ncnn .param file"),
        (PARAM.replace("3 3", "4 3"), _bin(), "header says 4 layers, the file has 3"),
        (PARAM.replace("Pooling          gap ", "Softmax          gap "), _bin(),
         "layer type Softmax is not supported"),
        (PARAM.replace("9=1", "9=2"), _bin(), "activation type 2 is not supported"),
        (PARAM.replace("0=1 4=1", "0=0 4=1"), _bin(), "parameter 0=0 is not supported"),
        (PARAM.replace("Input            in0      0 1 in0", "Input in0 0 1"), _bin(), "line 3 is not an ncnn layer"),
        (PARAM, _bin()[:-5], "tiny.bin ends early"),
        (PARAM, _bin(extra=b"\0" * 8), "8 bytes after the last layer's weights"),
        (PARAM, _bin(tag=0x01306B47), "stored with tag 0x01306b47; only raw float32"),
    ],
    ids=["magic", "layer-count", "unsupported-layer", "activation", "max-pooling", "bad-line", "truncated",
         "extra-bytes", "fp16-storage"],
)
def test_a_file_it_cannot_convert_is_one_line_naming_the_problem(param, weights, message):
    with pytest.raises(ConversionError) as err:
        convert(param, weights, *IO, "tiny")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_failed_conversion_writes_nothing(tmp_path):
    (tmp_path / "g.param").write_text(PARAM)
    (tmp_path / "g.bin").write_bytes(_bin()[:-5])
    with pytest.raises(ConversionError):
        convert_files(tmp_path / "g.param", tmp_path / "g.bin", tmp_path / "g.onnx", *IO)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.bin", "g.param"]


# -- hclt models pull of a converted model ------------------------------------------------------

def _mirror(server: FileServer, model_dir: Path, corrupt: str | None = None) -> None:
    """The shared ncnn files served in the mirror layout (<model>/<file name>)."""
    for spec in load_manifest().get("lightfc_fp32").sources:
        data = (model_dir / "lightfc_fp32" / spec.name).read_bytes()
        if spec.name == corrupt:
            data = data[:-4] + b"XXXX"
        server.files[f"/lightfc_fp32/{spec.name}"] = data


def test_pull_downloads_the_sources_and_converts_them(model_dir, tmp_path):
    with FileServer() as server:
        _mirror(server, model_dir)
        store = ModelStore(cache_dir=tmp_path / "cache")
        outcomes = pull_model(store, "lightfc_fp32", mirror=server.url)
    actions = {o.file.name: o.action for o in outcomes}
    assert sum(a == "downloaded" for a in actions.values()) == 10
    assert [n for n, a in actions.items() if a == "converted"] == [f"{s}.onnx" for s in REFERENCE]
    assert set(store.files("lightfc_fp32")) == set(REFERENCE)
    assert not [p for p in store.cache_folder("lightfc_fp32").iterdir() if p.name.startswith(".")]


def test_a_corrupt_source_fails_the_pull_in_one_line_with_nothing_converted(model_dir, tmp_path):
    with FileServer() as server:
        _mirror(server, model_dir, corrupt="ncnn/lightfc_score.ncnn.bin")
        result = hclt_here("models", "pull", "lightfc_fp32", clean=True,
                           env={"HCLT_CACHE_DIR": str(tmp_path / "cache"), "HCLT_MODEL_MIRROR": server.url})
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert result.stderr.startswith("hclt: error: ") and result.stderr.count("\n") == 1, result.stderr
    assert "lightfc_score.ncnn.bin" in result.stderr
    folder = tmp_path / "cache" / "lightfc_fp32"
    assert not list(folder.glob("*.onnx")) and not [p for p in folder.iterdir() if p.name.startswith(".conv")]
