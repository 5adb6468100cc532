"""Make the environment ``rknn-toolkit2`` runs in: ``python -m hclt_cli.runtime.toolkit_env DIR``.

The toolkit cannot share hclt's environment (see
:mod:`~hclt_cli.runtime.toolkit_process`), so it gets a virtualenv of its own, made with
this Python (the toolkit has wheels for 3.8–3.12 on x86_64 and aarch64 Linux), from
PyPI only. The pins are the versions the toolkit's own requirements resolve to and that
hclt's conversion and simulator were measured with. ``torch`` is a hard import of the
toolkit even for ONNX models, and PyPI's Linux wheels of it pull NVIDIA's CUDA
libraries: about 6 GB on disk, a minute or two to install.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

PINS = (
    "rknn-toolkit2==2.5.0",
    "torch==2.4.0",
    "numpy==1.26.4",
    "onnx==1.18.0",
    "onnxruntime==1.26.0",
    "opencv-python==4.11.0.86",
    "protobuf==4.25.4",
)


def make_toolkit_env(venv: Path) -> Path:
    """Make (or complete) the virtualenv ``venv`` with :data:`PINS`; its Python."""
    python = venv / "bin" / "python"
    if not python.is_file():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "-q", *PINS], check=True)
    subprocess.run([str(python), "-c", "from rknn.api import RKNN"], check=True)
    return python


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit("usage: python -m hclt_cli.runtime.toolkit_env DIR")
    python = make_toolkit_env(Path(sys.argv[1]))
    print(f"rknn-toolkit2 is ready: export HCLT_RKNN_TOOLKIT={python.parent.parent}")


if __name__ == "__main__":
    main()
