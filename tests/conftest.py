"""Shared fixtures.

Tests that need the real models or sequences reach them through ``HCLT_MODEL_DIR`` and
``HCLT_DATA_ROOT`` (``.ci/run`` points them at ``../shared``). When either is unset or
missing, those tests FAIL with a message saying so: a skipped test would pass CI
without checking anything.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _required_dir(var: str, what: str) -> Path:
    value = os.environ.get(var)
    if not value:
        pytest.fail(f"{var} is not set: point it at {what} (e.g. ../shared/...)", pytrace=False)
    path = Path(value)
    if not path.is_dir():
        pytest.fail(f"{var}={value} is not a directory ({what})", pytrace=False)
    return path


@pytest.fixture(scope="session")
def model_dir() -> Path:
    """A directory laid out like ../shared/models (one folder per model)."""
    return _required_dir("HCLT_MODEL_DIR", "a model directory laid out like ../shared/models")


@pytest.fixture(scope="session")
def data_root() -> Path:
    """A dataset root holding OTB/VOT sequences, like ../shared/data."""
    return _required_dir("HCLT_DATA_ROOT", "a dataset root like ../shared/data")


@pytest.fixture(scope="session")
def converted_cache(model_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A model cache holding the models hclt converts itself (LightFC fp32), made once
    per session by ``hclt models pull``'s code from the sources in ``HCLT_MODEL_DIR``,
    as a user's first pull makes them."""
    from hclt_cli.modelstore import ModelStore
    from hclt_cli.modelstore.pull import pull_model

    cache = tmp_path_factory.mktemp("converted-cache")
    store = ModelStore(model_dir=model_dir, cache_dir=cache)
    for name, entry in store.manifest.models.items():
        if entry.convert is not None:
            pull_model(store, name)
    return cache


@pytest.fixture
def converted_env(converted_cache: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``HCLT_CACHE_DIR`` pointed at :func:`converted_cache`, for commands run in or below
    the test process that need a converted model."""
    monkeypatch.setenv("HCLT_CACHE_DIR", str(converted_cache))
    return converted_cache


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    """The project's own synthetic clip (samples/), available without ../shared."""
    return REPO / "samples"
