"""`jetx view` (the 3D web viewer) and `jetx replay` (Rerun and Tacview files)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import typer

from jetx import escape
from jetx.commands.serving import serve_until_stopped
from jetx.viz.scene.acmi import Reference
from jetx.viz.scene.replay import replay
from jetx.viz.scene.run_view import load_run_view
from jetx.viz.scene.viewer import Viewer
from jetx.web.net import is_loopback


def view_command(run: Path, update: int | None, host: str, port: int, traj: int | None, leaf: int | None) -> None:
    """`jetx view`: load the run read-only, print the URL, serve until Ctrl-C (or SIGTERM), then stop cleanly.

    Raises:
        JetxError: missing run, update, trajectory or leaf; port in use.
    """
    view = load_run_view(run, update=update)
    viewer = Viewer(view, host=host, port=port, traj=traj, leaf=leaf)
    if not is_loopback(host):
        typer.echo(f"warning: the viewer listens on {escape.terminal(host)}:{viewer.port}; anyone who can reach this port can see "
                   "the run (there is no authentication)", err=True)
    typer.echo(f"jetx view: {escape.terminal(str(view.run_dir))} ({len(view.trajectories)} trajectories, {view.leaf_source}) at {viewer.url}")
    typer.echo(f"(a browser without a GPU renders faster at half resolution: {viewer.url}/?fixedDpr=0.5)")
    typer.echo("press Ctrl-C to stop")
    serve_until_stopped(viewer.stop)
    typer.echo("jetx view: stopped")


def replay_command(run: Path, traj: Sequence[int], out: Path | None, spawn: bool, update: int | None,
                   rate: float | None, ref_lat: float | None, ref_lon: float | None, ref_alt: float | None) -> None:
    """`jetx replay`: write the trajectories to `out` (.rrd or .acmi) and/or spawn Rerun; say where they went.

    A Tacview reference point is made only when one of its coordinates is given (the rest from `Reference`).
    """
    ref = None
    if ref_lat is not None or ref_lon is not None or ref_alt is not None:
        d = Reference()
        ref = Reference(d.lat if ref_lat is None else ref_lat, d.lon if ref_lon is None else ref_lon,
                        d.alt if ref_alt is None else ref_alt)
    path = replay(run, traj, out=out, spawn=spawn, update=update, ref=ref, rate_hz=rate)
    typer.echo(f"wrote {escape.terminal(str(path))}" if path is not None else "sent to the Rerun viewer")
