"""Downloading against a local HTTP server: resume, restarts, refusals and failures.

Nothing here touches the internet. :class:`FileServer` serves fabricated bytes on
127.0.0.1 with ``Range`` support and can be told, per path, to cut the connection
mid-file, ignore or refuse ranges, answer an error status, or stall.
"""

from __future__ import annotations

import hashlib
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import hclt_process
import pytest

from hclt_cli.errors import ModelCorruptError
from hclt_cli.modelstore.download import DownloadError, DownloadPolicy
from hclt_cli.modelstore.manifest import load_manifest
from hclt_cli.modelstore.pull import pull_model
from hclt_cli.modelstore.store import ModelStore, NotDownloadableError

FAST = DownloadPolicy(timeout_s=2.0, attempts=3, backoff_s=0.0)
DATA = {"backbone.onnx": os.urandom(300_000), "head.onnx": os.urandom(70_000)}


class _Server(ThreadingHTTPServer):
    """The test server: a client that hangs up mid-response (the tests of stalled and
    cut downloads do so on purpose) is expected, so it is not printed as a traceback
    from the server's thread, which can outlive the test that made the client go."""

    def handle_error(self, request, client_address) -> None:
        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


class FileServer:
    """Fabricated files over HTTP, with scripted misbehaviour; records every request."""

    def __init__(self) -> None:
        self.files: dict[str, bytes] = {}
        self.requests: list[tuple[str, str | None]] = []  # (path, Range header)
        self.cut_after: dict[str, int] = {}  # next response to path stops after N body bytes
        self.statuses: dict[str, list[int]] = {}  # next responses to path: these error codes
        self.ignore_range: set[str] = set()
        self.refuse_range: set[str] = set()
        self.stall_s = 0.0
        self._httpd = _Server(("127.0.0.1", 0), self._handler())
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self._httpd.server_address[1]}"

    def ranges(self, path: str) -> list[str | None]:
        return [r for p, r in self.requests if p == path]

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:
                pass

            def do_GET(self) -> None:
                path, wanted = self.path, self.headers.get("Range")
                server.requests.append((path, wanted))
                time.sleep(server.stall_s)
                if server.statuses.get(path):
                    self.send_error(server.statuses[path].pop(0))
                    return
                if path not in server.files:
                    self.send_error(404)
                    return
                data = server.files[path]
                if wanted and path in server.refuse_range:
                    self.send_error(416)
                    return
                start = 0
                if wanted and path not in server.ignore_range:
                    start = int(wanted.removeprefix("bytes=").split("-")[0])
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                else:
                    self.send_response(200)
                body = data[start:]
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                cut = server.cut_after.pop(path, None)
                self.wfile.write(body if cut is None else body[:cut])
                if cut is not None:
                    self.wfile.flush()
                    self.connection.shutdown(socket.SHUT_RDWR)
                    self.close_connection = True

        return Handler

    def __enter__(self) -> FileServer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()


@pytest.fixture
def server() -> Iterator[FileServer]:
    with FileServer() as srv:
        for name, data in DATA.items():
            srv.files[f"/demo/{name}"] = data
        yield srv


def manifest_text(models: dict[str, tuple[dict[str, bytes], str | None]]) -> str:
    """A manifest of ``{name: (files, url base)}``; a None base makes it not downloadable."""
    lines = ["schema = 1"]
    for name, (files, url_base) in models.items():
        lines += [
            f"[models.{name}]",
            'tracker = "Demo"\nlicence = "MIT"\nlicence_url = "https://example.invalid/L"',
            f'repo = "example/demo"\ncommit = "{"0" * 40}"',
        ]
        for file_name, data in files.items():
            lines += [
                f"[[models.{name}.files]]",
                f'name = "{file_name}"\nsize = {len(data)}',
                f'sha256 = "{hashlib.sha256(data).hexdigest()}"',
                'inputs = [{ name = "x", dtype = "float32", shape = [1] }]',
                'outputs = [{ name = "y", dtype = "float32", shape = [1] }]',
            ]
            if url_base:
                lines.append(f'url = "{url_base}/{name}/{file_name}"')
    return "\n".join(lines) + "\n"


@pytest.fixture
def manifest_path(tmp_path: Path, server: FileServer) -> Path:
    path = tmp_path / "manifest.toml"
    path.write_text(manifest_text({"demo": (DATA, server.url), "conv": (DATA, None)}))
    return path


