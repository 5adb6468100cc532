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
def converted_cache(model_dir: Path, _converted_models_in_the_default_cache: Path | None) -> Path:
    """A model cache holding the models hclt converts itself (LightFC fp32), made once
    per session by ``hclt models pull``'s code from the sources in ``HCLT_MODEL_DIR``,
    as a user's first pull makes them: the session's default cache, which no test writes to."""
    assert _converted_models_in_the_default_cache is not None
    return _converted_models_in_the_default_cache


@pytest.fixture(scope="session", autouse=True)
def _converted_models_in_the_default_cache(tmp_path_factory: pytest.TempPathFactory) -> Path | None:
    """Point ``HCLT_CACHE_DIR`` at a session cache holding the converted models, so that
    every command a test runs (in process or as a subprocess) finds them as a user who
    ran ``hclt models pull`` does. Without ``HCLT_MODEL_DIR`` there is nothing to convert
    from; the tests that need models then fail through :func:`model_dir`."""
    value = os.environ.get("HCLT_MODEL_DIR")
    if not value or not Path(value).is_dir():
        return None
    from hclt_cli.modelstore import ModelStore
    from hclt_cli.modelstore.pull import pull_model

    cache = tmp_path_factory.mktemp("default-cache")
    store = ModelStore(model_dir=Path(value), cache_dir=cache)
    for name, entry in store.manifest.models.items():
        if entry.convert is not None:
            pull_model(store, name)
    os.environ["HCLT_CACHE_DIR"] = str(cache)
    return cache


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    """The project's own synthetic clip (samples/), available without ../shared."""
    return REPO / "samples"
