"""Rockchip's own rknn-toolkit2 (its environment made by tests/rknn_toolkit.py): it
converts NanoTrack v2 as ``hclt models export-rknn`` asks, its simulator agrees with
onnxruntime on every network, and a sequence tracked through the ``rknn-sim`` backend
gives onnxruntime's boxes — alone and as the ``rk3588`` profile's hybrid.

This is the one place the RKNN path meets Rockchip's software rather than stand-ins
(tests/rknn_fakes.py); nothing here runs on a board.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import hclt_process
import numpy as np
import pytest
from rknn_toolkit import rknn_venv

from hclt_cli import Box, track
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
    result = hclt_process.hclt("models", "export-rknn", "nanotrack_v2", env=env, clean=True, timeout=300)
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


@pytest.mark.parametrize("tracker", ["nanotrack-v2", "hclt:nanotrack-v2"])
def test_a_sequence_through_the_simulator_gives_onnxruntimes_boxes(converted, data_root, monkeypatch, tracker):
    models, venv, _ = converted
    monkeypatch.setenv("HCLT_RKNN_TOOLKIT", str(venv))
    folder = data_root / SEQUENCE
    first = Box(*map(float, (folder / "groundtruth_rect.txt").read_text().split("\n")[0].replace("\t", ",").split(",")))
    runs = {}
    for backend in ("onnxruntime", "rknn-sim"):
        updates = track(folder / "img", first, tracker, device="rk3588", model_dir=models,
                        params={"runtime.backend": backend})
        runs[backend] = [u.box for u in updates]
    reference, simulated = runs["onnxruntime"], runs["rknn-sim"]
    assert len(reference) == len(simulated) == 120
    ious = np.array([a.iou(b) for a, b in zip(reference, simulated, strict=True)])
    assert ious.min() > 0.9 and ious.mean() > 0.98, (ious.min(), ious.mean())
