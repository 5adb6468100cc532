"""The manifest and the store: lookup order, verification, and the one-line errors.

Most tests use a small fabricated manifest (the store takes ``manifest=``); the real
manifest is checked byte for byte against ``HCLT_MODEL_DIR`` (../shared/models).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from hclt_cli.errors import ModelCorruptError, ModelError, ModelMissingError
from hclt_cli.modelstore import verify
from hclt_cli.modelstore.manifest import find_manifest, load_manifest
from hclt_cli.modelstore.store import ModelStore, NotDownloadableError, default_cache_dir

REPO = Path(__file__).resolve().parents[1]
DEMO = {"backbone.onnx": b"b" * 100, "head.onnx": b"h" * 50}


def write_manifest(path: Path, models: dict[str, dict[str, bytes]], *, urls: bool = True) -> Path:
    """A manifest for fabricated files; ``urls=False`` makes the models not downloadable."""
    lines = ["schema = 1"]
    for name, files in models.items():
        lines += [
            f"[models.{name}]",
            f'tracker = "Demo {name}"',
            'licence = "MIT"',
            'licence_url = "https://example.invalid/LICENSE"',
            'repo = "example/demo"',
            'commit = "0123456789abcdef0123456789abcdef01234567"',
        ]
        for file_name, data in files.items():
            lines += [
                f"[[models.{name}.files]]",
                f'name = "{file_name}"',
                f"size = {len(data)}",
                f'sha256 = "{hashlib.sha256(data).hexdigest()}"',
                'inputs = [{ name = "input", dtype = "float32", shape = [1, 3, 8, 8] }]',
                'outputs = [{ name = "output", dtype = "float32", shape = [1, 4] }]',
            ]
            if urls:
                lines.append(f'url = "https://example.invalid/{name}/{file_name}"')
    path.write_text("\n".join(lines) + "\n")
    return path


def place(root: Path, name: str, files: dict[str, bytes]) -> Path:
    folder = root / name
    folder.mkdir(parents=True, exist_ok=True)
    for file_name, data in files.items():
        (folder / file_name).write_bytes(data)
    return folder


@pytest.fixture
def demo_manifest(tmp_path: Path):
    return load_manifest(write_manifest(tmp_path / "manifest.toml", {"demo": DEMO}))


@pytest.fixture
def dirs(tmp_path: Path) -> tuple[Path, Path]:
    model_dir, cache_dir = tmp_path / "models", tmp_path / "cache"
    model_dir.mkdir()
    return model_dir, cache_dir


# --- the real manifest ---------------------------------------------------------------------


def test_real_manifest_matches_every_shared_model(model_dir: Path, converted_cache: Path) -> None:
    """Every size and sha256 in models/manifest.toml is the one of the file on disk: in the
    model directory, or, for the model hclt converts itself, as its converter made it
    from the sources there."""
    store = ModelStore(model_dir=model_dir, cache_dir=converted_cache)
    expected = {
        "nanotrack_v1": {"backbone", "head"},
        "nanotrack_v2": {"backbone", "head"},
        "nanotrack_v3": {"backbone", "head"},
        "vittrack_2023": {"vitTracker"},
        "fear_xs": {"init", "track"},
        "lighttrack_m": {"z_feature", "x_feature", "head"},
        "lightfc_w8a8": {"backbone", "tracking"},
        "lightfc_fp32": {"lightfc_search", "lightfc_fusion", "lightfc_score", "lightfc_size", "lightfc_offset"},
    }
    assert store.names == list(expected)
    for name, stems in expected.items():
        files = store.files(name)
        assert set(files) == stems
        home = converted_cache if store.manifest.get(name).convert else model_dir
        assert all(path.parent == home / name for path in files.values())


def test_real_manifest_pins_upstream_and_marks_hand_converted_models() -> None:
    manifest = load_manifest()
    for entry in manifest.models.values():
        assert all(f.name != "backbone_dyn.onnx" for f in entry.files), "backbone_dyn is derived"
        assert len(entry.commit) == 40 and entry.licence and entry.licence_url
        for spec in entry.files:
            assert spec.inputs and spec.outputs
            if spec.url:
                assert spec.url.startswith(f"https://github.com/{entry.repo}/raw/{entry.commit}/")
    for name in ("fear_xs", "lighttrack_m"):
        entry = manifest.get(name)
        assert not entry.downloadable and entry.source_note
    lightfc = manifest.get("lightfc_fp32")  # made by hclt from pinned upstream sources
    assert lightfc.downloadable and lightfc.convert == "ncnn" and lightfc.source_note
    assert all(s.url and s.url.startswith(f"https://github.com/{lightfc.repo}/raw/{lightfc.commit}/")
               for s in lightfc.sources)
    v3_head = next(f for f in manifest.get("nanotrack_v3").files if f.stem == "head")
    assert v3_head.url and v3_head.url.endswith("nanotrackv3/nanotrack_head.onnx")
    assert v3_head.outputs[0].shape == (1, 2, 15, 15)


def test_manifest_lookup_prefers_the_packaged_copy(tmp_path: Path) -> None:
    package = tmp_path / "hclt_cli"
    package.mkdir()
    (tmp_path / "models").mkdir()
    repo_copy = tmp_path / "models" / "manifest.toml"
    repo_copy.write_text("schema = 1\n")
    assert find_manifest(package) == repo_copy
    packaged = package / "models_manifest.toml"
    packaged.write_text("schema = 1\n")
    assert find_manifest(package) == packaged
    packaged.unlink()
    repo_copy.unlink()
    with pytest.raises(ModelError, match="no model manifest found"):
        find_manifest(package)


def test_editable_install_reads_the_repository_manifest() -> None:
    assert find_manifest() == REPO / "models" / "manifest.toml"


def test_malformed_manifest_names_the_model_and_key(tmp_path: Path) -> None:
    path = write_manifest(tmp_path / "m.toml", {"demo": DEMO})
    path.write_text(path.read_text().replace("sha256 =", "sha = ", 1))
    with pytest.raises(ModelError, match=r"models\.demo: missing key 'sha256'"):
        load_manifest(path)


def test_a_manifest_that_is_not_text_is_a_model_error(tmp_path: Path) -> None:
    """A binary file given as ``HCLT_MANIFEST`` (a video, by mistake) was a traceback."""
    path = tmp_path / "clip.mp4"
    path.write_bytes(b"\x00\x00\x00\x18ftypmp42\xff\xfe\x80")
    with pytest.raises(ModelError, match=r"cannot read model manifest .*clip\.mp4: not UTF-8 text"):
        load_manifest(path)


def test_manifest_rejects_file_names_that_escape_the_model_folder(tmp_path: Path) -> None:
    path = write_manifest(tmp_path / "m.toml", {"demo": {"../evil.onnx": b"x"}})
    with pytest.raises(ModelError, match=r"files\[0\]\.name must be a plain file name"):
        load_manifest(path)


# --- lookup and verification ---------------------------------------------------------------


def test_files_returns_verified_paths_by_stem(demo_manifest, dirs) -> None:
    model_dir, cache_dir = dirs
    folder = place(model_dir, "demo", DEMO)
    store = ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest)
    assert store.files("demo") == {
        "backbone": folder / "backbone.onnx",
        "head": folder / "head.onnx",
    }
    assert store.folder("demo") == folder


def test_model_dir_wins_and_cache_is_the_fallback(demo_manifest, dirs) -> None:
    model_dir, cache_dir = dirs
    place(cache_dir, "demo", DEMO)
    store = ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest)
    assert store.folder("demo") == cache_dir / "demo"
    place(model_dir, "demo", DEMO)
    assert store.folder("demo") == model_dir / "demo"


def test_truncated_file_is_corrupt_with_sizes(demo_manifest, dirs) -> None:
    model_dir, cache_dir = dirs
    place(model_dir, "demo", {**DEMO, "head.onnx": b"h" * 10})
    store = ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest)
    with pytest.raises(ModelCorruptError) as info:
        store.files("demo")
    message = str(info.value)
    assert str(model_dir / "demo" / "head.onnx") in message
    assert "truncated (size 10 of 50 bytes)" in message
    assert "\n" not in message
    assert store.status("demo").state == "corrupt"


def test_a_folder_in_place_of_a_model_file_is_said_as_such(demo_manifest, dirs) -> None:
    """It read as a file "truncated (size 4096 of ... bytes)", the folder's own size."""
    model_dir, cache_dir = dirs
    place(model_dir, "demo", DEMO)
    (model_dir / "demo" / "head.onnx").unlink()
    (model_dir / "demo" / "head.onnx").mkdir()
    store = ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest)
    with pytest.raises(ModelCorruptError, match=r"head\.onnx is a folder, not the model file"):
        store.files("demo")


