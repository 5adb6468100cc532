"""Rockchip's own rknn-toolkit2 (its environment made by tests/rknn_toolkit.py): it
converts NanoTrack v2 as ``hclt models export-rknn`` asks, its simulator agrees with
onnxruntime on every network, and NanoTrack v2 on the ``rknn-sim`` backend gives
onnxruntime's boxes on every frame of a sequence (benchmarks/README.md scores whole
tracking runs, alone and as hybrids).

This is the one place the RKNN path meets Rockchip's software rather than stand-ins
(tests/rknn_fakes.py); nothing here runs on a board.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import hclt_process
import numpy as np
import pytest
from rknn_toolkit import rknn_venv

from hclt_cli.detectors.base import get_spec
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.rknn_build import read_recipe

SEQUENCE = "otb/Crossing"


@pytest.fixture(scope="module")
def converted(model_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """(model dir, toolkit env, export-rknn's stdout): nanotrack_v2 converted (fp16) by the real toolkit."""
    venv = rknn_venv()
    models = tmp_path_factory.mktemp("rknn-models")
    (models / "nanotrack_v2").mkdir()
    for name in ("backbone.onnx", "head.onnx"):
        shutil.copyfile(model_dir / "nanotrack_v2" / name, models / "nanotrack_v2" / name)
    env = {"HCLT_MODEL_DIR": str(models), "HCLT_CACHE_DIR": str(models / ".cache"),
           "HCLT_RKNN_TOOLKIT": str(venv), "COLUMNS": "200"}
    result = hclt_process.hclt_here("models", "export-rknn", "nanotrack_v2", env=env, clean=True)
    assert result.returncode == 0, result.stderr
    return models, venv, result.stdout


def test_the_real_toolkit_converts_nanotrack_v2_and_its_simulator_agrees(converted):
    models, _, out = converted
    builds = models / "nanotrack_v2" / "rknn"
    for stem in ("backbone_127", "backbone_255", "head"):
        path = builds / f"{stem}.fp16.rknn"
        assert path.stat().st_size > 100_000
        assert path.read_bytes()[:4] == b"RKNN"  # the toolkit's own format, not an ONNX
        assert read_recipe(path).toolkit == "2.5.0"
    rows = [line for line in out.splitlines() if "│" in line and ("0.99" in line or "1.000000" in line)]
    assert len(rows) == 4, out  # template, search, and the head's two outputs
    assert out.count(" ok ") == 3 and "FAILED" not in out and "skipped" not in out, out


def test_a_sequence_through_the_simulator_gives_onnxruntimes_boxes(converted, data_root, monkeypatch):
    """Every frame of Crossing, each detector searching around onnxruntime's previous box
    (open loop: a closed loop turns a near-tie between two score cells, which fp16 may
    break the other way, into another trajectory, and would compare trajectories)."""
    models, venv, _ = converted
    monkeypatch.setenv("HCLT_RKNN_TOOLKIT", str(venv))
    folder = data_root / SEQUENCE
    lines = (folder / "groundtruth_rect.txt").read_text().split()
    box = Box(*map(float, lines[0].replace("\t", ",").split(",")))
    files = {"backbone": models / "nanotrack_v2" / "backbone.onnx", "head": models / "nanotrack_v2" / "head.onnx"}
    spec = get_spec("nanotrack-v2")
    reference, simulated = (spec.build(files, RuntimeConfig(backend=b, intra_op_threads=1))
                            for b in ("onnxruntime", "rknn-sim"))
    frames = [cv2.imread(str(p)) for p in sorted((folder / "img").glob("*.jpg"))]
    reference.init(frames[0], box)
    simulated.init(frames[0], box)
    shifts, ious = [], []
    for frame in frames[1:]:
        a = reference.detect(frame, box.center, box.size)
        b = simulated.detect(frame, box.center, box.size)
        shifts.append(np.abs(np.subtract(a.box.as_tuple(), b.box.as_tuple())).max())
        ious.append(a.box.iou(b.box))
        box = a.box
    assert len(shifts) == 119
    # measured: median 0.016 px, worst 0.56 px; IoU median 0.999, worst 0.93 (a 19 px wide box)
    assert np.median(shifts) < 0.05 and max(shifts) < 1.0, (np.median(shifts), max(shifts))
    assert np.mean(ious) > 0.99 and min(ious) > 0.9, (np.mean(ious), min(ious))
    assert max(shifts) > 0  # the simulator ran: fp16 is not onnxruntime's fp32 to the last bit
