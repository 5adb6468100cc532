"""The one place where thread counts, the inference backend and NPU cores are decided.

Every inference session and every OpenCV call takes its budget from a
:class:`RuntimeConfig`, which a device profile fills in
(:meth:`hclt_cli.params.RuntimeParams.config`). On a 2-core host evaluating two
sequences in parallel the right budget is 1 thread per worker, on an RK3588 it is the
A76 cluster plus one NPU core per network; either way it is set here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

BACKENDS = ("onnxruntime", "rknn", "rknn-sim")
"""What ``RuntimeParams.backend`` may name: onnxruntime on every CPU, the Rockchip NPU
through ``rknn-toolkit-lite2``, or the same ``.rknn`` builds in ``rknn-toolkit2``'s PC
simulator (no board needed; the toolkit's environment is)."""

Role = Literal["template", "search", "head"]
"""The networks of a Siamese RD, by what they do: embed the template once, embed each
search crop, correlate the two. A session is asked for by role, so one role can be
pinned to its own NPU core."""

NPU_CORES = ("auto", "0", "1", "2", "0_1", "0_1_2", "all")
"""Core choices of an RK3588 NPU, named after RKNNLite's constants (``"0_1"`` is
``RKNNLite.NPU_CORE_0_1`` = cores 0 and 1; ``"auto"`` lets the driver pick an idle
core). The numeric masks are read from the installed RKNNLite, not restated here."""


@dataclass(frozen=True)
class NpuCores:
    """Which NPU core(s) each network of a Siamese RD runs on.

    The default spreads the three networks over the three cores of an RK3588, as the
    public RK3588 trackers do: the per-frame search backbone and head then never queue
    behind each other or behind a template being re-embedded.
    """

    template: str = "0"
    search: str = "1"
    head: str = "2"

    def for_role(self, role: Role) -> str:
        return getattr(self, role)


@dataclass(frozen=True)
class RuntimeConfig:
    """Inference backend and thread budget.

    ``backend``: one of :data:`BACKENDS`. ``intra_op_threads``: threads one onnxruntime
    session may use inside an operator; more helps large convolutions until the cores
    run out. ``inter_op_threads``: parallel operators; the trackers' graphs are
    sequential, so 1. ``opencv_threads``: passed to ``cv2.setNumThreads``: 1 runs OpenCV's
    functions on the calling thread (so does 0, OpenCV's own word for it), N > 1 on a
    pool of N. ``npu_cores``: the core of each network on the ``rknn`` backend.
    ``rknn_int8_search``: run the int8 search backbone (``hclt models export-rknn
    --int8``) instead of the fp16 one. ``shared_cores``: the sessions' calls run while
    other calls run on the same cores (several targets stepping at once, each call free to
    use every core), so a pool's threads never spin waiting for work: a spinning thread
    holds a core another call's thread needs.
    """

    backend: str = "onnxruntime"
    intra_op_threads: int = 2
    inter_op_threads: int = 1
    opencv_threads: int = 1
    npu_cores: NpuCores = field(default_factory=NpuCores)
    rknn_int8_search: bool = False
    shared_cores: bool = False

    def apply_opencv(self) -> None:
        import cv2

        cv2.setNumThreads(self.opencv_threads)
