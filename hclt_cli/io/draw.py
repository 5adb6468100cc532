"""Overlays for the annotated video: what the loop decided, drawn on the frame.

The box is coloured by state (green NORMAL, red LOST, amber when the drift guard held
it), the search region is a thin grey box around the search centre, the recovery fan and
its last candidate are magenta while the target is LOST, and a label gives the detector,
``Q_t`` and the state,
so a user scrubbing through the video sees at once when and why tracking degraded.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from hclt_cli.io.overlays import candidate_point, fan_outline, search_region, sweep_tile
from hclt_cli.loop.record import FrameRecord

GREEN = (60, 200, 60)
RED = (40, 40, 230)
AMBER = (0, 170, 255)
GREY = (170, 170, 170)
MAGENTA = (220, 60, 220)
CYAN = (220, 200, 40)
"""The global sweep's tile (BGR)."""


def state_colour(record: FrameRecord) -> tuple[int, int, int]:
    if record.state == "LOST":
        return RED
    return AMBER if record.drift_guard else GREEN


def draw_record(frame: np.ndarray, record: FrameRecord) -> np.ndarray:
    """A copy of ``frame`` with the record drawn on it."""
    out = frame.copy()
    search = search_region(record)
    if search is not None:
        cx, cy, w, h = search
        _rect(out, cx - w, cy - h, 2 * w, 2 * h, GREY, 1)
    h, w = out.shape[:2]
    fan = fan_outline(record, w, h)
    if fan is not None:
        cv2.polylines(out, [np.round(np.array(fan)).astype(np.int32)], True, MAGENTA, 1, cv2.LINE_AA)
    cand = candidate_point(record)
    if cand is not None:
        cv2.circle(out, (int(round(cand[0])), int(round(cand[1]))), 5, MAGENTA, 2, cv2.LINE_AA)
    tile = sweep_tile(record)
    if tile is not None:
        cv2.polylines(out, [np.round(np.array(tile)).astype(np.int32)], True, CYAN, 1, cv2.LINE_AA)
    colour = state_colour(record)
    if _finite(record.x, record.y, record.w, record.h):
        _rect(out, record.x, record.y, record.w, record.h, colour, 2)
    q = "" if math.isnan(record.q_t) else f" Q={record.q_t:.2f}"
    label = f"#{record.frame} {record.detector}{q} {record.state}"
    if record.recovery_active:
        label += f" search: {record.candidates_tried} tried"
    if record.recovered:
        label += " RECOVERED"
    if record.swept:
        label += " SWEPT"
    scale = max(0.4, min(out.shape[1] / 900.0, 1.2))
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    cv2.rectangle(out, (4, 4), (12 + tw, 12 + th + base), (0, 0, 0), -1)
    cv2.putText(out, label, (8, 8 + th), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return out


TARGET_COLOURS = ((255, 160, 0), (0, 200, 255), (255, 0, 200), (80, 220, 80), (0, 90, 255), (200, 200, 0),
                  (160, 80, 255), (255, 255, 255))
"""Each target's colour (BGR), by target number; the selection page draws its boxes in
the same colours (as RGB)."""


def target_colour(target: int) -> tuple[int, int, int]:
    """The colour of target ``target`` (1, 2, ...)."""
    return TARGET_COLOURS[(target - 1) % len(TARGET_COLOURS)]


def draw_targets(frame: np.ndarray, records: Sequence[FrameRecord]) -> np.ndarray:
    """A copy of ``frame`` with several targets drawn on it, each in its own colour
    (:func:`target_colour`) and labelled with its number, detector, ``Q_t`` and state;
    a LOST target's box is thin, its recovery fan magenta as for one target. The frame's
    index is in the corner."""
    out = frame.copy()
    h, w = out.shape[:2]
    scale = max(0.4, min(w / 1200.0, 1.0))
    for target, record in enumerate(records, start=1):
        colour = target_colour(target)
        fan = fan_outline(record, w, h)
        if fan is not None:
            cv2.polylines(out, [np.round(np.array(fan)).astype(np.int32)], True, MAGENTA, 1, cv2.LINE_AA)
        if not _finite(record.x, record.y, record.w, record.h):
            continue
        lost = record.state == "LOST"
        _rect(out, record.x, record.y, record.w, record.h, colour, 1 if lost else 2)
        q = "" if math.isnan(record.q_t) else f" Q={record.q_t:.2f}"
        label = f"{target} {record.detector}{q}" + (" LOST" if lost else "")
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        x0 = int(round(min(max(record.x, 0.0), max(w - tw - 4, 0))))
        y0 = int(round(max(record.y - 4, th + base + 2)))
        cv2.rectangle(out, (x0, y0 - th - base - 2), (x0 + tw + 4, y0 + 2), (0, 0, 0), -1)
        cv2.putText(out, label, (x0 + 2, y0 - base), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    if records:
        corner = f"#{records[0].frame}"
        (tw, th), base = cv2.getTextSize(corner, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        cv2.rectangle(out, (4, h - 12 - th - base), (12 + tw, h - 4), (0, 0, 0), -1)
        cv2.putText(out, corner, (8, h - 8 - base), cv2.FONT_HERSHEY_SIMPLEX, scale, GREY, 1, cv2.LINE_AA)
    return out


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _rect(img: np.ndarray, x: float, y: float, w: float, h: float, colour: tuple[int, int, int],
          thickness: int) -> None:
    p1 = (int(round(x)), int(round(y)))
    p2 = (int(round(x + w)), int(round(y + h)))
    cv2.rectangle(img, p1, p2, colour, thickness, cv2.LINE_AA)
