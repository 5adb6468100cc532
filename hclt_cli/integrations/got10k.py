"""hclt's trackers as got10k trackers, so got10k's experiments (OTB, GOT-10k, LaSOT, VOT,
UAV123...) run them: ``pip install 'hclt[got10k]'``, then

    from got10k.experiments import ExperimentGOT10k
    from hclt_cli.integrations.got10k import Got10kTracker

    with Got10kTracker("hclt:vittrack") as tracker:
        experiment = ExperimentGOT10k("data/GOT-10k", subset="val")
        experiment.run(tracker)
        experiment.report([tracker.name])

got10k hands each frame over as a PIL image in RGB, read with Pillow; hclt's trackers take
BGR arrays as OpenCV reads them, so each frame is converted. Pillow and OpenCV decode JPEG
with different libjpeg builds, so a frame can differ from ``hclt eval``'s by a grey level
here and there, and the boxes with it: compare scores, not boxes bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from got10k.trackers import Tracker

from hclt_cli.api import Params, TrackerHandle, hybrid_name


class Got10kTracker(Tracker):  # got10k has no type information: Tracker is Any to mypy
    """Any hclt tracker by its command-line name (default: the ``device`` profile's
    hybrid), behind got10k's ``init(image, box)`` / ``update(image) -> box``.

    ``name``, which got10k uses for its result folders, is the tracker's name with ``:``
    and brackets made safe for a path (``hclt_vittrack``). A hybrid runs its distracted
    search inline, as ``hclt eval`` does, so that its boxes are the same on every load (the
    ``is_deterministic`` got10k is told), unless ``params`` set ``recovery.worker``;
    close it (or use ``with``) to stop a search's worker thread then.
    """

    def __init__(self, tracker: str | None = None, *, device: str = "pc", params: Params | None = None,
                 model_dir: Path | str | None = None) -> None:
        spec = tracker or hybrid_name(None, device, params)
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in spec).strip("_")
        super().__init__(name=safe, is_deterministic=True)
        self.tracker = spec
        parts = list(params) if isinstance(params, list | tuple) else [] if params is None else [params]
        self._options: dict[str, Any] = {"device": device, "params": [{"recovery.worker": "inline"}, *parts],
                                         "model_dir": model_dir}
        self._handle: TrackerHandle | None = None

    def init(self, image: Any, box: Any) -> None:
        """Start on ``box`` (x, y, w, h) in the first frame of a sequence; each sequence
        gets a fresh tracker, as got10k expects."""
        self.close()
        self._handle = TrackerHandle(self.tracker, **self._options)
        self._handle.init(_bgr(image), tuple(float(v) for v in box))

    def update(self, image: Any) -> np.ndarray:
        if self._handle is None:
            raise RuntimeError(f"{self.name}: update() before init()")
        return np.array(self._handle.update(_bgr(image)).box.as_tuple(), dtype=float)

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self) -> Got10kTracker:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


def _bgr(image: Any) -> np.ndarray:
    """A PIL image (or an RGB array) as the contiguous BGR ``uint8`` array hclt reads."""
    rgb = np.asarray(image.convert("RGB") if hasattr(image, "convert") else image, dtype=np.uint8)
    return np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
