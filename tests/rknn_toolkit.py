"""rknn-toolkit2 in a virtual environment of its own, for the tests that run it.

``HCLT_RKNN_VENV`` names the environment (default ``.venv-rknn`` in the repository);
``.ci/run`` makes it before the tests, with hclt's own recipe
(:func:`hclt_cli.runtime.toolkit_env.make_toolkit_env`, the pins a user installs), and a
test makes it on first use when it is missing. About 6 GB: torch's PyPI wheels bring
NVIDIA's CUDA libraries, and the toolkit imports torch even to convert ONNX.
"""

from __future__ import annotations

import os
from pathlib import Path

from hclt_cli.runtime.toolkit_env import make_toolkit_env

REPO = Path(__file__).resolve().parents[1]


def rknn_venv() -> Path:
    """The toolkit's environment, made if missing; ``rknn.api`` imports there on return."""
    venv = Path(os.environ.get("HCLT_RKNN_VENV", REPO / ".venv-rknn"))
    if not list(venv.glob("lib/python3*/site-packages/rknn/api/rknn.py")):
        make_toolkit_env(venv)
    return venv
