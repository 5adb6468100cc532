"""Where a run's frames come from: the source opened from what the user typed, its first
frame read, the sampler in front of live input, and a file decoded ahead on a thread.
``hclt track``, ``hclt profile`` and the library's :func:`hclt_cli.api.track` open their
input here, so they read it the same way."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from typing import Any

from hclt_cli.errors import InputError
from hclt_cli.geometry import Box
from hclt_cli.params import HCLTParams

MIN_INSIDE = 0.5
"""Share of the init box that must lie inside the first frame."""
MIN_FRAME_SIDE = 2
"""Frames narrower or lower than this are refused: the RDs keep a box at least 2 px wide
with 2 px inside the frame (upstream's clip margin), which a 1-px frame cannot hold, so
the box they report there lies outside it."""


def check_init_box(box: Box, frame: Any) -> None:
    """An :class:`InputError` unless ``box`` has an area and lies mostly inside ``frame``: a
    target entering the view is a real case, a box outside it a typo."""
    h, w = frame.shape[:2]
    if min(w, h) < MIN_FRAME_SIDE:
        raise InputError(f"frames of {w}x{h} px are too small to track (at least {MIN_FRAME_SIDE} px each way)")
    text = ",".join(f"{v:g}" for v in box.as_tuple())
    if not box.is_finite() or box.w <= 0 or box.h <= 0:
        raise InputError(f"init box {text} has no area (width and height must be > 0)")
    if box.clipped(w, h).area < MIN_INSIDE * box.area:
        raise InputError(f"init box {text} lies outside the {w}x{h} frame")


def check_boxes(boxes: Sequence[Box], image: Any) -> None:
    """Every target's box must have an area and lie mostly inside the first frame; with
    several, the message names the box."""
    for n, box in enumerate(boxes, start=1):
        try:
            check_init_box(box, image)
        except InputError as err:
            raise InputError(f"box {n}: {err}" if len(boxes) > 1 else str(err)) from None


def open_input(stack: ExitStack, spec: str, params: HCLTParams, explicit: set[str],
               realtime: bool) -> tuple[Any, HCLTParams]:
    """Open ``spec`` without streaming from it yet: ``(source, params)``, the parameters
    adjusted for live input.

    Live input (or ``realtime``) turns camera-motion compensation on unless the profile
    or ``--param`` set it (``explicit`` holds the names they set): a live camera moves, a
    dataset's frames carry no camera motion the paper compensates. It also makes the
    ``auto`` scheduling clock the measured one: live, the tracker must keep up with the
    frames it really gets; a file tracked as fast as possible schedules on the modelled
    clock, so that it gives the same boxes on every machine load.

    A caller builds its tracker between this and :func:`start_frames`: a live source's
    frames keep coming from its first one on, and loading the models takes about a
    second, after which the target is no longer where the first frame's box says.
    """
    from hclt_cli.io.sources import open_source

    src = stack.enter_context(open_source(spec, params=params.sampler))
    if (src.live or realtime) and not explicit & {"camera_motion", "observer.camera_motion"}:
        params = params.with_values({"observer.camera_motion": True})
    if (src.live or realtime) and params.switching.clock == "auto":
        params = params.with_values({"switching.clock": "measured"})
    return src, params


def start_frames(stack: ExitStack, spec: str, src: Any, params: HCLTParams, realtime: bool,
                 read_ahead: bool = False) -> tuple[Iterator[Any], Any, Any]:
    """Start streaming from ``src`` (from :func:`open_input`) and read its first frame:
    ``(frames, sampler, first)``. ``read_ahead`` decodes a file or folder on a reader
    thread (:mod:`hclt_cli.io.read_ahead`)."""
    stream, sampler = _frames(src, params, realtime, stack, read_ahead)
    first = next(stream, None)
    if first is None:
        raise InputError(f"{spec}: no frame could be read")
    return stream, sampler, first


def _frames(src: Any, params: HCLTParams, realtime: bool, stack: ExitStack,
           read_ahead: bool = False) -> tuple[Iterator[Any], Any]:
    """Every frame of a file or folder (decoded ahead on a thread when ``read_ahead``);
    live input (or ``--realtime``) through the sampler."""
    if not (src.live or realtime):
        if not read_ahead:
            return src.frames(), None
        from hclt_cli.io.read_ahead import ReadAhead

        return stack.enter_context(ReadAhead(src.frames())), None
    from hclt_cli.io.sampler import RealtimeReplay, Sampler

    live = src if src.live else stack.enter_context(RealtimeReplay(src))
    sampler = stack.enter_context(Sampler(live, params.sampler))
    return sampler.frames(), sampler
