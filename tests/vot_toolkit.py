"""The VOT toolkit in a virtual environment of its own, for the tests that run it.

It cannot share hclt's: it requires ``opencv-python``, whose ``cv2`` would replace the
headless one hclt installs. ``vot-toolkit`` 0.9.0 is the current release; it imports
with ``attributee`` 0.1.9 but not with 0.1.10. ``HCLT_VOT_VENV`` names the environment
(default ``.venv-vot`` in the repository); ``.ci/run`` makes it before the tests, and a
test makes it on first use when it is missing.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PINS = ("vot-toolkit==0.9.0", "attributee==0.1.9")


def vot_venv() -> Path:
    """The toolkit's environment, made if missing; its ``bin/vot`` exists on return."""
    venv = Path(os.environ.get("HCLT_VOT_VENV", REPO / ".venv-vot"))
    if not (venv / "bin" / "vot").is_file():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", *PINS], check=True)
    return venv
