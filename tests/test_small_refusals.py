"""Small cases where hclt accepted what it should refuse, or refused it with the wrong
words: names and parameters a plain tracker cannot use, items named twice, profile and
annotation files of the wrong shape, a taken live port, a corrupt local model source,
``--mcap-images 0`` and frames too small to track. Each is one line (an error of the
command or of the library) before anything is written."""

from __future__ import annotations

import contextlib
import io
import socket

import cv2
import numpy as np
import pytest

import hclt_cli
from hclt_cli.cli import main
from hclt_cli.errors import ConfigError, DatasetError, InputError, ModelCorruptError
from hclt_cli.eval.datasets import discover, select_sequences
from hclt_cli.params import load_profile
from hclt_cli.trackers import split_tracker_list


def hclt_here(*args: str) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            main(list(args))
            status = 0
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else 1
    return status, err.getvalue()


@pytest.mark.parametrize("name, params, message", [
    ("kcf", {"nonexistent": 1}, "unknown parameter 'nonexistent'"),
    (None, None, "a tracker name is text"),
    (5, None, "a tracker name is text"),
    ("hclt:", None, "the hybrid needs its RD"),
    ("hclt:[quality.beta=0.7]", None, "the hybrid needs its RD"),
    ("hclt:lightfc[runtime.rd=vittrack]", None, "the RD is the name's"),  # was LightFC, said nothing
    ("hclt:lightfc[rd_budget=0.5,rd_budget=0.6]", None, "rd_budget given twice"),  # the last won
])
def test_a_tracker_name_or_parameter_that_means_nothing_is_a_config_error(name, params, message):
    with pytest.raises(ConfigError, match=message):
        hclt_cli.create_tracker(name, params=params)


def test_hclt_trax_refuses_a_parameter_its_tracker_does_not_have(monkeypatch):
    monkeypatch.setenv("TRAX", "1")  # as the VOT toolkit starts it; refused before the handshake
    status, stderr = hclt_here("trax", "--tracker", "kcf", "--param", "foo=1")
    assert status == 2 and stderr.count("\n") == 1 and "unknown parameter 'foo'" in stderr, stderr


@pytest.mark.parametrize("args, message", [
    (["--ini", "x", "--tracker", "nope"], "unknown tracker 'nope'"),
    (["--ini", "x", "--tracker", "hclt:vittrack", "--param", "nope=1"], "unknown parameter 'nope'"),
    (["--ini", "x", "--tracker", "hclt:vittrack", "--param", "switching.rd_budget=-5"], "out of range"),
    (["--ini", "a]\nprotocol = evil", "--tracker", "kcf"], "a label is letters, digits"),
])
def test_hclt_trax_checks_the_trackers_ini_entry_it_prints(args, message):
    """The entry was printed whatever it held, and failed only inside the toolkit's run;
    a label with a ']' and a newline wrote a section of its own into trackers.ini."""
    status, stderr = hclt_here("trax", *args)
    assert status == 2 and stderr.count("\n") == 1 and message in stderr, stderr


def test_a_tracker_or_sequence_named_twice_counts_once(data_root):
    assert split_tracker_list("kcf,kcf,hclt:vittrack[beta=0.7,tau_low=0.3],kcf") == [
        "kcf", "hclt:vittrack[beta=0.7,tau_low=0.3]"]
    sequences = discover(data_root / "otb")
    assert [s.name for s in select_sequences(sequences, "Crossing,Crossing, Girl,Crossing")] == ["Crossing", "Girl"]


