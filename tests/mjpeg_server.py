"""An MJPEG-over-HTTP stream on loopback: the stand-in camera of the live tests."""

from __future__ import annotations

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

BOUNDARY = "hcltframe"


def jpegs_of(frames: list[np.ndarray], quality: int = 90) -> list[bytes]:
    return [cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes() for f in frames]


class MjpegServer:
    """Serves ``jpegs`` as one ``multipart/x-mixed-replace`` stream.

    Without ``fps`` the frames go as fast as the connection takes them, waiting for the
    reader, not on the wall clock: a test reads them on a clock of its own
    (``io_clocks.CameraClock``), which gives the camera its rate, and loses none to the
    machine's speed. With ``fps`` they are paced on the wall clock, for a test that needs a
    camera that keeps running while something else happens (a person at the selection
    page).

    The first connection ends after ``drop_after`` frames (a flaky camera); the next one
    carries on from there. After the last frame the server shuts itself down, so the
    client's reconnections are refused, as when a camera dies.
    """

    def __init__(self, jpegs: list[bytes], fps: float | None = None, drop_after: int | None = None) -> None:
        self.jpegs, self.fps, self.drop_after = jpegs, fps, drop_after
        self.connections = 0
        self.sent = 0
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/stream.mjpg"

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:
                server.connections += 1
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.end_headers()
                start, first = time.monotonic(), server.sent
                try:
                    while server.sent < len(server.jpegs):
                        if server.connections == 1 and server.sent == server.drop_after:
                            return
                        if server.fps is not None:
                            time.sleep(max(0.0, start + (server.sent - first) / server.fps - time.monotonic()))
                        jpeg = server.jpegs[server.sent]
                        self.wfile.write(
                            f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                            f"Content-Length: {len(jpeg)}\r\n\r\n".encode() + jpeg + b"\r\n"
                        )
                        server.sent += 1
                except (BrokenPipeError, ConnectionResetError):
                    return
                threading.Thread(target=server.close, daemon=True).start()

        return Handler

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
