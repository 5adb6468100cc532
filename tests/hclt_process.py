"""``hclt`` as a user starts it: in a process of its own (:func:`hclt`), for what only a
real process shows (exit status after a signal, start-up, a real stdin/stdout protocol),
or in this process (:func:`hclt_here`) for everything else, where a process per case
only adds its start-up.

Both give a :class:`subprocess.CompletedProcess` with the exit status and the text
written to stdout and stderr, so a test reads the same either way."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Mapping


def hclt(*args: str, env: Mapping[str, str] | None = None, clean: bool = False, timeout: float = 300,
         **kw: object) -> subprocess.CompletedProcess[str]:
    """Run ``hclt ARGS`` to completion, output captured as text. ``clean`` leaves the
    caller's ``HCLT_*`` variables out (a test of where models are looked for must not
    inherit CI's); ``env`` is added on top."""
    base = {k: v for k, v in os.environ.items() if not (clean and k.startswith("HCLT_"))}
    return subprocess.run([sys.executable, "-m", "hclt_cli", *args], capture_output=True, text=True,
                          env={**base, **(env or {})}, timeout=timeout, **kw)  # type: ignore[call-overload]


def hclt_here(*args: str, env: Mapping[str, str] | None = None, clean: bool = False,
              ) -> subprocess.CompletedProcess[str]:
    """Run ``hclt ARGS`` in this process through the console script's own edge
    (:func:`hclt_cli.cli.main`, which turns every user error into one line and an exit
    status). ``env`` and ``clean`` as for :func:`hclt`, for the call only.

    stdout and stderr are caught at their file descriptors, not only as Python's
    streams: what OpenCV, onnxruntime or the TraX library write there counts as it does
    for a user. An exception that escapes the edge is a traceback a user would see, so
    it is raised here and fails the test."""
    from hclt_cli.cli import main

    status = 0
    with _environment(env or {}, clean), _captured() as streams:
        try:
            main(list(args))
        except SystemExit as done:
            status = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
    return subprocess.CompletedProcess(["hclt", *args], status, streams[0], streams[1])


@contextlib.contextmanager
def _environment(env: Mapping[str, str], clean: bool) -> Iterator[None]:
    saved = dict(os.environ)
    try:
        if clean:
            for key in [k for k in os.environ if k.startswith("HCLT_")]:
                del os.environ[key]
        os.environ.update(env)
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


@contextlib.contextmanager
def _captured() -> Iterator[list[str]]:
    """Point fds 1 and 2, and ``sys.stdout`` / ``sys.stderr`` over them, at temporary
    files; the list yielded holds their text once the block ends."""
    texts = ["", ""]
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        saved = [os.dup(1), os.dup(2)]
        streams = []
        try:
            for fd, file in ((1, out), (2, err)):
                os.dup2(file.fileno(), fd)
                streams.append(io.TextIOWrapper(io.FileIO(fd, "w", closefd=False), encoding="utf-8",
                                                errors="backslashreplace", write_through=True))
            with contextlib.redirect_stdout(streams[0]), contextlib.redirect_stderr(streams[1]):
                yield texts
        finally:
            for stream in streams:
                stream.flush()
            for fd, copy in ((1, saved[0]), (2, saved[1])):
                os.dup2(copy, fd)
                os.close(copy)
            for i, file in enumerate((out, err)):
                file.seek(0)
                texts[i] = file.read().decode("utf-8", errors="backslashreplace")
