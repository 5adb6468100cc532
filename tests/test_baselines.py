"""OpenCV's trackers behind hclt's Tracker contract: a few real frames each."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from hclt_cli import baselines
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import tracker_names

FIRST = Box(160, 83, 56, 65)
LAST = Box(188, 67, 59, 65)
"""DragonBaby's ground truth on frames 1 and 6 (the baby moves 30 px up-right)."""


class FolderStore:
    """The slice of the model store the factories use: ``files(model) -> {stem: Path}``."""

    def __init__(self, model_dir: Path) -> None:
        self.model_dir = model_dir

    def files(self, model: str) -> dict[str, Path]:
        files = {
            p.stem: p for p in (self.model_dir / model).glob("*.onnx") if p.stem != "backbone_dyn"
        }
        if not files:
            pytest.fail(f"no ONNX files in {self.model_dir / model}", pytrace=False)
        return files


@pytest.fixture(scope="module")
def frames(data_root: Path) -> list:
    paths = [data_root / "otb" / "DragonBaby" / "img" / f"{k:04d}.jpg" for k in range(1, 7)]
    images = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in paths]
    if any(image is None for image in images):
        pytest.fail(f"cannot read DragonBaby frames under {data_root}", pytrace=False)
    return images


def test_baselines_are_registered():
    assert {"cv2-nano", "cv2-vit", "cv2-mil"} <= set(tracker_names())


@pytest.mark.parametrize(
    "factory, scored",
    [(baselines.cv2_nano, True), (baselines.cv2_vit, True), (baselines.cv2_mil, False)],
)
def test_baseline_tracks_a_few_frames(factory, scored: bool, model_dir: Path, frames: list):
    tracker = factory(FolderStore(model_dir), RuntimeConfig(intra_op_threads=1, opencv_threads=1))
    tracker.init(frames[0], FIRST)
    for frame in frames[1:]:
        result = tracker.track(frame)
        assert all(type(v) is float for v in result.box.as_tuple())
        assert result.time_s > 0
        assert not result.lost
        if scored:
            assert 0.0 < result.score <= 1.0
        else:
            assert result.score == 1.0
    assert result.box.iou(LAST) > 0.5
