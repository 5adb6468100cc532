"""Dataset discovery and reading on fabricated folders, plus one check on the real data.

Discovery never decodes images, so most folders hold empty files named like frames; the
``read_frame`` tests write real (tiny) images.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from hclt_cli.errors import DatasetError, InputError
from hclt_cli.eval.datasets import (
    discover,
    load_sequence,
    load_sequences,
    natural_key,
    read_frame,
)
from hclt_cli.geometry import Box


def make_frames(folder: Path, names: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_bytes(b"")


def numbered(first: int, last: int, digits: int = 4, ext: str = "jpg") -> list[str]:
    return [f"{n:0{digits}d}.{ext}" for n in range(first, last + 1)]


def gt_rows(n: int, offset: int = 0) -> str:
    """``n`` distinct rows: row k (1-based) is ``k+offset, 2*k, 10, 20``."""
    return "".join(f"{k + offset},{2 * k},10,20\n" for k in range(1, n + 1))


def make_otb(
    root: Path, name: str, frames: list[str], gt: str | dict[str, str] | None = None
) -> Path:
    """An OTB folder; ``gt`` is the text of groundtruth_rect.txt (default: one row per
    frame) or a mapping of annotation file names to their text."""
    folder = root / name
    make_frames(folder / "img", frames)
    if gt is None:
        gt = gt_rows(len(frames))
    files = gt if isinstance(gt, dict) else {"groundtruth_rect.txt": gt}
    for file, text in files.items():
        (folder / file).write_text(text)
    return folder


def make_vot(root: Path, name: str, frames: list[str], gt: str, color: bool = False) -> Path:
    folder = root / name
    make_frames(folder / "color" if color else folder, frames)
    (folder / "groundtruth.txt").write_text(gt)
    if color:
        (folder / "sequence").write_text(f"channels.color=color/%08d.jpg\nname={name}\n")
    return folder


# --- OTB layout ------------------------------------------------------------------------


@pytest.mark.parametrize("sep", [",", "\t", " ", ", "])
def test_otb_delimiters(tmp_path: Path, sep: str) -> None:
    text = sep.join(["1", "2.5", "30", "40"]) + "\n" + sep.join(["3", "4", "5", "6"]) + "\n"
    folder = make_otb(tmp_path, "Seq", numbered(1, 2), text)
    seq = load_sequence(folder)
    assert seq.gt == (Box(1, 2.5, 30, 40), Box(3, 4, 5, 6))
    assert seq.layout == "otb" and seq.name == "Seq" and seq.path == folder
    assert seq.init_box == Box(1, 2.5, 30, 40)


def test_trailing_empty_lines_ignored_inner_empty_line_rejected(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "Seq", numbered(1, 2), gt_rows(2) + "\n\n  \n")
    assert len(load_sequence(folder).gt) == 2
    (folder / "groundtruth_rect.txt").write_text("1,2,3,4\n\n5,6,7,8\n")
    with pytest.raises(DatasetError, match=r"groundtruth_rect.txt:2: empty line"):
        load_sequence(folder)


def test_absent_rows_are_none_and_kept_in_place(tmp_path: Path) -> None:
    rows = "1,2,3,4\nNaN,NaN,NaN,NaN\nnan,nan,nan,nan\n0,0,0,0\n5,5,0,7\n5,5,7,-1\n0,0,8,9\n"
    folder = make_otb(tmp_path, "Seq", numbered(1, 7), rows)
    gt = load_sequence(folder).gt
    # x = y = 0 is a legitimate box at the image corner, unlike the MATLAB toolkit's rule.
    assert gt == (Box(1, 2, 3, 4), None, None, None, None, None, Box(0, 0, 8, 9))


def test_vot_convention_keeps_degenerate_sizes(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "Seq", numbered(1, 3), "1,2,3,4\n5,5,0,7\n0,0,0,0\n")
    assert load_sequence(folder, dataset="vot").gt == (Box(1, 2, 3, 4), Box(5, 5, 0, 7), None)


def test_first_frame_absent_has_no_init_box(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "Seq", numbered(1, 2), "NaN,NaN,NaN,NaN\n1,2,3,4\n")
    seq = load_sequence(folder)
    with pytest.raises(DatasetError, match="Seq: the first frame has no GT box"):
        _ = seq.init_box


@pytest.mark.parametrize("n_frames", [4, 6])
def test_frame_count_must_match_gt_rows(tmp_path: Path, n_frames: int) -> None:
    folder = make_otb(tmp_path, "Walker", numbered(1, n_frames), gt_rows(5))
    with pytest.raises(DatasetError) as err:
        load_sequence(folder)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("Walker:") and f"{n_frames} frames" in message and "5 rows" in message


def test_natural_sort_mixed_extensions_hidden_files_skipped(tmp_path: Path) -> None:
    names = ["10.jpg", "2.png", "1.JPG", "3.jpeg", "._1.jpg", "notes.txt"]
    folder = make_otb(tmp_path, "Seq", names, gt_rows(4))
    seq = load_sequence(folder)
    assert [f.name for f in seq.frames] == ["1.JPG", "2.png", "3.jpeg", "10.jpg"]
    assert seq.gt[3] == Box(4, 8, 10, 20)


def test_natural_key_orders_numbers_and_ignores_case() -> None:
    names = ["Jogging.10", "bag", "Jogging.2", "Biker", "Car24", "car4"]
    expected = ["bag", "Biker", "car4", "Car24", "Jogging.2", "Jogging.10"]
    assert sorted(names, key=natural_key) == expected


def test_generic_numbered_annotations_become_targets(tmp_path: Path) -> None:
    folder = make_otb(
        tmp_path,
        "Pair",
        numbered(1, 3),
        {"groundtruth_rect.1.txt": gt_rows(3), "groundtruth_rect.2.txt": gt_rows(3, offset=100)},
    )
    first, second = load_sequences(folder)
    assert (first.name, second.name) == ("Pair.1", "Pair.2")
    assert first.frames == second.frames
    assert first.gt[0] == Box(1, 2, 10, 20) and second.gt[0] == Box(101, 2, 10, 20)
    with pytest.raises(DatasetError, match=r"holds 2 targets \(Pair.1, Pair.2\)"):
        load_sequence(folder)


def test_unreadable_ground_truth(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "Seq", numbered(1, 2), "1,2,3,4\n1,2,x,4\n")
    with pytest.raises(DatasetError, match=r"groundtruth_rect.txt:2: not a row of numbers"):
        load_sequence(folder)
    (folder / "groundtruth_rect.txt").write_text("1,2,3,4\n1,2,3\n")
    with pytest.raises(DatasetError, match=r":2: 3 values, expected 4"):
        load_sequence(folder)
    (folder / "groundtruth_rect.txt").write_bytes(b"\xff\xfe\x00\x81garbage\n")
    with pytest.raises(DatasetError, match="Seq: .*groundtruth_rect.txt is not a text file of boxes"):
        load_sequence(folder)
    (folder / "groundtruth_rect.txt").write_text("\n\n")
    with pytest.raises(DatasetError, match="is empty"):
        load_sequence(folder)


def test_otb_folder_without_img(tmp_path: Path) -> None:
    folder = tmp_path / "Seq"
    folder.mkdir()
    (folder / "groundtruth_rect.txt").write_text(gt_rows(2))
    with pytest.raises(DatasetError, match="no img/ folder"):
        load_sequence(folder)


# --- VOT layout ------------------------------------------------------------------------


def test_vot_polygons_flat_png(tmp_path: Path) -> None:
    gt = "10,20,30,20,30,60,10,60\n334.5,128,438,188,396,260.5,292,200\n0,0,0,0,0,0,0,0\n"
    folder = make_vot(tmp_path, "bag", numbered(1, 3, digits=8, ext="png"), gt)
    seq = load_sequence(folder)
    assert seq.layout == "vot"
    assert seq.gt[0] == Box(10, 20, 20, 40)
    assert seq.gt[1] == Box(292, 128, 438 - 292, 260.5 - 128)
    assert seq.gt[2] is None
    assert seq.attributes == ()


def test_vot_color_folder_tags_and_nan_rows(tmp_path: Path) -> None:
    gt = "1,2,3,4\nnan,nan,nan,nan\n5,6,7,8\n"
    folder = make_vot(tmp_path, "yamaha", numbered(1, 3, digits=8), gt, color=True)
    (folder / "occlusion.tag").write_text("0\n1\n0\n")
    (folder / "camera_motion.label").write_text("1\n1\n1\n")
    (folder / "size_change.tag").write_text("0\n0\n0\n")
    (folder / "practical.value").write_text("1\n1\n1\n")
    seq = load_sequence(folder)
    assert [f.parent.name for f in seq.frames] == ["color"] * 3
    assert seq.gt == (Box(1, 2, 3, 4), None, Box(5, 6, 7, 8))
    assert seq.attributes == ("camera_motion", "occlusion")


def test_vot_extra_frames_and_masks_rejected(tmp_path: Path) -> None:
    folder = make_vot(tmp_path, "book", numbered(1, 3, digits=8), "1,2,3,4\n5,6,7,8\n", color=True)
    with pytest.raises(DatasetError, match=r"book: 3 frames in .*color but 2 rows in groundtruth"):
        load_sequence(folder)
    (folder / "groundtruth.txt").write_text("m10,20,3,3,1,0,1\n1,2,3,4\n5,6,7,8\n")
    with pytest.raises(DatasetError, match="segmentation masks"):
        load_sequence(folder)


# --- discovery -------------------------------------------------------------------------


def test_discover_nested_mixed_layouts_sorted(tmp_path: Path) -> None:
    make_otb(tmp_path / "otb", "Girl", numbered(1, 3))
    make_otb(tmp_path / "otb" / "more", "Biker", numbered(1, 2))
    make_vot(tmp_path / "vot", "bag", numbered(1, 2, digits=8), "1,2,3,4\n5,6,7,8\n")
    make_vot(tmp_path / "vot", "book", numbered(1, 2, digits=8), "1,2,3,4\n5,6,7,8\n", color=True)
    (tmp_path / "notes").mkdir()
    seqs = discover(tmp_path)
    assert [(s.name, s.layout, len(s.frames)) for s in seqs] == [
        ("bag", "vot", 2),
        ("Biker", "otb", 2),
        ("book", "vot", 2),
        ("Girl", "otb", 3),
    ]


def test_discover_follows_symlinks_once(tmp_path: Path) -> None:
    make_otb(tmp_path / "data", "Girl", numbered(1, 3))
    (tmp_path / "data" / "alias").symlink_to(tmp_path / "data", target_is_directory=True)
    assert [s.name for s in discover(tmp_path)] == ["Girl"]


def test_discover_rejects_duplicate_names(tmp_path: Path) -> None:
    make_otb(tmp_path / "a", "Girl", numbered(1, 2))
    make_otb(tmp_path / "b", "Girl", numbered(1, 2))
    with pytest.raises(DatasetError, match="sequence name 'Girl' twice"):
        discover(tmp_path)


def test_discover_errors_are_one_liners(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="is not a directory") as missing:
        discover(tmp_path / "nowhere")
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    with pytest.raises(DatasetError, match="no sequence below") as empty:
        discover(tmp_path / "empty")
    assert "\n" not in str(missing.value) and "\n" not in str(empty.value)
    with pytest.raises(DatasetError, match="not a sequence folder"):
        load_sequence(tmp_path / "empty")
    with pytest.raises(InputError, match="unknown dataset 'imagenet-vid'"):
        discover(tmp_path, dataset="imagenet-vid")


# --- OTB-100 quirks --------------------------------------------------------------------


def test_david_gt_starts_at_frame_300(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "David", numbered(1, 770), gt_rows(471))
    seq = load_sequence(folder)
    assert len(seq.frames) == len(seq.gt) == 471
    assert (seq.frames[0].name, seq.frames[-1].name) == ("0300.jpg", "0770.jpg")
    assert seq.init_box == Box(1, 2, 10, 20)  # GT row 1 belongs to frame 300
    assert seq.gt[-1] == Box(471, 942, 10, 20)


def test_quirk_name_lookup_ignores_case(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "david", numbered(1, 770), gt_rows(471))
    assert load_sequence(folder).frames[0].name == "0300.jpg"


def test_david_missing_frames_and_wrong_rows(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "David", numbered(1, 500), gt_rows(471))
    expected = r"David: 201 frames in 0300.jpg..0770.jpg but 471 rows.*first missing: 0501.jpg"
    with pytest.raises(DatasetError, match=expected):
        load_sequence(folder)
    make_frames(folder / "img", numbered(501, 770))
    (folder / "groundtruth_rect.txt").write_text(gt_rows(770))
    with pytest.raises(DatasetError, match="David: 770 rows .* expects 471"):
        load_sequence(folder)


def test_quirks_do_not_apply_under_vot_conventions(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "David", numbered(1, 770), gt_rows(471))
    with pytest.raises(DatasetError, match="David: 770 frames .* but 471 rows"):
        load_sequence(folder, dataset="vot")


@pytest.mark.parametrize("name", ["Jogging", "Skating2"])
def test_two_target_sequences(tmp_path: Path, name: str) -> None:
    n = {"Jogging": 307, "Skating2": 473}[name]
    make_otb(
        tmp_path,
        name,
        numbered(1, n),
        {"groundtruth_rect.1.txt": gt_rows(n), "groundtruth_rect.2.txt": gt_rows(n, offset=50)},
    )
    seqs = discover(tmp_path)
    assert [s.name for s in seqs] == [f"{name}.1", f"{name}.2"]
    assert seqs[0].frames == seqs[1].frames and len(seqs[0].frames) == n
    assert seqs[0].init_box == Box(1, 2, 10, 20) and seqs[1].init_box == Box(51, 2, 10, 20)


def test_human4_uses_second_annotation(tmp_path: Path) -> None:
    files = {"groundtruth_rect.1.txt": "", "groundtruth_rect.2.txt": gt_rows(667)}
    make_otb(tmp_path, "Human4", numbered(1, 667), files)
    (seq,) = discover(tmp_path)
    assert seq.name == "Human4" and len(seq.frames) == 667
    # The same files in a folder the table does not know: the empty file is an error.
    make_otb(tmp_path / "copy", "Human4b", numbered(1, 667), files)
    with pytest.raises(DatasetError, match=r"Human4b.1: .*groundtruth_rect.1.txt is empty"):
        discover(tmp_path / "copy")


@pytest.mark.parametrize(
    ("name", "start", "end"), [("BlurCar1", 247, 988), ("BlurCar3", 3, 359), ("BlurCar4", 18, 397)]
)
def test_blurcar_start_frames(tmp_path: Path, name: str, start: int, end: int) -> None:
    folder = make_otb(tmp_path, name, numbered(start, end), gt_rows(end - start + 1))
    seq = load_sequence(folder)
    assert seq.frames[0].name == f"{start:04d}.jpg" and seq.frames[-1].name == f"{end:04d}.jpg"
    assert len(seq.gt) == end - start + 1


@pytest.mark.parametrize(
    ("name", "end"), [("Football1", 74), ("Freeman3", 460), ("Freeman4", 283), ("Diving", 215)]
)
def test_extra_trailing_frames_are_dropped(tmp_path: Path, name: str, end: int) -> None:
    folder = make_otb(tmp_path, name, numbered(1, end + 30), gt_rows(end))
    seq = load_sequence(folder)
    assert len(seq.frames) == end and seq.frames[-1].name == f"{end:04d}.jpg"
    # Without the table the same folder is a count mismatch.
    renamed = folder.rename(tmp_path / f"{name}_clip")
    with pytest.raises(DatasetError, match=f"{end + 30} frames .* but {end} rows"):
        load_sequence(renamed)


def test_tiger1_omits_first_five_frames(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "Tiger1", numbered(1, 354), gt_rows(354))
    seq = load_sequence(folder)
    assert len(seq.frames) == len(seq.gt) == 349
    assert seq.frames[0].name == "0006.jpg"
    assert seq.init_box == Box(6, 12, 10, 20)  # GT row 6 stays with frame 6


def test_board_five_digit_names(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "Board", numbered(1, 698, digits=5), gt_rows(698))
    seq = load_sequence(folder)
    assert seq.frames[0].name == "00001.jpg" and seq.frames[-1].name == "00698.jpg"
    (folder / "groundtruth_rect.txt").write_text(gt_rows(698))
    (folder / "img" / "00300.jpg").unlink()
    with pytest.raises(DatasetError, match="first missing: 00300.jpg"):
        load_sequence(folder)


@pytest.mark.parametrize("ext", ["png", "jpg"])
def test_kitesurf_png_or_jpg_frames(tmp_path: Path, ext: str) -> None:
    folder = make_otb(tmp_path, "KiteSurf", numbered(1, 84, ext=ext), gt_rows(84))
    seq = load_sequence(folder)
    assert len(seq.frames) == 84 and {f.suffix for f in seq.frames} == {f".{ext}"}


def test_quirk_rejects_two_files_for_one_frame(tmp_path: Path) -> None:
    folder = make_otb(tmp_path, "KiteSurf", numbered(1, 84, ext="png") + ["0007.jpg"], gt_rows(84))
    with pytest.raises(DatasetError, match="two files for frame 7"):
        load_sequence(folder)


# --- frames ----------------------------------------------------------------------------


def write_image(path: Path, image: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), image)
    return path


def test_read_frame_color_jpg_and_png(tmp_path: Path) -> None:
    image = np.zeros((6, 8, 3), np.uint8)
    image[..., 0] = 200  # blue: BGR order must survive
    for ext in ("png", "jpg"):
        frame = read_frame(write_image(tmp_path / f"c.{ext}", image))
        assert frame.shape == (6, 8, 3) and frame.dtype == np.uint8
        assert abs(int(frame[3, 4, 0]) - 200) <= 3 and int(frame[3, 4, 2]) <= 3


def test_read_frame_gray_16bit_alpha(tmp_path: Path) -> None:
    gray = np.full((5, 7), 77, np.uint8)
    frame = read_frame(write_image(tmp_path / "g.png", gray))
    assert frame.shape == (5, 7, 3) and (frame == 77).all()

    deep = np.full((5, 7), 65535, np.uint16)
    deep[0, 0] = 257 * 10
    frame = read_frame(write_image(tmp_path / "d.png", deep))
    assert frame.dtype == np.uint8 and frame.shape == (5, 7, 3)
    assert frame[1, 1, 0] == 255 and frame[0, 0, 0] == 10

    rgba = np.zeros((5, 7, 4), np.uint8)
    rgba[..., 1] = 90
    rgba[..., 3] = 0
    frame = read_frame(write_image(tmp_path / "a.png", rgba))
    assert frame.shape == (5, 7, 3) and (frame[..., 1] == 90).all()


def test_read_frame_errors(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="cannot read frame"):
        read_frame(tmp_path / "missing.jpg")
    (tmp_path / "empty.jpg").write_bytes(b"")
    (tmp_path / "junk.jpg").write_bytes(b"not an image at all")
    for name in ("empty.jpg", "junk.jpg"):
        with pytest.raises(DatasetError, match=f"cannot decode frame .*{name}") as err:
            read_frame(tmp_path / name)
        assert "\n" not in str(err.value)


# --- the real sequences ----------------------------------------------------------------


def test_real_data_matches_index(data_root: Path) -> None:
    """All sequences of the shared copy, with the frame and absence counts of index.csv,
    and a first frame that decodes at the listed resolution."""
    with (data_root / "index.csv").open(newline="") as fh:
        index = {row["name"]: row for row in csv.DictReader(fh)}
    assert index, f"{data_root / 'index.csv'} lists no sequence"
    seqs = {s.name: s for s in discover(data_root)}
    assert sorted(seqs) == sorted(index)
    for name, row in index.items():
        seq = seqs[name]
        assert seq.layout == row["layout"], name
        assert len(seq.frames) == len(seq.gt) == int(row["frames"]), name
        assert sum(box is None for box in seq.gt) == int(row["absent_frames"]), name
        assert all(math.isfinite(v) for v in seq.init_box.as_tuple()), name
        height, width = read_frame(seq.frames[0]).shape[:2]
        assert (width, height) == (int(row["width"]), int(row["height"])), name
    assert sum(box is None for box in seqs["uav123_group3_2"].gt) == 35
    assert sum(box is None for box in seqs["yamaha"].gt) == 192
    assert seqs["uav123_group3_2"].gt[89] is not None and seqs["uav123_group3_2"].gt[90] is None