def test_wrong_bytes_in_cache_say_pull_force(demo_manifest, dirs) -> None:
    _, cache_dir = dirs
    place(cache_dir, "demo", {**DEMO, "backbone.onnx": b"x" * 100})
    store = ModelStore(cache_dir=cache_dir, manifest=demo_manifest)
    with pytest.raises(ModelCorruptError, match="sha256 mismatch") as info:
        store.files("demo")
    assert "`hclt models pull demo --force`" in str(info.value)


def test_partial_model_is_corrupt_not_missing(demo_manifest, dirs) -> None:
    model_dir, cache_dir = dirs
    place(model_dir, "demo", {"backbone.onnx": DEMO["backbone.onnx"]})
    store = ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest)
    with pytest.raises(ModelCorruptError, match=r"head\.onnx missing"):
        store.files("demo")


def test_missing_model_names_the_pull_command(demo_manifest, dirs) -> None:
    model_dir, cache_dir = dirs
    store = ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest)
    with pytest.raises(ModelMissingError, match="`hclt models pull demo`") as info:
        store.files("demo")
    assert str(model_dir / "demo") in str(info.value) and str(cache_dir / "demo") in str(info.value)
    with pytest.raises(ModelMissingError):
        store.folder("demo")


def test_missing_hand_converted_model_says_where_to_put_it(tmp_path: Path, dirs) -> None:
    manifest = load_manifest(write_manifest(tmp_path / "m.toml", {"conv": DEMO}, urls=False))
    store = ModelStore(cache_dir=dirs[1], manifest=manifest)
    with pytest.raises(NotDownloadableError) as info:
        store.files("conv")
    message = str(info.value)
    assert "cannot be downloaded" in message and "--model-dir" in message
    assert "backbone.onnx and head.onnx" in message
    assert store.status("conv").state == "not downloadable"


