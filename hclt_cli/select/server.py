"""``hclt track SOURCE --select [HOST:]PORT``: the first box(es) drawn in a browser.

Trackers that open a desktop window for the first box fail over SSH and on boards
without a screen. hclt serves a small page instead (the standard library's HTTP server,
the page and its script shipped in this package, nothing fetched from elsewhere): it
shows the frame to draw on — for a camera a frozen recent frame, with a button that takes
a newer one — and the user draws one box per target with a mouse or a finger and starts
the run. From then on the same page shows the run's state (frames, FPS, each target's
state) until it ends. Any browser that reaches the port will do; none is needed on the
machine itself.

The server runs on a thread of its own; the command's thread waits in
:meth:`SelectionServer.wait_for_selection`, where it also takes the newer frames a page
asks for (the source belongs to that thread). A selection is checked before it is
accepted — every box must have an area and lie mostly inside the frame — and one that
fails is refused with one message on the page, which the user can then redraw; nothing
has been written. A page closed before the run started ends the command with one
message, after a short grace in which a reloaded page would have come back.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

import cv2
import numpy as np

from hclt_cli.errors import InputError, OutputError
from hclt_cli.geometry import Box, box_from_values
from hclt_cli.io.address import address_family, shown_host
from hclt_cli.io.draw import draw_targets
from hclt_cli.loop.record import FrameRecord

STATIC = {"/": ("page.html", "text/html; charset=utf-8"), "/page.js": ("page.js", "text/javascript; charset=utf-8"),
          "/page.css": ("page.css", "text/css; charset=utf-8")}
"""The page's files, shipped in this package."""
CLOSE_GRACE_S = 2.0
"""How long a closed page may take to come back (a reload) before the command ends."""
END_SEEN_WAIT_S = 3.0
"""How long the end of a run waits for an open page to fetch the final state."""
MAX_TARGETS = 16
"""Boxes a selection may hold."""
MAX_BODY = 64 * 1024
"""The largest request body read (a selection is a few hundred bytes)."""


class SelectionClosed(InputError):
    """The page was closed before the run started."""


@dataclass(frozen=True, slots=True)
class Selection:
    """What the user started the run with: one box per target, drawn on ``frame``."""

    boxes: tuple[Box, ...]
    frame: Any
    """The frame the boxes were drawn on (the source's frame object)."""


Check = Callable[[Sequence[Box], np.ndarray], None]
"""Raises :class:`InputError` for a selection that cannot start a run."""