@pytest.mark.parametrize("text, message", [
    ("runtime = 5\n", "runtime must be a table [runtime]"),
    ("[runtime]\nintra_op_threads = true\n", "bad value True for parameter 'intra_op_threads'"),
    ("[quality]\nhist_bins = [8.5, 8, 4]\n", "bad value [8.5, 8, 4]"),
    ("[costs]\nlightfcc = 17.0\n", "[costs] lightfcc: not a detector"),
    ("[costs]\nkcf-narrow = 0.1\n", "[costs] kcf-narrow: not a detector"),  # only an RD narrows
    ("description = 5\n", "description must be text"),
])
def test_a_profile_of_the_wrong_shape_is_one_line_naming_the_key(text, message, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_profile(str(path))


def test_an_nfs_row_that_is_not_numbers_names_its_file_and_line(tmp_path, data_root):
    frames = sorted((data_root / "otb" / "Crossing" / "img").iterdir())[:3]
    folder = tmp_path / "crossing" / "30"
    (folder / "crossing").mkdir(parents=True)
    for index, frame in enumerate(frames, start=1):
        (folder / "crossing" / f"{index:05d}.jpg").symlink_to(frame.resolve())
    (folder / "crossing.txt").write_text('1 10 10 30 30 1 0 0 0 "person"\n\n'
                                         '1 10 ten 30 30 2 0 0 0 "person"\n1 10 10 30 30 3 0 0 0 "person"\n')
    with pytest.raises(DatasetError, match=r"crossing\.txt:3: not a row of numbers"):
        discover(tmp_path, "nfs")


def test_a_taken_live_port_leaves_no_output_folder(tmp_path, sample_dir, model_dir):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        status, stderr = hclt_here("track", str(sample_dir / "synthetic" / "clip.mp4"), "--init", "166,153,44,32",
                                   "--live", f"127.0.0.1:{port}", "--out", str(tmp_path / "run"), "--model-dir",
                                   str(model_dir))
    assert status == 2 and stderr.count("\n") == 1, stderr
    assert not (tmp_path / "run").exists()


def test_a_corrupt_local_model_source_is_blamed_not_the_network(tmp_path, model_dir):
    """A model converted on pull, its sources in ``--model-dir`` with one of them damaged,
    and no network (a mirror nobody serves): the damaged file is what the error names."""
    from hclt_cli.modelstore import ModelStore
    from hclt_cli.modelstore.download import DownloadPolicy
    from hclt_cli.modelstore.pull import pull_model

    local = tmp_path / "models" / "lightfc_fp32" / "ncnn"
    local.mkdir(parents=True)
    for source in (model_dir / "lightfc_fp32" / "ncnn").iterdir():
        (local / source.name).symlink_to(source.resolve())
    damaged = local / "lightfc_search.ncnn.param"
    text = damaged.read_bytes()
    damaged.unlink()
    damaged.write_bytes(text[:-10])
    store = ModelStore(model_dir=tmp_path / "models", cache_dir=tmp_path / "cache")
    with pytest.raises(ModelCorruptError, match=r"lightfc_search\.ncnn\.param fails its check") as err:
        pull_model(store, "lightfc_fp32", mirror="http://127.0.0.1:1",
                   policy=DownloadPolicy(timeout_s=5.0, attempts=1, backoff_s=0.0))
    assert "fetching a good copy failed" in str(err.value) and "\n" not in str(err.value)


def test_mcap_images_0_is_off_as_its_message_says(tmp_path, sample_dir, model_dir):
    clip = str(sample_dir / "synthetic" / "clip.mp4")
    status, stderr = hclt_here("track", clip, "--init", "166,153,44,32", "--mcap-images", "-1", "--out",
                               str(tmp_path / "bad"), "--model-dir", str(model_dir))
    assert status == 2 and "or 0 or 'off' for none" in stderr, stderr
    status, stderr = hclt_here("track", clip, "--init", "166,153,44,32", "--mcap-images", "0", "--max-frames", "3",
                               "--no-video", "--out", str(tmp_path / "run"), "--model-dir", str(model_dir))
    assert status == 0, stderr
    from mcap.reader import make_reader

    from hclt_cli.io.mcap_log import IMAGE_TOPIC, STATE_TOPIC

    with (tmp_path / "run" / "track.mcap").open("rb") as f:
        topics = [channel.topic for _, channel, _ in make_reader(f).iter_messages()]
    assert topics.count(STATE_TOPIC) == 3 and IMAGE_TOPIC not in topics, topics


def test_frames_too_small_to_track_are_refused(tmp_path, model_dir):
    """A 1x1 frame: the RD reported the box (-1, -1, 2, 2), outside it."""
    folder = tmp_path / "dots"
    folder.mkdir()
    for index in range(3):
        cv2.imwrite(str(folder / f"{index}.png"), np.full((1, 1, 3), 50 * index, np.uint8))
    status, stderr = hclt_here("track", str(folder), "--init", "0,0,1,1", "--out", str(tmp_path / "run"),
                               "--model-dir", str(model_dir))
    assert status == 2 and "frames of 1x1 px are too small to track" in stderr, stderr
    assert not (tmp_path / "run").exists()
    with hclt_cli.create_tracker("kcf") as kcf, pytest.raises(InputError, match="too small"):
        kcf.init(np.zeros((1, 5, 3), np.uint8), (0, 0, 1, 1))