@pytest.fixture
def store(tmp_path: Path, manifest_path: Path) -> ModelStore:
    return ModelStore(cache_dir=tmp_path / "cache", manifest=load_manifest(manifest_path))


def cached(store: ModelStore, name: str) -> Path:
    return store.cache_dir / "demo" / name


# --- the happy path ------------------------------------------------------------------------


def test_pull_then_files_verifies(store: ModelStore, server: FileServer) -> None:
    seen: list[tuple[str, int, int]] = []
    outcomes = pull_model(store, "demo", policy=FAST, progress=lambda *a: seen.append(a))
    assert [o.action for o in outcomes] == ["downloaded", "downloaded"]
    files = store.files("demo")
    assert files["backbone"].read_bytes() == DATA["backbone.onnx"]
    assert files["head"].read_bytes() == DATA["head.onnx"]
    assert seen[0] == ("demo/backbone.onnx", 0, 300_000) and seen[-1] == (
        "demo/head.onnx",
        70_000,
        70_000,
    )
    assert not list(store.cache_dir.rglob("*.part"))


def test_verified_files_are_skipped_and_force_refetches(
    store: ModelStore, server: FileServer
) -> None:
    pull_model(store, "demo", policy=FAST)
    assert [o.action for o in pull_model(store, "demo", policy=FAST)] == ["kept", "kept"]
    assert len(server.requests) == 2
    assert [o.action for o in pull_model(store, "demo", force=True, policy=FAST)] == [
        "downloaded"
    ] * 2
    assert len(server.requests) == 4


def test_model_verified_in_model_dir_is_not_fetched(
    tmp_path: Path, manifest_path: Path, server: FileServer
) -> None:
    model_dir = tmp_path / "models"
    (model_dir / "demo").mkdir(parents=True)
    for name, data in DATA.items():
        (model_dir / "demo" / name).write_bytes(data)
    store = ModelStore(model_dir, tmp_path / "cache", load_manifest(manifest_path))
    assert {o.action for o in pull_model(store, "demo", policy=FAST)} == {"in model-dir"}
    assert server.requests == []


def test_mirror_replaces_the_upstream_url(store: ModelStore, server: FileServer) -> None:
    for name, data in DATA.items():
        server.files[f"/mirror/demo/{name}"] = data
    pull_model(store, "demo", mirror=f"{server.url}/mirror/", policy=FAST)
    assert {p for p, _ in server.requests} == {
        "/mirror/demo/backbone.onnx",
        "/mirror/demo/head.onnx",
    }


# --- resuming ------------------------------------------------------------------------------


def test_cut_connection_is_resumed_with_range(store: ModelStore, server: FileServer) -> None:
    server.cut_after["/demo/backbone.onnx"] = 120_000
    pull_model(store, "demo", policy=FAST)
    assert server.ranges("/demo/backbone.onnx") == [None, "bytes=120000-"]
    assert cached(store, "backbone.onnx").read_bytes() == DATA["backbone.onnx"]


def test_part_left_by_an_earlier_run_is_resumed(store: ModelStore, server: FileServer) -> None:
    part = cached(store, "backbone.onnx.part")
    part.parent.mkdir(parents=True)
    part.write_bytes(DATA["backbone.onnx"][:50_000])
    pull_model(store, "demo", policy=FAST)
    assert server.ranges("/demo/backbone.onnx") == ["bytes=50000-"]
    assert cached(store, "backbone.onnx").read_bytes() == DATA["backbone.onnx"]


def test_server_ignoring_range_restarts_from_zero(store: ModelStore, server: FileServer) -> None:
    part = cached(store, "backbone.onnx.part")
    part.parent.mkdir(parents=True)
    part.write_bytes(DATA["backbone.onnx"][:50_000])
    server.ignore_range.add("/demo/backbone.onnx")
    pull_model(store, "demo", policy=FAST)
    assert server.ranges("/demo/backbone.onnx") == ["bytes=50000-"]
    assert cached(store, "backbone.onnx").read_bytes() == DATA["backbone.onnx"]


def test_416_drops_the_part_and_starts_over(store: ModelStore, server: FileServer) -> None:
    part = cached(store, "backbone.onnx.part")
    part.parent.mkdir(parents=True)
    part.write_bytes(DATA["backbone.onnx"][:50_000])
    server.refuse_range.add("/demo/backbone.onnx")
    pull_model(store, "demo", policy=FAST)
    assert server.ranges("/demo/backbone.onnx") == ["bytes=50000-", None]
    assert cached(store, "backbone.onnx").read_bytes() == DATA["backbone.onnx"]


