"""Text that can be written as UTF-8, from names that may not be.

Linux file names are bytes; Python hands one that is not valid UTF-8 over as text with
surrogate escapes (``\\udcff``), which a UTF-8 writer refuses and OpenCV's reader crashes
on. Shown or stored, such a name keeps its odd bytes as visible escapes instead.
"""

from __future__ import annotations


def utf8_text(value: object) -> str:
    """``str(value)`` with any byte that is not UTF-8 written as a ``\\udcXX`` escape."""
    return str(value).encode("utf-8", "backslashreplace").decode("utf-8")


def is_utf8(value: object) -> bool:
    """Whether ``str(value)`` is valid UTF-8 text (no surrogate escapes)."""
    return utf8_text(value) == str(value)
