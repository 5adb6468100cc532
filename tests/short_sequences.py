"""Real sequences cut short, for tests whose point is not the sequence's length (a run
stopped part-way, two runs compared file by file, a cluster that loses a node): the
first frames of a shared sequence as links, in the sequence's own layout (OTB's
``img/``, VOT's flat frames or ``color/`` with its ``sequence`` file and tags), with
every per-frame text file cut to the same frames."""

from __future__ import annotations

from pathlib import Path

FRAME_SUFFIXES = (".jpg", ".jpeg", ".png")


def cut_sequence(source: Path, dest: Path, frames: int) -> Path:
    """``source``'s first ``frames`` frames in ``dest`` (links to the frames); returns ``dest``."""
    dest.mkdir(parents=True)
    for entry in sorted(source.iterdir()):
        target = dest / entry.name
        if entry.is_dir():
            target.mkdir()
            for frame in sorted(p for p in entry.iterdir() if p.suffix.lower() in FRAME_SUFFIXES)[:frames]:
                (target / frame.name).symlink_to(frame.resolve())
        elif entry.suffix.lower() in FRAME_SUFFIXES:
            continue
        else:
            lines = entry.read_text().splitlines()
            # per-frame files (ground truth, tags, values) have a line per frame; others (VOT's
            # ``sequence``) are copied
            per_frame = entry.name != "sequence" and len(lines) >= frames
            target.write_text("\n".join(lines[:frames] if per_frame else lines) + "\n")
    flat = sorted(p for p in source.iterdir() if p.suffix.lower() in FRAME_SUFFIXES)[:frames]
    for frame in flat:
        (dest / frame.name).symlink_to(frame.resolve())
    return dest


def cut_root(data_root: Path, names: list[str], dest: Path, frames: int) -> Path:
    """A dataset root below ``dest`` holding the shared sequences ``names`` (found under
    ``data_root``'s ``otb/`` or ``vot/``), each cut to ``frames`` frames, in folders of the
    same names below ``otb/`` and ``vot/``; returns ``dest``."""
    for name in names:
        (source,) = [data_root / kind / name for kind in ("otb", "vot") if (data_root / kind / name).is_dir()]
        cut_sequence(source, dest / source.parent.name / name, frames)
    return dest
