"""Fixtures shared by several test modules."""

from __future__ import annotations

import os
from typing import NamedTuple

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


class CliResult(NamedTuple):
    """What one in-process `jetx` run did: exit code, stdout, stderr."""

    code: int
    out: str
    err: str


class CliRunner:
    """Runs `jetx` in-process (`jetx.cli.main`, so coverage and monkeypatches apply) and returns what it
    did; the output before the run is dropped. ``run_cli(argv)``; ``run_cli.ok(argv)`` asserts exit 0;
    ``run_cli.error(argv)`` asserts exit 2 with one line ``error: ...`` on stderr and returns it."""

    def __init__(self, capsys: pytest.CaptureFixture[str]) -> None:
        self.capsys = capsys

    def __call__(self, argv: list) -> CliResult:
        from jetx.cli import main

        self.capsys.readouterr()
        try:
            main([str(a) for a in argv])
            code = 0
        except SystemExit as exc:
            code = int(exc.code or 0)
        out = self.capsys.readouterr()
        return CliResult(code, out.out, out.err)

    def ok(self, argv: list) -> CliResult:
        result = self(argv)
        assert result.code == 0, result.err[-2000:]
        return result

    def error(self, argv: list) -> str:
        result = self(argv)
        err = result.err.strip()
        assert result.code == 2, (result.code, result.err[-2000:])
        assert err.startswith("error: ") and len(err.splitlines()) == 1, err[-2000:]
        return err


@pytest.fixture
def run_cli(capsys) -> CliRunner:
    """The in-process `jetx` runner (`CliRunner`)."""
    return CliRunner(capsys)
