"""The export tests share one small real store, made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.exports.small_store import make_small_store


@pytest.fixture(scope="session")
def small_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The store's folder (read it, never change it: copy it first)."""
    return make_small_store(tmp_path_factory.mktemp("export-store"))
