"""Foxglove's well-known message types, as JSON messages and their JSON Schemas.

Foxglove recognises a topic by its schema *name* (``foxglove.CompressedImage``,
``foxglove.CompressedVideo``, ``foxglove.ImageAnnotations``) and then reads the fields by
their published names, so both must match Foxglove's schemas exactly (docs.foxglove.dev,
"Message schemas"; the JSON Schemas of github.com/foxglove/foxglove-sdk
``schemas/jsonschema/``). The schemas
below are written from that layout: time is ``{sec, nsec}``, colours are RGBA in [0, 1],
points are ``{x, y}`` pixels with the origin at the top-left corner of the top-left
pixel, image data is base64 in JSON. Every field that Foxglove's newest schemas mark
required is written, so the messages read in old and new Foxglove versions alike.

Callers draw extra shapes (the recovery fan, candidate points) with :class:`Polyline`
and :class:`Circle`, which this module turns into annotation entries.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

RGBA = tuple[float, float, float, float]
TRANSPARENT: RGBA = (0.0, 0.0, 0.0, 0.0)

LINE_LOOP = 2
LINE_STRIP = 3
"""The ``foxglove.PointsAnnotationType`` values drawn here (a closed polygon and an open
line; the type also has 0 UNKNOWN, 1 POINTS and 4 LINE_LIST)."""


# -- schema fragments ---------------------------------------------------------------------


def _object(properties: dict[str, Any], title: str | None = None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "object", "properties": properties, "required": list(properties)}
    if title:
        schema = {"title": title, **schema}
    return schema


def _time_schema() -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
        "required": ["sec", "nsec"],
    }


def _color_schema() -> dict[str, Any]:
    return _object({c: {"type": "number"} for c in "rgba"}, "foxglove.Color")


def _point2_schema() -> dict[str, Any]:
    return _object({"x": {"type": "number"}, "y": {"type": "number"}}, "foxglove.Point2")


def _points_annotation_schema() -> dict[str, Any]:
    kinds = [(0, "UNKNOWN"), (1, "POINTS"), (2, "LINE_LOOP"), (3, "LINE_STRIP"), (4, "LINE_LIST")]
    return _object(
        {
            "timestamp": _time_schema(),
            "type": {
                "title": "foxglove.PointsAnnotationType",
                "oneOf": [{"title": name, "const": value} for value, name in kinds],
            },
            "points": {"type": "array", "items": _point2_schema()},
            "outline_color": _color_schema(),
            "outline_colors": {"type": "array", "items": _color_schema()},
            "fill_color": _color_schema(),
            "thickness": {"type": "number"},
        },
        "foxglove.PointsAnnotation",
    )


def _circle_annotation_schema() -> dict[str, Any]:
    return _object(
        {
            "timestamp": _time_schema(),
            "position": _point2_schema(),
            "diameter": {"type": "number"},
            "thickness": {"type": "number"},
            "fill_color": _color_schema(),
            "outline_color": _color_schema(),
        },
        "foxglove.CircleAnnotation",
    )


def _text_annotation_schema() -> dict[str, Any]:
    return _object(
        {
            "timestamp": _time_schema(),
            "position": _point2_schema(),
            "text": {"type": "string"},
            "font_size": {"type": "number"},
            "text_color": _color_schema(),
            "background_color": _color_schema(),
        },
        "foxglove.TextAnnotation",
    )


COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = _object(
    {
        "timestamp": _time_schema(),
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
    "foxglove.CompressedImage",
)
COMPRESSED_VIDEO_SCHEMA: dict[str, Any] = _object(
    {
        "timestamp": _time_schema(),
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
    "foxglove.CompressedVideo",
)
"""One frame of a video stream. For ``format`` ``h264`` Foxglove wants Annex B data,
exactly one frame per message, an SPS (and PPS) in every keyframe's message, and no
B-frames."""
IMAGE_ANNOTATIONS_SCHEMA: dict[str, Any] = _object(
    {
        "circles": {"type": "array", "items": _circle_annotation_schema()},
        "points": {"type": "array", "items": _points_annotation_schema()},
        "texts": {"type": "array", "items": _text_annotation_schema()},
    },
    "foxglove.ImageAnnotations",
)


# -- messages -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Polyline:
    """An extra line drawn over the image: open (``LINE_STRIP``) or closed (``LINE_LOOP``)."""

    points: Sequence[tuple[float, float]]
    color: RGBA
    closed: bool = False
    thickness: float = 1.0


@dataclass(frozen=True, slots=True)
class Circle:
    """An extra circle drawn over the image (a candidate, a predicted position)."""

    center: tuple[float, float]
    diameter: float
    color: RGBA
    thickness: float = 1.0
    fill: RGBA = TRANSPARENT


def timestamp(seconds: float) -> dict[str, int]:
    """``{sec, nsec}`` of a time in seconds (clamped at 0: the schema has no negatives)."""
    total = max(0, round(seconds * 1e9))
    return {"sec": total // 1_000_000_000, "nsec": total % 1_000_000_000}


def color(rgba: RGBA) -> dict[str, float]:
    return dict(zip("rgba", (float(c) for c in rgba), strict=True))


def compressed_image(stamp: dict[str, int], jpeg: bytes, frame_id: str) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "frame_id": frame_id,
        "data": base64.b64encode(jpeg).decode("ascii"),
        "format": "jpeg",
    }


def compressed_video(stamp: dict[str, int], annex_b: bytes, frame_id: str) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "frame_id": frame_id,
        "data": base64.b64encode(annex_b).decode("ascii"),
        "format": "h264",
    }


def points_annotation(
    stamp: dict[str, int],
    kind: int,
    points: Sequence[tuple[float, float]],
    outline: RGBA,
    thickness: float,
    fill: RGBA = TRANSPARENT,
) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "type": kind,
        "points": [{"x": float(x), "y": float(y)} for x, y in points],
        "outline_color": color(outline),
        "outline_colors": [],
        "fill_color": color(fill),
        "thickness": float(thickness),
    }


def circle_annotation(stamp: dict[str, int], circle: Circle) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "position": {"x": float(circle.center[0]), "y": float(circle.center[1])},
        "diameter": float(circle.diameter),
        "thickness": float(circle.thickness),
        "fill_color": color(circle.fill),
        "outline_color": color(circle.color),
    }


def text_annotation(
    stamp: dict[str, int],
    position: tuple[float, float],
    text: str,
    font_size: float,
    text_color: RGBA,
    background: RGBA,
) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "position": {"x": float(position[0]), "y": float(position[1])},
        "text": text,
        "font_size": float(font_size),
        "text_color": color(text_color),
        "background_color": color(background),
    }


def rectangle(cx: float, cy: float, w: float, h: float) -> list[tuple[float, float]] | None:
    """The four corners of a centred rectangle, clockwise; None when it is not finite
    (no box while the target is lost) or empty."""
    if not all(math.isfinite(v) for v in (cx, cy, w, h)) or w <= 0 or h <= 0:
        return None
    x0, y0, x1, y1 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
