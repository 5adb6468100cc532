"""got10k's own OTB experiment runs an hclt tracker through the adapter on two shared
sequences, and got10k's success score of those boxes agrees with hclt's."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from got10k.datasets import OTB
from got10k.experiments import ExperimentOTB

from hclt_cli.eval.datasets import load_sequence
from hclt_cli.eval.metrics import sequence_metrics
from hclt_cli.geometry import Box
from hclt_cli.integrations.got10k import Got10kTracker

SEQUENCES = ("Crossing", "Biker")

pytestmark = pytest.mark.slow


class LocalExperimentOTB(ExperimentOTB):
    """got10k's OTB experiment on the sequences present below ``root_dir``: its own
    constructor downloads the missing ones of OTB-100, which needs the internet; the run
    and the report are got10k's, unchanged."""

    def __init__(self, root_dir: Path, result_dir: Path, report_dir: Path) -> None:
        self.dataset = OTB(str(root_dir), 2015, download=False)
        self.result_dir = os.path.join(result_dir, "OTB2015")
        self.report_dir = os.path.join(report_dir, "OTB2015")
        self.nbins_iou = 21
        self.nbins_ce = 51


def test_got10k_runs_hclt_and_scores_it_as_hclt_does(tmp_path, data_root, model_dir):
    root = tmp_path / "otb"
    root.mkdir()
    for name in SEQUENCES:
        (root / name).symlink_to((data_root / "otb" / name).resolve(), target_is_directory=True)
    experiment = LocalExperimentOTB(root, tmp_path / "results", tmp_path / "reports")
    assert sorted(experiment.dataset.seq_names) == sorted(SEQUENCES)
    with Got10kTracker("hclt:vittrack", model_dir=model_dir) as tracker:
        assert tracker.name == "hclt_vittrack"
        experiment.run(tracker)
    got10k_score = experiment.report([tracker.name])[tracker.name]["overall"]["success_score"]

    aucs = []
    for name in SEQUENCES:
        rows = np.loadtxt(tmp_path / "results" / "OTB2015" / tracker.name / f"{name}.txt", delimiter=",")
        seq = load_sequence(data_root / "otb" / name)
        assert len(rows) == len(seq.frames)
        aucs.append(sequence_metrics(name, [Box(*map(float, r)) for r in rows], seq.gt).auc)
    hclt_score = float(np.mean(aucs))
    print(f"got10k success {got10k_score:.4f}, hclt AUC of the same boxes {hclt_score:.4f}")
    assert got10k_score == pytest.approx(hclt_score, abs=0.005), (got10k_score, hclt_score)
    assert hclt_score > 0.5  # it tracked: ViTTrack's hybrid holds both targets
    report = json.loads((tmp_path / "reports" / "OTB2015" / tracker.name / "performance.json").read_text())
    assert set(report[tracker.name]["seq_wise"]) == set(SEQUENCES)
