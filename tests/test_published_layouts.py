"""UAV123 (with its toolkit's frame ranges), TC128, NfS and TrackingNet folders as they
are published, built from a shared sequence's real frames: found below a root, cut to
the frames their rows belong to, their absent frames absent, and evaluated by
``hclt eval``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hclt_process import hclt_here

from hclt_cli.errors import DatasetError
from hclt_cli.eval.datasets import discover, load_sequence

FRAMES = 30


def crossing(data_root: Path) -> tuple[list[Path], list[list[float]]]:
    """The first frames of Crossing and their x,y,w,h rows."""
    src = data_root / "otb" / "Crossing"
    frames = sorted((src / "img").iterdir())[:FRAMES]
    rows = [[float(v) for v in r.replace("\t", ",").split(",")]
            for r in (src / "groundtruth_rect.txt").read_text().splitlines()[:FRAMES]]
    return frames, rows


def link_frames(folder: Path, frames: list[Path], name: str) -> None:
    folder.mkdir(parents=True)
    for i, frame in enumerate(frames, start=1):
        (folder / name.format(i)).symlink_to(frame.resolve())


def xywh(rows: list[list[float]]) -> str:
    return "".join(",".join(f"{v:g}" for v in r) + "\n" for r in rows)


# The published file's long lines, each split in two here (implicit concatenation, same text).
CONFIG_SEQS = (
    r"""function seqs=configSeqs