class SelectionServer:
    """The selection page on ``host:port`` (port 0 takes a free one; :attr:`url` has the
    port bound). ``frame`` is the source's first frame (with ``.image``); ``newer``, for
    live input, returns a more recent one (None when the source ended); ``check`` vets a
    selection."""

    def __init__(self, host: str, port: int, frame: Any, *, check: Check,
                 newer: Callable[[], Any | None] | None = None) -> None:
        self._frame = frame
        self._jpeg = _jpeg(frame.image)
        self._version = 1
        self._check = check
        self._newer = newer
        self._lock = threading.Lock()
        self._events: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._pages: set[str] = set()
        self._next_page = 0
        self._status: dict[str, Any] = {"phase": "selecting"}
        self._latest: tuple[np.ndarray, tuple[FrameRecord, ...]] | None = None
        self._end_seen = threading.Event()
        shown = shown_host(host)
        try:
            self._httpd = _PageServer((host, port), _handler(self))
        except OSError as err:
            raise OutputError(f"--select {shown}:{port}: cannot serve there: {err.strerror or err}") from None
        self._httpd.daemon_threads = True
        self.url = f"http://{shown}:{self._httpd.server_address[1]}/"
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="hclt-select", daemon=True)
        self._thread.start()

    # -- the command's side --------------------------------------------------------------

    def wait_for_selection(self) -> Selection:
        """Block until a page starts the run with a selection that passed the check;
        take newer frames as pages ask. Raises :class:`SelectionClosed` when every page
        was closed and none came back within :data:`CLOSE_GRACE_S`."""
        closed_at: float | None = None
        while True:
            try:
                kind, payload = self._events.get(timeout=0.1)
            except queue.Empty:
                with self._lock:
                    if self._pages:
                        closed_at = None
                    elif closed_at is not None and time.monotonic() - closed_at >= CLOSE_GRACE_S:
                        raise SelectionClosed("the selection page was closed before the run started; "
                                              "nothing was written") from None
                continue
            if kind == "start":
                with self._lock:
                    self._status = {**self._status, "phase": "starting"}
                return payload
            if kind == "closed":
                closed_at = time.monotonic()
            elif kind == "newer":
                self._take_newer(payload)

    def _take_newer(self, done: threading.Event) -> None:
        try:
            frame = self._newer() if self._newer is not None else None
            if frame is not None:
                jpeg = _jpeg(frame.image)
                with self._lock:
                    self._frame, self._jpeg, self._version = frame, jpeg, self._version + 1
        finally:
            done.set()

    def publish(self, status: dict[str, Any], image: np.ndarray, records: Sequence[FrameRecord]) -> None:
        """The run's state for the page (``phase`` running), replaced as a whole, with the
        frame it was tracked on and its records: the page's picture is drawn from them
        only when a page asks, on the server's thread."""
        with self._lock:
            self._status = {**status, "phase": "running"}
            self._latest = (image, tuple(records))

    def finish(self, end_reason: str, final: dict[str, Any]) -> None:
        """The run ended: the page shows ``end_reason`` with the ``final`` state. Waits
        (at most :data:`END_SEEN_WAIT_S`) until an open page has fetched it."""
        with self._lock:
            self._status = {**final, "phase": "ended", "end_reason": end_reason}
            self._end_seen.clear()
            waiting = bool(self._pages)
        if waiting:
            self._end_seen.wait(END_SEEN_WAIT_S)

    def close(self) -> None:
        """Stop serving (idempotent)."""
        if self._thread.is_alive():
            self._httpd.shutdown()
            self._thread.join()
        self._httpd.server_close()

    # -- the page's side (server threads) ------------------------------------------------

    def session(self) -> dict[str, Any]:
        """A page opened: its id and what it draws on."""
        with self._lock:
            self._next_page += 1
            page = f"p{self._next_page}"
            self._pages.add(page)
            return {"page": page, **self._frame_info()}

    def status(self) -> dict[str, Any]:
        with self._lock:
            status = {**self._status, **self._frame_info()}
            if status["phase"] == "ended":
                self._end_seen.set()
            return status

    def frame_jpeg(self) -> bytes:
        with self._lock:
            return self._jpeg

    def live_jpeg(self) -> bytes:
        """The last tracked frame with every target drawn on it (the selection frame
        until the run has tracked one)."""
        with self._lock:
            latest = self._latest
        if latest is None:
            return self.frame_jpeg()
        return _jpeg(draw_targets(*latest))

    def page_closed(self, page: str) -> None:
        with self._lock:
            known = page in self._pages
            self._pages.discard(page)
            phase = self._status["phase"]
        if known and phase == "selecting":
            self._events.put(("closed", page))

    def ask_newer(self) -> None:
        """Have the command's thread take a newer frame; returns once it has (or gave up)."""
        done = threading.Event()
        self._events.put(("newer", done))
        done.wait(10.0)

    def start(self, body: Any) -> None:
        """A page asks to start with ``body`` (``{"boxes": [[x, y, w, h], ...], "version": n}``).
        Raises :class:`InputError` with the message for the page when it cannot."""
        with self._lock:
            if self._status["phase"] != "selecting":
                raise InputError("the run has already started")
            frame, version = self._frame, self._version
        boxes = parse_boxes(body)
        if isinstance(body, dict) and body.get("version", version) != version:
            raise InputError("a newer frame was taken since these boxes were drawn; draw them again")
        self._check(boxes, frame.image)
        with self._lock:
            if self._status["phase"] != "selecting":
                raise InputError("the run has already started")
            self._status = {**self._status, "phase": "starting"}
        self._events.put(("start", Selection(boxes, frame)))

    def _frame_info(self) -> dict[str, Any]:
        h, w = self._frame.image.shape[:2]
        return {"width": w, "height": h, "version": self._version, "live": self._newer is not None}


