"""LaSOT and GOT-10k folders as they are published, built from a shared sequence's real
frames: found below a root next to OTB and VOT folders, their absent frames absent, and
evaluated by ``hclt eval``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hclt_process import hclt_here

from hclt_cli.errors import DatasetError
from hclt_cli.eval.datasets import discover, load_sequence

FRAMES = 30


def crossing(data_root: Path) -> tuple[list[Path], list[str]]:
    src = data_root / "otb" / "Crossing"
    frames = sorted((src / "img").iterdir())[:FRAMES]
    rows = [",".join(r.replace("\t", ",").split(",")) for r in
            (src / "groundtruth_rect.txt").read_text().splitlines()[:FRAMES]]
    return frames, rows


def lasot_sequence(root: Path, data_root: Path, occluded: set[int], out_of_view: set[int]) -> Path:
    """``<class>/<class>-N/img/00000001.jpg`` with the two flag files, one comma-separated line each."""
    frames, rows = crossing(data_root)
    seq = root / "person" / "person-7"
    (seq / "img").mkdir(parents=True)
    for i, frame in enumerate(frames, start=1):
        (seq / "img" / f"{i:08d}.jpg").symlink_to(frame.resolve())
    (seq / "groundtruth.txt").write_text("\n".join(rows) + "\n")
    (seq / "full_occlusion.txt").write_text(",".join("1" if i in occluded else "0" for i in range(FRAMES)))
    (seq / "out_of_view.txt").write_text(",".join("1" if i in out_of_view else "0" for i in range(FRAMES)))
    (seq / "nlp.txt").write_text("a person crossing the road\n")
    return seq


def got10k_sequence(root: Path, data_root: Path, absent: set[int], covered: set[int], split: str = "val") -> Path:
    """``val/GOT-10k_Val_000001/00000001.jpg`` with ``absence.label`` and ``cover.label``."""
    frames, rows = crossing(data_root)
    seq = root / split / f"GOT-10k_{split.title()}_000001"
    seq.mkdir(parents=True)
    for i, frame in enumerate(frames, start=1):
        (seq / f"{i:08d}.jpg").symlink_to(frame.resolve())
    (seq / "groundtruth.txt").write_text("\n".join(rows if split == "val" else rows[:1]) + "\n")
    (seq / "absence.label").write_text("".join("1\n" if i in absent else "0\n" for i in range(FRAMES)))
    (seq / "cover.label").write_text("".join("0\n" if i in covered else "8\n" for i in range(FRAMES)))
    (seq / "meta_info.ini").write_text("[METAINFO]\nobject_class: person\n")
    return seq


def test_lasot_flags_mark_frames_absent(tmp_path, data_root):
    seq = lasot_sequence(tmp_path, data_root, occluded={3, 4}, out_of_view={10})
    found = discover(tmp_path, "lasot")
    assert [s.name for s in found] == ["person-7"] and found[0].layout == "lasot"
    assert len(found[0].frames) == FRAMES and found[0].frames[0].name == "00000001.jpg"
    assert [i for i, box in enumerate(found[0].gt) if box is None] == [3, 4, 10]
    assert found[0].gt[0] == load_sequence(data_root / "otb" / "Crossing").gt[0]
    (seq / "out_of_view.txt").write_text("0,1")
    with pytest.raises(DatasetError, match="2 values .* but 30 frames"):
        discover(tmp_path, "lasot")


def test_got10k_absence_and_zero_cover_are_absent_and_its_test_split_is_refused(tmp_path, data_root):
    got10k_sequence(tmp_path, data_root, absent={5}, covered={6, 7})
    found = discover(tmp_path / "val", "got10k")
    assert [s.name for s in found] == ["GOT-10k_Val_000001"] and found[0].layout == "got10k"
    assert [i for i, box in enumerate(found[0].gt) if box is None] == [5, 6, 7]
    assert found[0].attributes == ()  # its .label files are per-frame values, not VOT tags
    got10k_sequence(tmp_path, data_root, absent=set(), covered=set(), split="test")
    with pytest.raises(DatasetError, match="evaluation server"):
        discover(tmp_path / "test", "got10k")


def test_layouts_mix_below_one_root(tmp_path, data_root):
    lasot_sequence(tmp_path / "lasot", data_root, occluded=set(), out_of_view=set())
    got10k_sequence(tmp_path / "got", data_root, absent=set(), covered=set())
    (tmp_path / "otb").symlink_to((data_root / "otb" / "Crossing").resolve(), target_is_directory=True)
    assert {(s.name, s.layout) for s in discover(tmp_path)} == {
        ("person-7", "lasot"), ("GOT-10k_Val_000001", "got10k"), ("otb", "otb")}


@pytest.mark.slow
def test_hclt_eval_scores_a_lasot_root_with_its_absent_frames(tmp_path, data_root, model_dir):
    lasot_sequence(tmp_path / "data", data_root, occluded={12, 13, 14}, out_of_view=set())
    result = hclt_here("eval", "--root", str(tmp_path / "data"), "--dataset", "LaSOT", "--trackers", "kcf",
                       "--results", str(tmp_path / "results"), "--longterm", "--model-dir", str(model_dir))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "results" / "lasot" / "report.json").read_text())
    scored = report["trackers"]["kcf"]["sequences"]
    assert set(scored) == {"person-7"} and scored["person-7"]["n_scored"] == FRAMES - 3  # absent: not scored
    assert report["longterm"]["kcf"]["redetection"]["absent_frames"] == 3
