"""Starting ``rknn-toolkit2`` for ``export-rknn``, and the errors of a conversion.

hclt never depends on the toolkit: it runs in an environment of its own, driven over a
pipe (:mod:`~hclt_cli.runtime.toolkit_process`), and only ``export-rknn`` and the
simulator backend start it. Its absence is one line saying how to make that
environment.
"""

from __future__ import annotations

from hclt_cli.errors import HcltError
from hclt_cli.runtime.toolkit_process import ToolkitProcess, toolkit_python


class ExportError(HcltError):
    """The toolkit refused a step of a conversion, or a converted model disagrees with
    onnxruntime beyond what its precision allows."""


def start_toolkit() -> ToolkitProcess:
    """The toolkit's worker, started; a :class:`~hclt_cli.runtime.toolkit_process.
    ToolkitMissingError` when there is no toolkit or it does not import."""
    return ToolkitProcess(toolkit_python())