def parse_boxes(body: Any) -> tuple[Box, ...]:
    """The boxes of a start request; an :class:`InputError` naming what is wrong."""
    raw = body.get("boxes") if isinstance(body, dict) else None
    if not isinstance(raw, list) or not raw:
        raise InputError("draw at least one box before starting")
    if len(raw) > MAX_TARGETS:
        raise InputError(f"at most {MAX_TARGETS} targets, got {len(raw)} boxes")
    boxes = []
    for n, values in enumerate(raw, start=1):
        try:
            if not isinstance(values, list) or isinstance(values, bool) or any(isinstance(v, bool) for v in values):
                raise ValueError(f"expected [x, y, w, h], got {json.dumps(values)}")
            boxes.append(box_from_values(values, json.dumps(values)))
        except ValueError as err:
            raise InputError(f"box {n}: {err}") from None
    return tuple(boxes)


def _jpeg(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise OutputError("cannot encode the frame for the selection page")
    return data.tobytes()


class _PageServer(ThreadingHTTPServer):
    """The page's HTTP server, quiet about a browser that goes away mid-request (the
    terminal shows the run, and a tab closed is no error of it). An IPv6 address (``::1``,
    given as ``[::1]:PORT``) gets an IPv6 socket: the standard library's server is IPv4
    only, and refused it with "Address family not supported"."""

    def __init__(self, address: tuple[str, int], handler: type[BaseHTTPRequestHandler]) -> None:
        self.address_family = address_family(address[0])
        super().__init__(address, handler)

    def handle_error(self, request: Any, client_address: Any) -> None:
        error = sys.exc_info()[1]
        if not isinstance(error, ConnectionError):
            sys.stderr.write(f"hclt: the selection page could not answer {client_address[0]}: {error!r}\n")


class _BadBody(Exception):
    """A request whose body cannot be read: answered with ``status`` and ``message``."""

    def __init__(self, status: HTTPStatus, message: str) -> None:
        super().__init__(message)
        self.status = status


def _static(name: str) -> bytes:
    return resources.files("hclt_cli.select").joinpath(name).read_bytes()


def _handler(server: SelectionServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "hclt-select"

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base's name
            """Quiet: the terminal shows the run's progress, not requests."""

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            if path in STATIC:
                name, kind = STATIC[path]
                self._send(HTTPStatus.OK, _static(name), kind)
            elif path == "/frame.jpg":
                self._send(HTTPStatus.OK, server.frame_jpeg(), "image/jpeg")
            elif path == "/live.jpg":
                self._send(HTTPStatus.OK, server.live_jpeg(), "image/jpeg")
            elif path == "/status":
                self._json(HTTPStatus.OK, server.status())
            else:
                self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

        def do_POST(self) -> None:
            path = self.path.split("?", 1)[0]
            try:
                body = self._body()
            except _BadBody as err:
                self._json(err.status, {"error": str(err)})
                return
            if path == "/session":
                self._json(HTTPStatus.OK, server.session())
            elif path == "/closed":
                server.page_closed(str(body.get("page", "")) if isinstance(body, dict) else "")
                self._json(HTTPStatus.OK, {})
            elif path == "/newer":
                server.ask_newer()
                self._json(HTTPStatus.OK, server.status())
            elif path == "/start":
                try:
                    server.start(body)
                except InputError as err:
                    self._json(HTTPStatus.BAD_REQUEST, {"error": str(err)})
                    return
                self._json(HTTPStatus.OK, {"started": True})
            else:
                self._json(HTTPStatus.NOT_FOUND, {"error": "not found"})

        def _body(self) -> Any:
            """The request's JSON (None where it is not JSON the page would send)."""
            text = self.headers.get("Content-Length") or "0"
            length = int(text) if text.isdigit() else -1
            if length < 0:
                raise _BadBody(HTTPStatus.BAD_REQUEST, f"Content-Length {text!r} is not a length")
            if length > MAX_BODY:
                raise _BadBody(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"a body of {length} bytes; at most {MAX_BODY}")
            data = self.rfile.read(length) if length else b""
            try:
                return json.loads(data) if data else {}
            except (ValueError, UnicodeDecodeError, RecursionError):
                return None

        def _json(self, status: HTTPStatus, value: dict[str, Any]) -> None:
            self._send(status, json.dumps(value, allow_nan=False).encode(), "application/json")

        def _send(self, status: HTTPStatus, data: bytes, kind: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(data)

    return Handler
