"""`jetx tree` and `jetx report`: draw a reward tree, write a run's HTML report, say what was written.

The library renders (`jetx.viz.trees.tree_bytes`, `jetx.viz.report.report_html`); these commands check the
output path first and write the result atomically (`jetx.fs`), so a failed write keeps the previous file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import typer

from jetx.escape import terminal
from jetx.fs import check_output_path, write_bytes_atomic, write_text_atomic
from jetx.viz.report import check_report_output, report_html
from jetx.viz.trees import diagram, output_format, tree_bytes


def tree_command(source: Path, out: Path | None = None, update: int | None = None,
                 features: str | None = None) -> None:
    """Draw the tree to `out` (by extension), or print its dot source without `out`."""
    if out is None:
        typer.echo(diagram(source, update=update, features=features).source)
        return
    fmt = output_format(out)
    check_output_path(out)
    write_bytes_atomic(out, tree_bytes(source, fmt, update=update, features=features))
    typer.echo(terminal(f"wrote {os.fsdecode(out)}"))


def report_command(runs: Sequence[Path], out: Path, traj: Sequence[int] = (), features: str | None = None,
                   series: str | None = None, update: int | None = None, window: int = 1) -> None:
    """Write the HTML report of `runs` to `out` and say so."""
    check_report_output(out)
    page = report_html(list(runs), traj=list(traj), features=features, series=series, update=update, window=window)
    write_text_atomic(out, page)
    typer.echo(terminal(f"wrote {os.fsdecode(out)}"))
