"""Image files as the trackers take them: decoded as stored, made BGR ``uint8``, and a
folder's names in natural order. Benchmark sequences (:mod:`hclt_cli.eval.datasets`) and
the input of a run (:mod:`hclt_cli.io.sources`) read frames here, so an evaluation and
``hclt track`` on the same folder see the same pixels in the same order."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from hclt_cli.errors import DatasetError

_DIGITS = re.compile(r"(\d+)")


def natural_key(name: str) -> tuple[str | int, ...]:
    """Sort key that orders ``2.jpg`` before ``10.jpg`` and ignores case."""
    return tuple(int(p) if p.isdigit() else p.casefold() for p in _DIGITS.split(name))


def read_frame(path: Path) -> np.ndarray:
    """A frame as BGR uint8 ``H×W×3``, whatever the file stores.

    Decoded with ``IMREAD_UNCHANGED`` so that a JPEG's EXIF orientation is *not* applied:
    benchmarks annotate the pixels as stored. Grayscale (thermal IR) is replicated to three
    channels, alpha is dropped, and 16-bit images are scaled by a fixed 255/65535: a
    per-frame contrast stretch would make brightness jump between frames, which a tracker's
    appearance model would take for change.
    """
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as err:
        raise DatasetError(f"cannot read frame {path}: {err.strerror or err}") from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise DatasetError(f"cannot decode frame {path} (not a JPEG/PNG image OpenCV can read)")
    return to_bgr8(image, path)


def to_bgr8(image: np.ndarray, path: Path) -> np.ndarray:
    """``image`` as BGR ``uint8`` (see :func:`read_frame`); ``path`` names it in the error
    for a pixel type or channel count no tracker takes."""
    if image.dtype == np.uint16:
        image = cv2.convertScaleAbs(image, alpha=255.0 / 65535.0)
    elif image.dtype != np.uint8:
        raise DatasetError(f"frame {path}: unsupported pixel type {image.dtype}")
    channels = 1 if image.ndim == 2 else image.shape[2]
    if channels == 1:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if channels == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if channels == 3:
        return np.ascontiguousarray(image)
    raise DatasetError(f"frame {path}: unsupported channel count {channels}")
