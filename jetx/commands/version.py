"""The `jetx version` command: the versions of jetx and of the libraries its results depend on."""

from __future__ import annotations

import typer

from jetx.versions import versions


def version_command() -> None:
    """`jetx version`: one line ``NAME VERSION`` per entry of `jetx.versions.versions`."""
    for name, ver in versions().items():
        typer.echo(f"{name} {ver}")
