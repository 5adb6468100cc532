"""``hclt`` as a user starts it, in a process of its own: for what only a real process
shows (exit status, signals, start-up, what reaches stderr). Input refused before
tracking starts is tested in-process instead, where a process per case only adds its
start-up."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping


def hclt(*args: str, env: Mapping[str, str] | None = None, clean: bool = False, timeout: float = 300,
         **kw: object) -> subprocess.CompletedProcess[str]:
    """Run ``hclt ARGS`` to completion, output captured as text. ``clean`` leaves the
    caller's ``HCLT_*`` variables out (a test of where models are looked for must not
    inherit CI's); ``env`` is added on top."""
    base = {k: v for k, v in os.environ.items() if not (clean and k.startswith("HCLT_"))}
    return subprocess.run([sys.executable, "-m", "hclt_cli", *args], capture_output=True, text=True,
                          env={**base, **(env or {})}, timeout=timeout, **kw)  # type: ignore[call-overload]
