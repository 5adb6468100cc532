"""How a run's frames start: the first frame read and checked against the targets'
boxes, the sampler in front of live input, and a file decoded ahead on a thread. The run
(:mod:`hclt_cli.runner`) starts its frames here, and the library's trackers check their
boxes here too, so both refuse the same boxes."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from typing import Any

from hclt_cli.errors import InputError
from hclt_cli.geometry import Box
from hclt_cli.loop.input_scale import working_size
from hclt_cli.params import SamplerParams

MIN_INSIDE = 0.5
"""Share of the init box that must lie inside the first frame."""
MIN_FRAME_SIDE = 2
"""Frames narrower or lower than this are refused: the RDs keep a box at least 2 px wide
with 2 px inside the frame (upstream's clip margin), which a 1-px frame cannot hold, so
the box they report there lies outside it."""
MIN_BOX_SIDE = 1.0
"""A box narrower or lower than a pixel of the frame the trackers work on is refused:
there is no target in it to learn, and every detector's crop around it is made up."""


def check_init_box(box: Box, frame: Any, scale: float = 1.0) -> None:
    """An :class:`InputError` unless ``box`` has an area and lies mostly inside ``frame``: a
    target entering the view is a real case, a box outside it a typo. ``scale`` is the
    hybrid's ``runtime.input_scale``: the frame and the box must still be trackable at the
    size the loop works on."""
    h, w = frame.shape[:2]
    if min(w, h) < MIN_FRAME_SIDE:
        raise InputError(f"frames of {w}x{h} px are too small to track (at least {MIN_FRAME_SIDE} px each way)")
    text = ",".join(f"{v:g}" for v in box.as_tuple())
    if not box.is_finite() or box.w <= 0 or box.h <= 0:
        raise InputError(f"init box {text} has no area (width and height must be > 0)")
    if box.clipped(w, h).area < MIN_INSIDE * box.area:
        raise InputError(f"init box {text} lies outside the {w}x{h} frame")
    at = f" at runtime.input_scale {scale:g}" if scale != 1.0 else ""
    work_w, work_h = working_size(w, h, scale)
    if min(work_w, work_h) < MIN_FRAME_SIDE:
        raise InputError(f"the {w}x{h} frames are {work_w}x{work_h} px{at}: too small to track "
                         f"(at least {MIN_FRAME_SIDE} px each way)")
    if min(box.w, box.h) * scale < MIN_BOX_SIDE:
        raise InputError(f"init box {text} is {box.w * scale:.3g}x{box.h * scale:.3g} px{at}: under a pixel "
                         "wide or high, there is no target in it to follow")


def check_boxes(boxes: Sequence[Box], image: Any, scale: float = 1.0) -> None:
    """Every target's box must have an area and lie mostly inside the first frame (at the
    hybrid's ``scale``, see :func:`check_init_box`); with several, the message names the box."""
    for n, box in enumerate(boxes, start=1):
        try:
            check_init_box(box, image, scale)
        except InputError as err:
            raise InputError(f"box {n}: {err}" if len(boxes) > 1 else str(err)) from None


def start_frames(stack: ExitStack, spec: str, src: Any, params: SamplerParams, realtime: bool,
                 read_ahead: bool = False) -> tuple[Iterator[Any], Any, Any]:
    """Start streaming from ``src`` (:func:`~hclt_cli.io.sources.open_source`) and read its
    first frame: ``(frames, sampler, first)``. Live input, or a file with ``realtime``,
    goes through the sampler (None otherwise), on the source's clock; ``read_ahead``
    decodes a file or folder on a reader thread (:mod:`hclt_cli.io.read_ahead`)."""
    stream, sampler = _frames(src, params, realtime, stack, read_ahead)
    first = next(stream, None)
    if first is None:
        raise InputError(f"{spec}: no frame could be read")
    return stream, sampler, first


def _frames(src: Any, params: SamplerParams, realtime: bool, stack: ExitStack,
            read_ahead: bool = False) -> tuple[Iterator[Any], Any]:
    """Every frame of a file or folder (decoded ahead on a thread when ``read_ahead``);
    live input (or ``--realtime``) through the sampler."""
    if not (src.live or realtime):
        if not read_ahead:
            return src.frames(), None
        from hclt_cli.io.read_ahead import ReadAhead

        return stack.enter_context(ReadAhead(src.frames())), None
    from hclt_cli.io.sampler import RealtimeReplay, Sampler

    live = src if src.live else stack.enter_context(RealtimeReplay(src, src.clock))
    sampler = stack.enter_context(Sampler(live, params))
    return sampler.frames(), sampler
