"""The pipe protocol between hclt and its rknn-toolkit2 worker, in this process: frames
carry JSON and ``.npy`` arrays both ways, and the worker serves only the methods hclt
calls, answering a toolkit exception or a stale handle with an error, not by dying.

tests/test_rknn_toolkit.py runs the real worker in the real toolkit's environment.
"""

from __future__ import annotations

import io
import sys
import types

import numpy as np
import pytest

from hclt_cli.runtime.toolkit_worker import read_message, serve, write_message


def roundtrip(message):
    buffer = io.BytesIO()
    write_message(buffer, message)
    buffer.seek(0)
    return read_message(buffer)


def test_messages_carry_arrays_of_every_dtype_hclt_sends():
    image = np.arange(2 * 5 * 5 * 3, dtype=np.uint8).reshape(2, 5, 5, 3)[:, ::-1]  # not contiguous
    features = np.linspace(-1, 1, 48, dtype=np.float32).reshape(1, 3, 4, 4)
    got = roundtrip({"op": "call", "kwargs": {"inputs": [image, features], "data_format": "nhwc", "n": np.int64(3)}})
    assert got["op"] == "call" and got["kwargs"]["data_format"] == "nhwc" and got["kwargs"]["n"] == 3
    sent_image, sent_features = got["kwargs"]["inputs"]
    assert sent_image.dtype == np.uint8 and np.array_equal(sent_image, image)
    assert sent_features.dtype == np.float32 and np.array_equal(sent_features, features)


def test_a_closed_pipe_is_end_of_input():
    with pytest.raises(EOFError):
        read_message(io.BytesIO(b"\0\0"))


class Toolkit:
    """A stand-in ``RKNN`` recording its calls."""

    made: list[Toolkit] = []

    def __init__(self, verbose=False):
        self.verbose = verbose
        Toolkit.made.append(self)

    def inference(self, inputs, data_format=None):
        return [inputs[0].astype(np.float32) * 2]

    def build(self, do_quantization=True, dataset=None):
        raise ValueError("Missing quantization parameters for conv1, leading to ambiguity")

    def release(self):
        return None


def serve_all(requests, monkeypatch):
    rknn = types.ModuleType("rknn")
    api = types.ModuleType("rknn.api")
    api.RKNN = Toolkit
    monkeypatch.setitem(sys.modules, "rknn", rknn)
    monkeypatch.setitem(sys.modules, "rknn.api", api)
    incoming = io.BytesIO()
    for request in requests:
        write_message(incoming, request)
    incoming.seek(0)
    outgoing = io.BytesIO()
    serve(incoming, outgoing)
    outgoing.seek(0)
    return [read_message(outgoing) for _ in requests]


def test_the_worker_serves_rknn_objects_and_reports_failures(monkeypatch):
    x = np.full((1, 2, 2, 3), 7, np.uint8)
    replies = serve_all(
        [
            {"op": "new", "kwargs": {"verbose": False}},
            {"op": "call", "handle": 1, "method": "inference", "kwargs": {"inputs": [x], "data_format": "nhwc"}},
            {"op": "call", "handle": 1, "method": "build", "kwargs": {"do_quantization": False}},
            {"op": "call", "handle": 1, "method": "load_rknn", "kwargs": {"path": "x.rknn"}},
            {"op": "call", "handle": 1, "method": "release"},
            {"op": "call", "handle": 1, "method": "inference", "kwargs": {"inputs": [x]}},
            {"op": "new"},
        ],
        monkeypatch,
    )
    assert replies[0] == {"value": 1}
    (out,) = replies[1]["value"]
    assert out.dtype == np.float32 and np.array_equal(out, np.full((1, 2, 2, 3), 14.0))
    assert replies[2] == {"error": "ValueError: Missing quantization parameters for conv1, leading to ambiguity"}
    assert replies[3] == {"error": "ValueError: method 'load_rknn' is not served"}
    assert replies[4] == {"value": None}
    assert replies[5] == {"error": "ValueError: no RKNN object 1 (released?)"}
    assert replies[6] == {"value": 2}  # a released handle is never given out again
