"""``rknn-toolkit2`` in a process of its own, driven from hclt over a pipe.

The toolkit's pins (numpy ≤ 1.26.4, onnx ≤ 1.18, torch ≤ 2.4, ``opencv-python``)
conflict with hclt's, so it lives in an environment of its own
(:mod:`~hclt_cli.runtime.toolkit_env` makes one) and runs there as
:mod:`~hclt_cli.runtime.toolkit_worker`. :class:`ToolkitProcess` starts that worker and
:class:`RemoteRKNN` stands for one ``rknn.api.RKNN`` object in it, with the same
methods, so the conversion code calls the toolkit as if it were imported here (and
tests hand it an in-process stand-in instead).

Where the toolkit is: ``HCLT_RKNN_TOOLKIT`` names its virtualenv (or its Python); unset,
the running Python is used if it can import ``rknn``. The worker's output — the
toolkit's progress bars and log — goes to a log file, from which the toolkit's own
error lines (``E build: ...``) are read back into hclt's messages.

Calls are serialised by a lock: a tracker's recovery search may call a network from its
own thread while the loop calls another.
"""

from __future__ import annotations

import atexit
import functools
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from hclt_cli.errors import HcltError
from hclt_cli.runtime import toolkit_worker

TOOLKIT_ENV = "HCLT_RKNN_TOOLKIT"

MAKE_HINT = (
    "make its environment with `python -m hclt_cli.runtime.toolkit_env DIR` "
    f"(rknn-toolkit2 2.5.0 with its pins, x86_64 or aarch64 Linux) and set {TOOLKIT_ENV}=DIR"
)

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class ToolkitMissingError(HcltError):
    """No environment with a working ``rknn-toolkit2`` was found."""


class ToolkitError(HcltError):
    """A toolkit call raised, or the worker died; the message carries the toolkit's own."""


def toolkit_python() -> Path:
    """The Python of the toolkit's environment (see the module docstring)."""
    value = os.environ.get(TOOLKIT_ENV)
    if value:
        path = Path(value)
        python = path / "bin" / "python" if path.is_dir() else path
        if not python.is_file():
            raise ToolkitMissingError(f"{TOOLKIT_ENV}={value} is neither a virtualenv nor a Python; {MAKE_HINT}")
        return python
    if importlib.util.find_spec("rknn") is not None:
        return Path(sys.executable)
    raise ToolkitMissingError(f"rknn-toolkit2 is not installed here and {TOOLKIT_ENV} is not set; {MAKE_HINT}")


