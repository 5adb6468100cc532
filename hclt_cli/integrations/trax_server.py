"""hclt as a TraX tracker, so that the VOT toolkit (and any other TraX client) runs it
like the trackers it was written for: ``pip install 'hclt[trax]'``, then a
``trackers.ini`` entry whose command is ``hclt trax`` (``hclt trax --ini`` prints one).

The client starts the tracker process and speaks TraX on its standard input and output;
nothing else may be written to standard output while it does, and the VOT toolkit folds
standard error into the same stream, so the server writes neither. Each ``initialize``
request starts a fresh tracker at the request's region (a rectangle, or a polygon's
bounding box); each ``frame`` request is answered with the tracked box as a rectangle
and the tracker's confidence as the ``confidence`` property, which the toolkit's
long-term analyses (precision/recall over confidence thresholds) read. While a hybrid
reports its target LOST, that confidence is 0.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from hclt_cli.api import TrackerHandle
from hclt_cli.errors import HcltError, InputError, first_line
from hclt_cli.eval.datasets import read_frame

TRAX_ENV = "TRAX"
"""Set by a TraX client (the VOT toolkit) for the process it starts."""
CLIENT_GONE = "the TraX client closed the connection or sent what is not TraX"


class Refused(Exception):
    """A request the tracker could not answer (a region outside the image, an image that
    cannot be read): the session was ended with the reason in the protocol's quit
    message, which is where a TraX client reads it."""


class StdinRelay:
    """Standard input handed to libtrax through a pipe of hclt's own, so that the client's
    end of the stream always reaches the server as a message.

    libtrax's wait for a request reads standard input and, in some states (after a
    client's stray ``hello``), reads on past its end forever: an empty read at a time, a
    core at 100 %, no error and no return. So a thread relays the client's bytes into a
    pipe that libtrax reads instead of the real standard input (file descriptor 0 is made
    the pipe's end for as long as the relay runs), and at the client's end of input —
    unless its last message was a ``quit`` — writes a ``quit`` of its own and says so
    (:attr:`cut`): the wait then returns, and the session ends as for a client gone.
    """

    QUIT = b"\n@@TRAX:quit\n"
    """A TraX quit, after a newline that ends whatever partial line came before it."""

    def __init__(self) -> None:
        self.cut = threading.Event()
        """Set before the relay's own quit is written: the client ended its input without one."""
        self._client = -1
        self._pipe_in = -1
        self._stdin = -1

    def __enter__(self) -> StdinRelay:
        self._stdin = os.dup(0)
        self._client = os.dup(0)
        pipe_out, self._pipe_in = os.pipe()
        os.dup2(pipe_out, 0)
        os.close(pipe_out)
        threading.Thread(target=self._relay, name="hclt-trax-stdin", daemon=True).start()
        return self

    def __exit__(self, *exc: object) -> None:
        """Standard input back as it was. The relay may still be reading the client's end
        (a read no one can interrupt), so that descriptor stays open with it until the
        process ends."""
        os.dup2(self._stdin, 0)
        os.close(self._stdin)

    def _relay(self) -> None:
        tail = b""
        try:
            while chunk := os.read(self._client, 65536):
                os.write(self._pipe_in, chunk)
                tail = (tail + chunk)[-512:]
            lines = [line for line in tail.split(b"\n") if line.strip()]
            if not (lines and lines[-1].startswith(b"@@TRAX:quit")):
                self.cut.set()
                os.write(self._pipe_in, self.QUIT)
        except OSError:  # the server has stopped reading: nobody to tell
            self.cut.set()
        finally:
            os.close(self._pipe_in)


def serve(open_tracker: Callable[[], TrackerHandle], name: str) -> int:
    """Answer TraX requests on stdin/stdout (through a :class:`StdinRelay`) until the
    client quits; returns the number of frames tracked."""
    with StdinRelay() as stdin:
        return _serve(open_tracker, name, stdin)


def _serve(open_tracker: Callable[[], TrackerHandle], name: str, stdin: StdinRelay) -> int:
    """Answer TraX requests on stdin/stdout until the client quits; returns the number of
    frames tracked. ``open_tracker`` makes a new tracker for each ``initialize``; the
    first is made before the handshake, so that a bad tracker name or a missing model is
    an error of the command, not of the session.

    A request that cannot be answered ends the session with its reason (:class:`Refused`);
    no client, a stream that is not TraX, or a client gone mid-session is an
    :class:`InputError`: there is no session left to say it in."""
    trax = _trax()
    fresh: TrackerHandle | None = open_tracker()
    handle: TrackerHandle | None = None
    server = None
    frames = 0
    try:
        try:
            server = trax.Server([trax.Region.RECTANGLE, trax.Region.POLYGON], [trax.Image.PATH],
                                 tracker_name=name, tracker_family="hclt",
                                 tracker_description="hclt's tracker " + name)
        except trax.TraxException as err:
            raise InputError(f"no TraX client on stdin/stdout ({first_line(err)})") from None
        while True:
            try:
                request = server.wait()
            except trax.TraxException:
                raise InputError(CLIENT_GONE) from None
            if request.type == trax.TraxStatus.QUIT:
                if stdin.cut.is_set():  # the relay's quit: the client's input ended without one
                    raise InputError(CLIENT_GONE)
                break
            try:
                image = read_frame(Path(request.image[trax.ImageChannel.COLOR].path()))
                if request.type == trax.TraxStatus.INITIALIZE:
                    if handle is not None:
                        handle.close()
                    region, _ = request.objects[0]
                    handle, fresh = fresh or open_tracker(), None
                    update = handle.init(image, region_bounds(region))
                elif handle is None:
                    raise InputError("a frame request before any initialize")
                else:
                    update = handle.update(image)
                    frames += 1
            except HcltError as err:
                _quit(server, first_line(err))
                server = None
                raise Refused(first_line(err)) from None
            box = update.box
            try:
                server.status([(trax.Rectangle.create(box.x, box.y, box.w, box.h),
                                {"confidence": f"{update.score:.6f}"})])
            except trax.TraxException:
                raise InputError("the TraX client left in the middle of the session") from None
    finally:
        for tracker in (handle, fresh):
            if tracker is not None:
                tracker.close()
        if server is not None:
            _quit(server)
    return frames


def _quit(server: Any, reason: str | None = None) -> None:
    """End the session (telling the client ``reason``), if the client is still there."""
    from trax import TraxException

    with contextlib.suppress(TraxException):
        server.quit(reason=reason)


def region_bounds(region: Any) -> tuple[float, float, float, float]:
    """``(x, y, w, h)`` of a TraX rectangle, or of a polygon's axis-aligned bounds; an
    :class:`InputError` for any other region (TraX makes a "special" one of a rectangle
    with a NaN in it)."""
    if region.type == "rectangle":
        x, y, w, h = region.bounds()
        return float(x), float(y), float(w), float(h)
    if region.type != "polygon":
        raise InputError(f"the region to start on is a TraX {region.type} region, not a rectangle or polygon")
    points: Iterable[tuple[float, float]] = region
    xs, ys = zip(*points, strict=True)
    return float(min(xs)), float(min(ys)), float(max(xs) - min(xs)), float(max(ys) - min(ys))


def _trax() -> Any:
    try:
        import trax
    except ImportError:
        raise InputError("hclt trax needs the TraX library: pip install 'hclt[trax]'") from None
    return trax
