"""``hclt models list / verify / path`` end to end, on the real manifest and the real
weights in ``HCLT_MODEL_DIR`` (../shared/models), through the console script's own edge
in this process (``hclt_process.hclt_here``), so that exit codes and "one line on stderr,
no traceback" are what is tested; nothing here needs a process of its own."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import hclt_process
import pytest


def hclt(*args: str, model_dir: Path | None, cache_dir: Path) -> subprocess.CompletedProcess[str]:
    env = {"HCLT_CACHE_DIR": str(cache_dir), "COLUMNS": "200"}
    if model_dir is not None:
        env["HCLT_MODEL_DIR"] = str(model_dir)
    return hclt_process.hclt_here("models", *args, env=env, clean=True)


def assert_one_line_error(result: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert result.returncode == 2, result
    assert result.stderr.startswith("hclt: error: ") and result.stderr.count("\n") == 1, (
        result.stderr
    )
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in result.stderr


@pytest.fixture
def cache(tmp_path: Path) -> Path:
    return tmp_path / "cache"


@pytest.fixture
def copy_of_v1(model_dir: Path, tmp_path: Path) -> Path:
    """A writable model dir holding only nanotrack_v1, copied from the real one."""
    root = tmp_path / "models"
    (root / "nanotrack_v1").mkdir(parents=True)
    for name in ("backbone.onnx", "head.onnx"):
        shutil.copyfile(model_dir / "nanotrack_v1" / name, root / "nanotrack_v1" / name)
    return root


def test_list_shows_every_real_model_verified(model_dir: Path, converted_cache: Path) -> None:
    result = hclt("list", model_dir=model_dir, cache_dir=converted_cache)
    assert result.returncode == 0 and result.stderr == ""
    rows = [line for line in result.stdout.splitlines() if "verified" in line]
    assert len(rows) == 8
    for name in ("nanotrack_v1", "nanotrack_v3", "vittrack_2023", "fear_xs", "lighttrack_m"):
        assert name in result.stdout
    assert "Apache-2.0" in result.stdout and "MIT" in result.stdout
    # which models convert for the RK3588, and for the others why not, in the toolkit's words
    assert result.stdout.count("export-rknn") == 3
    assert "lighttrack_m on the RK3588: rknn-toolkit2 2.5.0 aborts" in result.stdout
    assert "Not Support Dtype: 2" in result.stdout
    assert "lightfc_w8a8 on the RK3588: rknn-toolkit2 2.5.0 refuses its quantised (QDQ) graph" in result.stdout


def test_verify_passes_on_the_real_models(model_dir: Path, converted_cache: Path) -> None:
    result = hclt("verify", model_dir=model_dir, cache_dir=converted_cache)
    assert result.returncode == 0 and result.stderr == ""
    assert result.stdout.count("verified") == 8


def test_path_prints_the_model_folder(model_dir: Path, cache: Path) -> None:
    result = hclt("path", "nanotrack_v2", model_dir=model_dir, cache_dir=cache)
    assert result.returncode == 0
    assert result.stdout.strip() == str(model_dir / "nanotrack_v2")


def test_truncated_file_fails_verify_and_shows_in_list(copy_of_v1: Path, cache: Path) -> None:
    head = copy_of_v1 / "nanotrack_v1" / "head.onnx"
    head.write_bytes(head.read_bytes()[:1000])
    result = hclt("verify", "nanotrack_v1", model_dir=copy_of_v1, cache_dir=cache)
    assert_one_line_error(result, str(head), "truncated (size 1000 of 392202 bytes)")
    assert "corrupt" in result.stdout
    listing = hclt("list", model_dir=copy_of_v1, cache_dir=cache)
    assert listing.returncode == 0 and "corrupt: head.onnx truncated" in listing.stdout


def test_verify_all_fails_on_a_corrupt_model_but_not_on_absent_ones(
    copy_of_v1: Path, cache: Path
) -> None:
    good = hclt("verify", model_dir=copy_of_v1, cache_dir=cache)
    assert good.returncode == 0, good.stderr
    assert "missing" in good.stdout and "not downloadable" in good.stdout
    backbone = copy_of_v1 / "nanotrack_v1" / "backbone.onnx"
    data = bytearray(backbone.read_bytes())
    data[100] ^= 0xFF
    backbone.write_bytes(bytes(data))
    bad = hclt("verify", model_dir=copy_of_v1, cache_dir=cache)
    assert_one_line_error(bad, "nanotrack_v1", "sha256 mismatch")


def test_missing_model_names_the_pull_command(tmp_path: Path, cache: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    result = hclt("verify", "nanotrack_v2", model_dir=empty, cache_dir=cache)
    assert_one_line_error(result, "`hclt models pull nanotrack_v2`")
    result = hclt("verify", "fear_xs", model_dir=empty, cache_dir=cache)
    assert_one_line_error(result, "cannot be downloaded", "--model-dir")
    result = hclt("path", "vittrack_2023", model_dir=None, cache_dir=cache)
    assert_one_line_error(result, "`hclt models pull vittrack_2023`")
    (empty / "nanotrack_v2").mkdir()
    (empty / "nanotrack_v2" / "backbone_v2.onnx").write_bytes(b"another conversion")
    result = hclt("verify", "nanotrack_v2", model_dir=empty, cache_dir=cache)
    assert_one_line_error(result, f"{empty / 'nanotrack_v2'} holds other files, not nanotrack_v2's (",
                          "`hclt models pull nanotrack_v2`")


def test_several_failures_make_one_summary_line(tmp_path: Path, cache: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    result = hclt("verify", "nanotrack_v1", "fear_xs", model_dir=empty, cache_dir=cache)
    assert_one_line_error(result, "2 of 2 models failed verification")


def test_bad_model_dir_and_unknown_name_are_one_line(tmp_path: Path, cache: Path) -> None:
    result = hclt("list", model_dir=tmp_path / "absent", cache_dir=cache)
    assert_one_line_error(result, "does not exist", "HCLT_MODEL_DIR")
    result = hclt(
        "verify", "--model-dir", str(tmp_path / "absent"), model_dir=None, cache_dir=cache
    )
    assert_one_line_error(result, "does not exist")
    result = hclt("verify", "nanotrack_v9", model_dir=None, cache_dir=cache)
    assert_one_line_error(result, "unknown model 'nanotrack_v9'", "nanotrack_v2")


@pytest.mark.parametrize(("args", "fragment"), [
    (("--mirror", "not a url"), "mirror 'not a url' is not an http://"),
    (("--mirror", "ftp://127.0.0.1/models"), "mirror 'ftp://127.0.0.1/models' is not an http://"),
    (("--mirror", "http://127.0.0.1:9", "--timeout", "nan"), "--timeout nan is not a number"),
    (("--mirror", "http://127.0.0.1:9", "--timeout", "inf"), "--timeout inf is not a number"),
])
def test_a_mirror_that_is_no_url_and_a_timeout_that_is_no_number_are_one_line(
        args: tuple[str, ...], fragment: str, cache: Path) -> None:
    """Both went to the downloader and came back as tracebacks (urllib's "unknown url
    type", the socket's "Invalid value NaN"); they are refused before any request."""
    result = hclt("pull", "nanotrack_v1", "--retries", "0", *args, model_dir=None, cache_dir=cache)
    assert_one_line_error(result, fragment)
    assert not cache.exists() or not any(cache.rglob("*.onnx"))
