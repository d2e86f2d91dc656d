"""Fixtures shared by several test modules."""

from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """A private reference-data cache for one test module (built once, by the first run that needs it)."""
    d = tmp_path_factory.mktemp("jetx-cache")
    old = os.environ.get("JETX_CACHE_DIR")
    os.environ["JETX_CACHE_DIR"] = str(d)
    yield d
    if old is None:
        os.environ.pop("JETX_CACHE_DIR", None)
    else:
        os.environ["JETX_CACHE_DIR"] = old
