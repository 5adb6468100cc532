"""``hclt models export-rknn``: ONNX → ``.rknn`` for the RK3588 NPU, checked against
onnxruntime.

:mod:`~hclt_cli.export.toolkit` starts ``rknn-toolkit2`` in its own environment (or says
how to make one), :mod:`~hclt_cli.export.samples` makes the crops that calibrate and
check a conversion, :mod:`~hclt_cli.export.compare` measures agreement,
:mod:`~hclt_cli.export.analysis` reads which layer the toolkit blames, and
:mod:`~hclt_cli.export.convert` runs the whole conversion. None of them prints.
"""
