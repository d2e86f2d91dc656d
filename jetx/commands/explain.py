"""`jetx explain` and `jetx verify`: load a tree with its data, build the report, print it."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import typer

from jetx.errors import JetxError
from jetx.escape import terminal
from jetx.explain.command import FORMATS, explanation, render
from jetx.explain.counterfactual import MAX_CHANGES, MAX_OPTIONS
from jetx.explain.source import load_source
from jetx.explain.verify import verify


def explain_command(
    target: str | Path,
    update: int | None = None,
    leaf: int | None = None,
    compare: tuple[int, int] | None = None,
    traj: int | None = None,
    t: int | None = None,
    counterfactual: bool = False,
    trajectories: str | Path | None = None,
    preferences: str | Path | None = None,
    task: str | None = None,
    fmt: str = "text",
    max_changes: int = MAX_CHANGES,
    max_options: int = MAX_OPTIONS,
) -> None:
    """Everything `jetx explain` does: load the source, build the report, print it as `fmt`."""
    if fmt not in FORMATS:
        raise JetxError(f"unknown format {fmt!r}; formats are: {', '.join(FORMATS)}")
    source = load_source(target, update=update, trajectories=trajectories, preferences=preferences, task=task)
    report = explanation(source, leaf=leaf, compare=compare, traj=traj, t=t, counterfactual=counterfactual,
                         max_changes=max_changes, max_options=max_options)
    typer.echo(terminal(render(report, fmt), newlines=True))  # names from the store: any bytes, escapes


def verify_command(target: str | Path, conditions: Sequence[str], update: int | None = None,
                   trajectories: str | Path | None = None, preferences: str | Path | None = None,
                   fmt: str = "text") -> None:
    """`jetx verify TARGET CONDITION...`: print the exact region check as text, JSON or Markdown."""
    source = load_source(target, update=update, trajectories=trajectories, preferences=preferences)
    typer.echo(terminal(render(verify(source, conditions), fmt), newlines=True))
