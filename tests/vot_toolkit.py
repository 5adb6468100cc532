"""The VOT toolkit in a virtual environment of its own, for the tests that run it.

It cannot share hclt's: it requires ``opencv-python``, whose ``cv2`` would replace the
headless one hclt installs. ``vot-toolkit`` 0.9.0 is the current release; it imports
with ``attributee`` 0.1.9 but not with 0.1.10. ``HCLT_VOT_VENV`` names the environment
(default ``.venv-vot`` in the repository); ``.ci/run`` makes it before the tests, and a
test makes it on first use when it is missing. Making it also compiles the toolkit's
numba-jitted region overlaps (cached beside its modules) for the region kinds and array
types its analyses use, as pip compiles a package's bytecode at install: otherwise the
first ``vot`` command spends half a minute in the JIT.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PINS = ("vot-toolkit==0.9.0", "attributee==0.1.9")
WARM_JIT = """
import numpy as np
from vot.region import Mask, Polygon, Rectangle
from vot.region.raster import _calculate_overlap, _infer_meta
regions = [Rectangle(10, 10, 30, 20), Polygon([(10, 10), (40, 10), (40, 30), (10, 30)]),
           Mask(np.ones((20, 30)), (10, 10))]
for first in regions:
    a, ao, at = _infer_meta(first)
    for second in regions:
        b, bo, bt = _infer_meta(second)
        for dtype in (np.float32, np.float64):
            for bounds in ((640, 480), None):
                _calculate_overlap(a.astype(dtype), b.astype(np.float32), at, bt, ao, bo, bounds)
"""


def vot_venv() -> Path:
    """The toolkit's environment, made if missing; its ``bin/vot`` exists on return."""
    venv = Path(os.environ.get("HCLT_VOT_VENV", REPO / ".venv-vot"))
    if not (venv / "bin" / "vot").is_file():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", *PINS], check=True)
        subprocess.run([str(venv / "bin" / "python"), "-c", WARM_JIT], check=True)
    return venv