class ToolkitProcess:
    """A running worker; :attr:`version` is the toolkit's version, asked at start, so a
    toolkit that does not import fails here with its reason."""

    def __init__(self, python: Path) -> None:
        self._folder = Path(tempfile.mkdtemp(prefix="hclt-rknn-toolkit-"))
        self.log_path = self._folder / "toolkit.log"
        self._log = self.log_path.open("wb")
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        # Run from a copy in the worker's own folder: a script's folder comes first on
        # its sys.path, and hclt_cli/runtime/onnx.py would shadow the onnx package there.
        script = shutil.copy(toolkit_worker.__file__, self._folder / "toolkit_worker.py")
        try:
            self._process = subprocess.Popen(
                [str(python), str(script)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=self._log,
                cwd=self._folder,
                env=env,
            )
        except OSError as err:
            self._log.close()
            shutil.rmtree(self._folder, ignore_errors=True)
            raise ToolkitMissingError(f"cannot start {python}: {err.strerror or err}; {MAKE_HINT}") from None
        self._lock = threading.Lock()
        try:
            self.version = str(self.request({"op": "version"}))
        except ToolkitError as err:
            self.close()
            raise ToolkitMissingError(f"rknn-toolkit2 does not start with {python} ({err}); {MAKE_HINT}") from None

    def request(self, message: dict[str, Any]) -> Any:
        """Send one request and return its value; a toolkit exception or a dead worker
        is a :class:`ToolkitError` with the toolkit's words."""
        with self._lock:
            stdin, stdout = self._pipes()
            try:
                toolkit_worker.write_message(stdin, message)
                reply = toolkit_worker.read_message(stdout)
            except (EOFError, BrokenPipeError, OSError):
                code = self._process.wait()
                raise ToolkitError(f"the toolkit's worker ended (exit status {code}): {self.last_line()}") from None
        if "error" in reply:
            raise ToolkitError(str(reply["error"]).splitlines()[0])
        return reply["value"]

    def rknn_class(self) -> Callable[..., RemoteRKNN]:
        """A callable made like ``rknn.api.RKNN`` (``(verbose=False)``) that makes
        objects in this worker."""
        return functools.partial(RemoteRKNN, self)

    def log_offset(self) -> int:
        """Where the log ends now, for :meth:`errors_since`."""
        self._log.flush()
        return self.log_path.stat().st_size

    def errors_since(self, offset: int) -> list[str]:
        """The toolkit's error lines (``E ...``, first line of each) logged after
        ``offset``, without their colour codes."""
        with self.log_path.open("rb") as log:
            log.seek(offset)
            text = _ANSI.sub("", log.read().decode(errors="replace"))
        return [line.strip() for line in text.splitlines() if line.startswith("E ")]

    def last_line(self) -> str:
        """The last non-empty line of the log (why a worker died)."""
        text = _ANSI.sub("", self.log_path.read_text(errors="replace"))
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        return lines[-1] if lines else "no output"

    def close(self) -> None:
        """End the worker (closing its input ends it) and remove its folder."""
        if self._process.stdin is not None and not self._process.stdin.closed:
            self._process.stdin.close()
        try:
            self._process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        if self._process.stdout is not None:
            self._process.stdout.close()
        self._log.close()
        shutil.rmtree(self._folder, ignore_errors=True)

    def __enter__(self) -> ToolkitProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _pipes(self) -> tuple[IO[bytes], IO[bytes]]:
        stdin, stdout = self._process.stdin, self._process.stdout
        if stdin is None or stdout is None or stdin.closed:
            raise ToolkitError("the toolkit's worker was closed")
        return stdin, stdout


class RemoteRKNN:
    """One ``rknn.api.RKNN`` in the worker; each method is the toolkit's, called there
    with the same arguments (arrays travel as ``.npy``)."""

    def __init__(self, process: ToolkitProcess, verbose: bool = False) -> None:
        self._process = process
        self._handle = process.request({"op": "new", "kwargs": {"verbose": verbose}})

    def _call(self, method: str, **kwargs: Any) -> Any:
        """The method's value; a failure status (the toolkit returns -1 and logs why) is
        raised as a :class:`ToolkitError` with the error lines it logged meanwhile."""
        offset = self._process.log_offset()
        value = self._process.request({"op": "call", "handle": self._handle, "method": method, "kwargs": kwargs})
        if isinstance(value, int) and not isinstance(value, bool) and value != 0:
            said = "; ".join(self._process.errors_since(offset)) or "it logged no error"
            raise ToolkitError(f"{method} returned {value}: {said}")
        return value

    def config(self, **kwargs: Any) -> Any:
        return self._call("config", **kwargs)

    def load_onnx(self, **kwargs: Any) -> Any:
        return self._call("load_onnx", **kwargs)

    def build(self, **kwargs: Any) -> Any:
        return self._call("build", **kwargs)

    def export_rknn(self, export_path: str) -> Any:
        return self._call("export_rknn", export_path=export_path)

    def accuracy_analysis(self, **kwargs: Any) -> Any:
        return self._call("accuracy_analysis", **kwargs)

    def init_runtime(self, **kwargs: Any) -> Any:
        return self._call("init_runtime", **kwargs)

    def inference(self, **kwargs: Any) -> Any:
        return self._call("inference", **kwargs)

    def get_sdk_version(self) -> Any:
        return self._call("get_sdk_version")

    def release(self) -> None:
        self._call("release")


_shared: dict[int, ToolkitProcess] = {}
_shared_lock = threading.Lock()


def shared_toolkit() -> ToolkitProcess:
    """This process's worker for the simulator backend, started on first use and ended
    at exit; a forked or spawned evaluation worker gets its own."""
    with _shared_lock:
        process = _shared.get(os.getpid())
        if process is None:
            process = ToolkitProcess(toolkit_python())
            _shared[os.getpid()] = process
            atexit.register(process.close)
        return process
