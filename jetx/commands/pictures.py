"""`jetx tree` and `jetx report`: draw a reward tree, write a run's HTML report, say what was written."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import typer

from jetx.viz.report import build_report
from jetx.viz.trees import render_tree


def tree_command(source: Path, out: Path | None = None, update: int | None = None,
                 features: str | None = None) -> None:
    """Draw the tree to `out` (by extension), or print its dot source without `out`."""
    result = render_tree(source, out, update=update, features=features)
    typer.echo(result if out is None else f"wrote {result}")


def report_command(runs: Sequence[Path], out: Path, traj: Sequence[int] = (), features: str | None = None,
                   series: str | None = None, update: int | None = None, window: int = 1) -> None:
    """Write the HTML report of `runs` to `out` and say so."""
    path = build_report(list(runs), out, traj=list(traj), features=features, series=series, update=update,
                        window=window)
    typer.echo(f"wrote {path}")
