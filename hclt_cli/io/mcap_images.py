"""``--mcap-images``: how the MCAP log and the live view carry the camera's images.

* ``video`` (the default): the annotated H.264 stream, the MP4's own encode, as
  ``foxglove.CompressedVideo``: one encode for the video file and the log, and a log
  about as large as the MP4. It needs PyAV (``hclt[h264]``); without it the default falls
  back to ``jpeg`` and says so, and an explicit ``video`` is an error.
* ``jpeg``: every frame as decoded (no overlay: Foxglove draws the annotations), as a
  JPEG ``foxglove.CompressedImage``, for tools that want single pictures; ``N``: every
  N-th frame so.
* ``off``: annotations and state only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hclt_cli.errors import InputError
from hclt_cli.io import h264

HELP = ("How the MCAP log (and --live) carries images: video (the annotated H.264 stream of the MP4; the default, "
        "JPEG where PyAV is missing), jpeg (every frame as a JPEG image), N (every N-th frame as JPEG) or off.")
OFF_WORDS = {"off", "0", "none", "no"}
MISSING_PYAV = "the H.264 stream needs PyAV with its H.264 encoder: pip install 'hclt[h264]'"


@dataclass(frozen=True)
class McapImages:
    """One ``--mcap-images`` choice, as :func:`parse_mcap_images` resolved it."""

    kind: Literal["video", "jpeg", "off"]
    every: int = 1
    """With ``jpeg``: every ``every``-th frame."""
    note: str | None = None
    """Why the choice is not the one asked for (the default without PyAV), for the user."""

    @property
    def video(self) -> bool:
        return self.kind == "video"

    @property
    def jpeg_every(self) -> int | None:
        """The MCAP log's ``image_every``: None unless the images are JPEGs."""
        return self.every if self.kind == "jpeg" else None


DEFAULT = "video"


def parse_mcap_images(text: str | None) -> McapImages:
    """The choice ``--mcap-images text`` makes (None: the option was not given); an
    :class:`InputError` for a value it does not take or ``video`` without PyAV."""
    word = (text if text is not None else DEFAULT).strip().lower()
    if word == "video":
        if h264.available():
            return McapImages("video")
        if text is not None:
            raise InputError(f"--mcap-images video: {MISSING_PYAV}")
        return McapImages("jpeg", note=f"MCAP images as JPEG: {MISSING_PYAV}")
    if word == "jpeg":
        return McapImages("jpeg")
    if word in OFF_WORDS:
        return McapImages("off")
    expects = "--mcap-images expects video, jpeg, N ≥ 1 (every N-th frame as JPEG), or 0 or 'off' for none"
    try:
        every = int(word)
    except ValueError:
        raise InputError(f"{expects}, got {text!r}") from None
    if every < 1:
        raise InputError(f"{expects}, got {text!r}")
    return McapImages("jpeg", every)
