"""Shapes derived from a record for the overlays (annotated video and MCAP annotations),
so that both draw the same search region, recovery fan, candidate and sweep tile."""

from __future__ import annotations

import math

from hclt_cli.loop.record import FrameRecord

FAN_STEPS = 24
"""Segments of the fan's arc."""


def search_region(record: FrameRecord) -> tuple[float, float, float, float] | None:
    """Centre and target size ``(cx, cy, w, h)`` of the search the frame's box came from:
    the FD's on an FD frame, which searches nearer the prediction than the RD does, the
    RD's otherwise (and on a record that does not say where the FD searched, as a log
    written before it did); None when the record has none."""
    cx, cy = record.search_cx, record.search_cy
    if record.detector == "FD" and math.isfinite(record.fd_search_cx) and math.isfinite(record.fd_search_cy):
        cx, cy = record.fd_search_cx, record.fd_search_cy
    region = (cx, cy, record.search_w, record.search_h)
    return region if all(math.isfinite(v) for v in region) else None


def fan_outline(record: FrameRecord, width: int, height: int) -> list[tuple[float, float]] | None:
    """Closed outline of the recovery fan: the sector from its apex (a circle for a full
    disc, the frame border for a whole-image search); None when no search is running."""
    if not record.recovery_active or not math.isfinite(record.fan_cx) or not math.isfinite(record.fan_radius):
        return None
    if record.fan_whole_image:
        return [(0.0, 0.0), (float(width), 0.0), (float(width), float(height)), (0.0, float(height))]
    cx, cy, r = record.fan_cx, record.fan_cy, record.fan_radius
    half = record.fan_half_angle
    if half >= math.pi - 1e-6:
        return [(cx + r * math.cos(a), cy + r * math.sin(a))
                for a in (2 * math.pi * i / (2 * FAN_STEPS) for i in range(2 * FAN_STEPS))]
    start = record.fan_theta - half
    arc = [(cx + r * math.cos(start + 2 * half * i / FAN_STEPS), cy + r * math.sin(start + 2 * half * i / FAN_STEPS))
           for i in range(FAN_STEPS + 1)]
    return [(cx, cy), *arc]


def candidate_point(record: FrameRecord) -> tuple[float, float] | None:
    """The last candidate the RD verified, while the search runs."""
    if not record.recovery_active or not (math.isfinite(record.cand_x) and math.isfinite(record.cand_y)):
        return None
    return record.cand_x, record.cand_y


def sweep_tile(record: FrameRecord) -> list[tuple[float, float]] | None:
    """Corners of the square the global sweep searched this frame; None when it did not."""
    if not record.sweep_active or not all(math.isfinite(v) for v in (record.sweep_cx, record.sweep_cy,
                                                                        record.sweep_side)):
        return None
    half = record.sweep_side / 2
    x1, y1, x2, y2 = record.sweep_cx - half, record.sweep_cy - half, record.sweep_cx + half, record.sweep_cy + half
    return [(x1, y1), (x2, y1), (x2, y2), (x1, y2)]