def test_stale_part_that_fails_verification_is_refetched(
    store: ModelStore, server: FileServer
) -> None:
    part = cached(store, "backbone.onnx.part")
    part.parent.mkdir(parents=True)
    part.write_bytes(b"\0" * 50_000)
    pull_model(store, "demo", policy=FAST)
    assert server.ranges("/demo/backbone.onnx") == ["bytes=50000-", None]
    assert cached(store, "backbone.onnx").read_bytes() == DATA["backbone.onnx"]


def test_transient_server_error_is_retried(store: ModelStore, server: FileServer) -> None:
    server.statuses["/demo/head.onnx"] = [503]
    pull_model(store, "demo", policy=FAST)
    assert server.ranges("/demo/head.onnx") == [None, None]


# --- refusals and failures -----------------------------------------------------------------


def test_wrong_bytes_are_refused_and_deleted(store: ModelStore, server: FileServer) -> None:
    server.files["/demo/head.onnx"] = os.urandom(70_000)
    with pytest.raises(ModelCorruptError, match=r"sha256 mismatch.*refused it and deleted"):
        pull_model(store, "demo", policy=FAST)
    assert not cached(store, "head.onnx").exists()
    assert not cached(store, "head.onnx.part").exists()


def test_oversized_body_is_refused(store: ModelStore, server: FileServer) -> None:
    server.files["/demo/head.onnx"] = DATA["head.onnx"] + os.urandom(500_000)
    with pytest.raises(ModelCorruptError, match="too large"):
        pull_model(store, "demo", policy=FAST)
    assert not list((store.cache_dir / "demo").glob("head.onnx*"))


def test_404_fails_at_once_with_the_url(store: ModelStore, server: FileServer) -> None:
    del server.files["/demo/head.onnx"]
    with pytest.raises(
        DownloadError, match=r"HTTP 404 .*/demo/head\.onnx|/demo/head\.onnx.*HTTP 404"
    ):
        pull_model(store, "demo", policy=FAST)
    assert server.ranges("/demo/head.onnx") == [None]


def test_unreachable_server_fails_after_the_attempts(store: ModelStore) -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        dead = f"http://127.0.0.1:{sock.getsockname()[1]}"
    with pytest.raises(DownloadError, match="after 3 failed attempts: Connection refused"):
        pull_model(store, "demo", mirror=dead, policy=FAST)


def test_stalled_server_times_out(store: ModelStore, server: FileServer) -> None:
    server.stall_s = 0.5
    policy = DownloadPolicy(timeout_s=0.1, attempts=2, backoff_s=0.0)
    with pytest.raises(DownloadError, match=r"timed out after 0\.1 s"):
        pull_model(store, "demo", policy=policy)


def test_hand_converted_model_cannot_be_pulled(store: ModelStore) -> None:
    with pytest.raises(NotDownloadableError, match=r"cannot be downloaded.*--model-dir"):
        pull_model(store, "conv", policy=FAST)


# --- through the command line --------------------------------------------------------------


def hclt(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return hclt_process.hclt_here(*args, env=env, clean=True)


def test_cli_pull_downloads_and_verifies(
    tmp_path: Path, manifest_path: Path, server: FileServer
) -> None:
    env = {"HCLT_MANIFEST": str(manifest_path), "HCLT_CACHE_DIR": str(tmp_path / "cache")}
    result = hclt(["models", "pull", "--all"], env)
    assert result.returncode == 0, result.stderr
    assert "demo/backbone.onnx: downloaded, verified" in result.stdout
    assert "conv: skipped (not downloadable" in result.stdout
    again = hclt(["models", "pull", "demo"], env)
    assert again.returncode == 0 and "already verified" in again.stdout
    assert hclt(["models", "verify", "demo"], env).returncode == 0


def test_cli_pull_failure_is_one_line(
    tmp_path: Path, manifest_path: Path, server: FileServer
) -> None:
    env = {
        "HCLT_MANIFEST": str(manifest_path),
        "HCLT_CACHE_DIR": str(tmp_path / "cache"),
        "HCLT_MODEL_MIRROR": f"{server.url}/nowhere",
    }
    for args in (["demo"], ["conv"], []):
        result = hclt(["models", "pull", *args, "--retries", "0"], env)
        assert result.returncode == 2
        assert result.stderr.count("\n") == 1 and result.stderr.startswith("hclt: error: ")
        assert "Traceback" not in result.stderr