seqUAV20L = {struct('name','crossing','path','D:\data_seq\UAV123\crossing\','startFrame',1,'endFrame',30,"""
    r"""'nz',6,'ext','jpg','init_rect', [0,0,0,0])};

seqUAV123={struct('name','crossing_1','path','D:\data_seq\UAV123\crossing\','startFrame',1,'endFrame',12,"""
    r"""'nz',6,'ext','jpg','init_rect', [0,0,0,0]),...
    struct('name','crossing_2','path','D:\data_seq\UAV123\crossing\','startFrame',16,'endFrame',30,"""
    r"""'nz',6,'ext','jpg','init_rect', [0,0,0,0])};

seqs = seqUAV123;
"""
)


def uav123_download(root: Path, data_root: Path, config: bool = True) -> Path:
    """``UAV123/data_seq/UAV123/crossing/000001.jpg``, two pieces of it in ``anno/UAV123``
    (frame 20 absent, as NaN) and the whole in ``anno/UAV20L``; ``configSeqs.m`` in a
    toolkit folder beside them."""
    frames, rows = crossing(data_root)
    top = root / "UAV123"
    link_frames(top / "data_seq" / "UAV123" / "crossing", frames, "{:06d}.jpg")
    (top / "anno" / "UAV123").mkdir(parents=True)
    (top / "anno" / "UAV20L").mkdir(parents=True)
    (top / "anno" / "UAV123" / "crossing_1.txt").write_text(xywh(rows[:12]))
    piece = [r if i != 19 else [math.nan] * 4 for i, r in enumerate(rows)][15:]
    (top / "anno" / "UAV123" / "crossing_2.txt").write_text(xywh(piece))
    (top / "anno" / "UAV20L" / "crossing.txt").write_text(xywh(rows))
    if config:
        (top / "toolkit").mkdir()
        (top / "toolkit" / "configSeqs.m").write_text(CONFIG_SEQS)
    return top


def test_uav123_pieces_are_cut_by_the_toolkits_frame_ranges(tmp_path, data_root):
    uav123_download(tmp_path, data_root)
    whole = load_sequence(data_root / "otb" / "Crossing")
    found = {s.name: s for s in discover(tmp_path, "uav123")}
    assert set(found) == {"crossing_1", "crossing_2"} and found["crossing_1"].layout == "uav123"
    first, second = found["crossing_1"], found["crossing_2"]
    assert [p.name for p in first.frames] == [f"{i:06d}.jpg" for i in range(1, 13)]
    assert [p.name for p in second.frames] == [f"{i:06d}.jpg" for i in range(16, 31)]
    assert first.gt == whole.gt[:12]
    assert second.gt[0] == whole.gt[15] and second.gt[4] is None  # frame 20: NaN, absent
    assert [s.name for s in discover(tmp_path, "uav20l")] == ["crossing"]
    assert discover(tmp_path, "uav20l")[0].gt == whole.gt[:FRAMES]


def test_uav123_without_its_frame_ranges_or_with_a_wrong_one_is_one_line(tmp_path, data_root):
    top = uav123_download(tmp_path, data_root, config=False)
    with pytest.raises(DatasetError, match="crossing_1: .*configSeqs.m") as missing:
        discover(tmp_path, "uav123")
    assert "\n" not in str(missing.value)
    assert [s.name for s in discover(tmp_path, "uav20l")] == ["crossing"]  # whole folders need no range
    (top / "configSeqs.m").write_text(CONFIG_SEQS.replace("'endFrame',12", "'endFrame',13"))
    with pytest.raises(DatasetError, match=r"crossing_1: 12 GT rows but configSeqs.m gives frames 1..13"):
        discover(tmp_path, "uav123")
    with pytest.raises(DatasetError, match=r"no anno/UAV123_10fps/ \(sets here: UAV123, UAV20L\)"):
        discover(tmp_path, "uav123_10fps")


def test_tc128_reads_the_frame_range_its_rows_cover(tmp_path, data_root):
    frames, rows = crossing(data_root)
    seq = tmp_path / "Crossing_ce"
    link_frames(seq / "img", frames, "{:04d}.jpg")
    (seq / "Crossing_ce_gt.txt").write_text(xywh(rows[2:]))
    (seq / "Crossing_ce_frames.txt").write_text("3,30\n")
    found = discover(tmp_path, "tc128")
    assert [(s.name, s.layout) for s in found] == [("Crossing_ce", "tc128")]
    assert found[0].frames[0].name == "0003.jpg" and len(found[0].frames) == FRAMES - 2
    assert found[0].gt == load_sequence(data_root / "otb" / "Crossing").gt[2:FRAMES]
    (seq / "Crossing_ce_frames.txt").write_text("1,30\n")
    with pytest.raises(DatasetError, match="28 rows in Crossing_ce_gt.txt but frames 1..30"):
        discover(tmp_path, "tc128")


def test_nfs_reads_its_vatic_rows_at_30_fps_and_lost_frames_are_absent(tmp_path, data_root):
    """The 30 FPS folder carries the 240 FPS annotation (eight rows per frame), as some do."""
    frames, rows = crossing(data_root)
    rate = tmp_path / "crossing" / "30"
    link_frames(rate / "crossing", frames, "{:05d}.jpg")
    lines = []
    for k in range(FRAMES * 8):
        x, y, w, h = rows[k // 8]
        lost = 1 if k // 8 == 5 else 0
        lines.append(f'1 {x:g} {y:g} {x + w:g} {y + h:g} {k + 1} {lost} 0 {int(k % 8 != 0)} "person"')
    (rate / "crossing.txt").write_text("\n".join(lines) + "\n")
    found = discover(tmp_path, "nfs")
    assert [(s.name, s.layout) for s in found] == [("crossing", "nfs")] and len(found[0].frames) == FRAMES
    whole = load_sequence(data_root / "otb" / "Crossing").gt[:FRAMES]
    assert found[0].gt[5] is None
    assert all(a == b for i, (a, b) in enumerate(zip(found[0].gt, whole, strict=True)) if i != 5)
    with pytest.raises(DatasetError, match="no 240 FPS annotation"):
        discover(tmp_path, "nfs240")


def test_trackingnet_train_splits_are_read_and_test_is_refused(tmp_path, data_root):
    frames, rows = crossing(data_root)
    for split, anno_rows in (("TRAIN_0", rows), ("TEST", rows[:1])):
        link_frames(tmp_path / split / "frames" / "vid_a", frames, "{}.jpg")
        (tmp_path / split / "anno").mkdir(parents=True)
        (tmp_path / split / "anno" / "vid_a.txt").write_text(xywh(anno_rows))
    # frames are named 0.jpg, 1.jpg, …: natural order, not 0, 1, 10, 11, …
    found = discover(tmp_path / "TRAIN_0", "trackingnet")
    assert [(s.name, s.layout) for s in found] == [("vid_a", "trackingnet")]
    assert [p.name for p in found[0].frames][9:12] == ["10.jpg", "11.jpg", "12.jpg"]
    with pytest.raises(DatasetError, match="evaluation server"):
        discover(tmp_path / "TEST", "trackingnet")


@pytest.mark.slow
def test_hclt_eval_scores_the_uav123_pieces(tmp_path, data_root, model_dir):
    uav123_download(tmp_path / "data", data_root)
    result = hclt_here("eval", "--root", str(tmp_path / "data"), "--dataset", "UAV123", "--trackers", "kcf",
                       "--results", str(tmp_path / "results"), "--no-plots", "--model-dir", str(model_dir))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "results" / "uav123" / "report.json").read_text())
    scored = report["trackers"]["kcf"]["sequences"]
    assert {name: seq["n_scored"] for name, seq in scored.items()} == {"crossing_1": 12, "crossing_2": 14}
