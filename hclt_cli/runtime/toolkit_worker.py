"""The worker that runs ``rknn-toolkit2`` for hclt, in the toolkit's own environment.

The toolkit pins numpy ≤ 1.26.4, onnx ≤ 1.18 and torch ≤ 2.4 and wants ``opencv-python``
where hclt has the headless build, so it cannot be imported beside hclt. This file is
run as a script by the toolkit environment's Python (``python toolkit_worker.py``): it
imports only the standard library, numpy and ``rknn.api``, never hclt, and serves
``RKNN`` objects to the hclt process that started it over its standard input and
output — a pipe, nothing on the network.

Every message is a frame: a 4-byte big-endian length, a UTF-8 JSON header, then as many
arrays as the header's ``arrays`` says, each an 8-byte length and the array in numpy's
``.npy`` format (a format both numpy majors read, unlike pickles). In the header an
array stands as ``{"$array": index}``. hclt's side (``toolkit_process``) imports the
framing functions from here, so both ends speak one definition.

The toolkit prints progress bars and its log to file descriptor 1 and 2; the protocol
keeps a duplicate of the original stdout, and descriptor 1 is pointed at stderr, which
the parent sends to a log file. Requests:

* ``{"op": "new", "kwargs": {...}}`` → ``{"handle": n}``: a new ``RKNN(**kwargs)``;
* ``{"op": "call", "handle": n, "method": name, "args": [...], "kwargs": {...}}`` →
  ``{"value": ...}``, for the methods in :data:`METHODS` only;
* ``{"op": "version"}`` → ``{"value": "2.5.0"}``, the installed toolkit's version.

A toolkit exception comes back as ``{"error": "Type: message"}``; the worker lives on.
End of input ends the worker. It ignores Ctrl-C, which the terminal sends to hclt and its
worker alike: hclt decides how a run ends, and closing the pipe then ends the worker.
"""

from __future__ import annotations

import io
import json
import os
import signal
import struct
import sys
from typing import IO, Any

import numpy as np

METHODS = frozenset(
    {
        "config",
        "load_onnx",
        "build",
        "export_rknn",
        "accuracy_analysis",
        "init_runtime",
        "inference",
        "get_sdk_version",
        "release",
    }
)
"""The ``RKNN`` methods hclt calls; anything else is refused."""

_HEADER = struct.Struct(">I")
_ARRAY = struct.Struct(">Q")


def write_message(stream: IO[bytes], message: Any) -> None:
    """Send ``message`` (JSON values and numpy arrays, nested in lists and dicts)."""
    arrays: list[np.ndarray] = []
    header = json.dumps({"body": _encode(message, arrays), "arrays": len(arrays)}).encode()
    parts = [_HEADER.pack(len(header)), header]
    for array in arrays:
        buffer = io.BytesIO()
        np.save(buffer, array, allow_pickle=False)
        parts += [_ARRAY.pack(buffer.tell()), buffer.getvalue()]
    stream.write(b"".join(parts))
    stream.flush()


def read_message(stream: IO[bytes]) -> Any:
    """The next message, or raise ``EOFError`` when the other end closed the pipe."""
    (size,) = _HEADER.unpack(_read_exactly(stream, _HEADER.size))
    header = json.loads(_read_exactly(stream, size))
    arrays = []
    for _ in range(header["arrays"]):
        (length,) = _ARRAY.unpack(_read_exactly(stream, _ARRAY.size))
        arrays.append(np.load(io.BytesIO(_read_exactly(stream, length)), allow_pickle=False))
    return _decode(header["body"], arrays)


def _read_exactly(stream: IO[bytes], size: int) -> bytes:
    data = stream.read(size)
    if len(data) != size:
        raise EOFError("the other end closed the pipe")
    return data


def _encode(value: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(value, np.ndarray):
        arrays.append(np.ascontiguousarray(value))
        return {"$array": len(arrays) - 1}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_encode(v, arrays) for v in value]
    if isinstance(value, dict):
        return {str(k): _encode(v, arrays) for k, v in value.items()}
    return value


def _decode(value: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(value, dict):
        if set(value) == {"$array"}:
            return arrays[value["$array"]]
        return {k: _decode(v, arrays) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode(v, arrays) for v in value]
    return value


def serve(requests: IO[bytes], replies: IO[bytes]) -> None:
    """Answer requests until the input ends."""
    from rknn.api import RKNN

    served = _Objects(RKNN)
    while True:
        try:
            request = read_message(requests)
        except EOFError:
            return
        try:
            reply = {"value": served.answer(request)}
        except Exception as err:  # noqa: BLE001 - every toolkit failure goes back to hclt
            reply = {"error": f"{type(err).__name__}: {err}"}
        write_message(replies, reply)


class _Objects:
    """The ``RKNN`` objects made so far, by handle; a handle is never reused, so a
    request for a released object fails instead of reaching another one."""

    def __init__(self, rknn_class: Any) -> None:
        self._class = rknn_class
        self._objects: dict[int, Any] = {}
        self._made = 0

    def answer(self, request: dict[str, Any]) -> Any:
        op = request["op"]
        if op == "new":
            self._made += 1
            self._objects[self._made] = self._class(**request.get("kwargs", {}))
            return self._made
        if op == "version":
            from importlib.metadata import version

            return version("rknn-toolkit2")
        if op == "call":
            method = request["method"]
            if method not in METHODS:
                raise ValueError(f"method {method!r} is not served")
            handle = request["handle"]
            if handle not in self._objects:
                raise ValueError(f"no RKNN object {handle} (released?)")
            value = getattr(self._objects[handle], method)(*request.get("args", []), **request.get("kwargs", {}))
            if method == "release":
                del self._objects[handle]
            return value
        raise ValueError(f"unknown op {op!r}")


def main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    replies = os.fdopen(os.dup(1), "wb")
    requests = os.fdopen(os.dup(0), "rb")
    os.dup2(2, 1)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    serve(requests, replies)


if __name__ == "__main__":
    main()