def test_unknown_model_lists_the_known_ones(demo_manifest, dirs) -> None:
    store = ModelStore(cache_dir=dirs[1], manifest=demo_manifest)
    with pytest.raises(ModelError, match="unknown model 'nope'; known: demo"):
        store.files("nope")


def test_model_dir_that_does_not_exist_is_an_error(demo_manifest, tmp_path, monkeypatch) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        ModelStore(model_dir=tmp_path / "absent", manifest=demo_manifest)
    (tmp_path / "a-file").write_text("")
    with pytest.raises(ModelError, match="is not a directory"):
        ModelStore(model_dir=tmp_path / "a-file", manifest=demo_manifest)
    monkeypatch.setenv("HCLT_MODEL_DIR", str(tmp_path / "absent"))
    with pytest.raises(ModelError, match="HCLT_MODEL_DIR"):
        ModelStore.from_env()


def test_from_env_reads_model_dir_cache_and_manifest(tmp_path, monkeypatch, dirs) -> None:
    model_dir, cache_dir = dirs
    manifest_path = write_manifest(tmp_path / "m.toml", {"demo": DEMO})
    monkeypatch.setenv("HCLT_MODEL_DIR", str(model_dir))
    monkeypatch.setenv("HCLT_CACHE_DIR", str(cache_dir))
    monkeypatch.setenv("HCLT_MANIFEST", str(manifest_path))
    store = ModelStore.from_env()
    assert (store.model_dir, store.cache_dir, store.names) == (model_dir, cache_dir, ["demo"])
    other = tmp_path / "other"
    other.mkdir()
    assert ModelStore.from_env(other).model_dir == other


def test_default_cache_dir_follows_xdg(tmp_path: Path) -> None:
    home = Path.home()
    assert default_cache_dir({}) == home / ".cache" / "hclt" / "models"
    assert default_cache_dir({"XDG_CACHE_HOME": "/x"}) == Path("/x/hclt/models")
    assert default_cache_dir({"XDG_CACHE_HOME": "/x", "HCLT_CACHE_DIR": "/y"}) == Path("/y")


def test_a_file_is_hashed_once_until_it_changes(demo_manifest, dirs, monkeypatch) -> None:
    model_dir, cache_dir = dirs
    folder = place(model_dir, "demo", DEMO)
    calls: list[int] = []
    real_sha256 = hashlib.sha256

    def counting_sha256(*args):
        calls.append(1)
        return real_sha256(*args)

    monkeypatch.setattr(verify.hashlib, "sha256", counting_sha256)
    store = ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest)
    store.files("demo")
    ModelStore(model_dir=model_dir, cache_dir=cache_dir, manifest=demo_manifest).files("demo")
    assert len(calls) == 2  # two files, each hashed once across both stores
    st = (folder / "head.onnx").stat()
    os.utime(folder / "head.onnx", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    store.files("demo")
    assert len(calls) == 3


@pytest.mark.parametrize("name", ['".."', '"."', '".hidden"'])
def test_manifest_rejects_model_names_that_are_not_plain_folder_names(tmp_path: Path, name: str) -> None:
    # `hclt models pull ..` with a user's manifest would otherwise write beside the cache
    path = write_manifest(tmp_path / "m.toml", {"demo": DEMO})
    path.write_text(path.read_text().replace("models.demo", f"models.{name}"))
    with pytest.raises(ModelError, match="a model name is a folder name"):
        load_manifest(path)
