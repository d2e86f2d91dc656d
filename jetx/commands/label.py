"""`jetx label`: serve the labelling pages of a run until Ctrl-C or SIGTERM."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import typer

from jetx import escape
from jetx.commands.serving import serve_until_stopped
from jetx.label.session import LabelSession


def label_command(run: Path, annotators: Sequence[str], host: str, port: int, mode: str, budget: int | None,
                  require_token: bool | None, query: str) -> None:
    """Start the session, print each annotator's URL, serve until stopped, then say how many answers came.

    Raises:
        JetxError: a run that cannot be labelled, a bad annotator name, queue, budget or query; port in use.
    """
    session = LabelSession(run, annotators, host=host, port=port, mode=mode, budget=budget,
                           require_token=require_token, query=query)
    typer.echo(f"jetx label: {escape.terminal(str(session.run_dir))} ({mode} queue" + ("" if query == "random" else f", pairs by {query}")
               + ("" if budget is None else f", budget {budget} answers each") + ")")
    for name, url in session.urls().items():
        typer.echo(f"  {name}: {url}")
    if session.require_token:
        typer.echo("  each link carries its annotator's token: give it only to that person")
    typer.echo("answers are saved as they are given; press Ctrl-C to stop")
    serve_until_stopped(session.stop)
    n = session.answers_this_session
    typer.echo(f"jetx label: stopped ({n} answer{'s' if n != 1 else ''} saved this session)")
