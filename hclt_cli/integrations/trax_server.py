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

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from hclt_cli.api import TrackerHandle
from hclt_cli.errors import InputError
from hclt_cli.eval.datasets import read_frame

TRAX_ENV = "TRAX"
"""Set by a TraX client (the VOT toolkit) for the process it starts."""


def serve(open_tracker: Callable[[], TrackerHandle], name: str) -> int:
    """Answer TraX requests on stdin/stdout until the client quits; returns the number of
    frames tracked. ``open_tracker`` makes a new tracker for each ``initialize``; the
    first is made before the handshake, so that a bad tracker name or a missing model is
    an error of the command, not of the session."""
    trax = _trax()
    fresh: TrackerHandle | None = open_tracker()
    server = trax.Server([trax.Region.RECTANGLE, trax.Region.POLYGON], [trax.Image.PATH],
                         tracker_name=name, tracker_family="hclt",
                         tracker_description="hclt's tracker " + name)
    handle: TrackerHandle | None = None
    frames = 0
    try:
        while True:
            request = server.wait()
            if request.type == trax.TraxStatus.QUIT:
                break
            image = read_frame(Path(request.image[trax.ImageChannel.COLOR].path()))
            if request.type == trax.TraxStatus.INITIALIZE:
                if handle is not None:
                    handle.close()
                region, _ = request.objects[0]
                handle, fresh = fresh or open_tracker(), None
                update = handle.init(image, region_bounds(region))
            else:
                assert handle is not None, "a TraX client sends initialize before frame"
                update = handle.update(image)
                frames += 1
            box = update.box
            server.status([(trax.Rectangle.create(box.x, box.y, box.w, box.h),
                            {"confidence": f"{update.score:.6f}"})])
    finally:
        for tracker in (handle, fresh):
            if tracker is not None:
                tracker.close()
        server.quit()
    return frames


def region_bounds(region: Any) -> tuple[float, float, float, float]:
    """``(x, y, w, h)`` of a TraX rectangle, or of a polygon's axis-aligned bounds."""
    if region.type == "rectangle":
        x, y, w, h = region.bounds()
        return float(x), float(y), float(w), float(h)
    points: Iterable[tuple[float, float]] = region
    xs, ys = zip(*points, strict=True)
    return float(min(xs)), float(min(ys)), float(max(xs) - min(xs)), float(max(ys) - min(ys))


def _trax() -> Any:
    try:
        import trax
    except ImportError:
        raise InputError("hclt trax needs the TraX library: pip install 'hclt[trax]'") from None
    return trax
