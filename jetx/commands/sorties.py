"""`jetx import` and `jetx grade`: recorded sorties in, graded; all printing and file writing is here."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional, Sequence

import typer

from jetx.errors import JetxError
from jetx.sorties.grading import Grade, grade
from jetx.sorties.tables import import_sorties, states_path


def _check_out(out: Path) -> None:
    if out.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise JetxError(f"{out}: unknown output format {out.suffix or '(no suffix)'!r}; write .csv or .parquet")
    if not out.parent.is_dir():
        raise JetxError(f"{out.parent}: no such folder")


def import_command(sources: Sequence[Path], task: str, ego: str, reference: str, out: Path, window_s: float,
                   max_steps: Optional[int], run: Optional[Path] = None, tree_path: Optional[Path] = None) -> None:
    """Import recordings into a features table, its states sidecar and optionally a run folder (nothing
    written on bad input)."""
    from jetx.sorties.episodes import parse_reference
    from jetx.sorties.runs import write_sortie_run
    from jetx.trainer.loop.store import store_path
    from jetx.trainer.reward.tabular import write_rows
    from jetx.trainer.reward.tree import RewardTree

    _check_out(out)
    if tree_path is not None and run is None:
        raise JetxError("--tree colours the run folder's views: give --run too")
    if run is not None and store_path(run).exists():
        raise JetxError(f"{run}: a run already exists there; choose another --run")
    tree = None
    if tree_path is not None:
        if not Path(tree_path).is_file():
            raise JetxError(f"{tree_path}: no such file")
        tree = RewardTree.load(str(tree_path))
    result = import_sorties(list(sources), task, ego, parse_reference(reference, task), window_s, max_steps)
    if tree is not None:
        for k, s in enumerate(result.sorties):
            grade(tree, s, k)  # a tree using a feature the sorties lack is refused before anything is written
    features, states = result.features_table(), result.states_table()
    side = states_path(out)
    write_rows(features, out)
    write_rows(states, side)
    if run is not None:
        write_sortie_run(run, task, result.sorties, tree)
        typer.echo(f"wrote run folder {run} ({len(result.sorties)} trajectories): jetx view / replay / report / "
                   f"label {run}")
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    steps = sum(s.steps for s in result.sorties)
    typer.echo(f"{len(result.sorties)} episodes, {steps} steps from {len(sources)} recording(s)")
    for k, s in enumerate(result.sorties):
        typer.echo(f"  traj {k}: {s.source} t={s.start_s:g} s, {s.steps} steps, {s.ego} vs {s.reference}, "
                   f"{s.end_reason}")
    typer.echo(f"wrote {out} (traj, t and the 30 features) and {side} (states, for replay)")


def _print_grade(g: Grade, as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(g.to_json()))
        return
    typer.echo(f"episode {g.episode}: return {g.ret:.6g} over {g.steps} steps ({g.source}, t={g.start_s:g} s, "
               f"{g.ego} vs {g.reference}, {g.end_reason})")
    for v in g.leaves:
        typer.echo(f"  leaf {v.leaf}: {v.steps} steps, reward {v.reward:.4g}  if {v.rule}")


def grade_command(sources: Sequence[Path], live: Optional[str], tree_path: Path, task: str, ego: str, reference: str,
                  as_json: bool, password: str, window_s: float, max_steps: Optional[int], retries: int,
                  retry_delay_s: float, timeout_s: float) -> None:
    """Grade recordings (SOURCE...) or a live stream (--live HOST:PORT) with a reward tree."""
    from jetx.sorties.episodes import parse_reference
    from jetx.sorties.live import LiveGrader, grade_live
    from jetx.trainer.reward.tree import RewardTree

    if bool(sources) == bool(live):
        raise JetxError("grade needs recordings (SOURCE...) or --live HOST:PORT, not both")
    if not Path(tree_path).is_file():
        raise JetxError(f"{tree_path}: no such file")
    tree = RewardTree.load(str(tree_path))
    ref = parse_reference(reference, task)
    if live:
        grader = LiveGrader(tree, task, ego, ref, source=f"live {live}", window_s=window_s, max_steps=max_steps)
        grades = grade_live(live, grader, password=password, retries=retries, retry_delay_s=retry_delay_s,
                            timeout_s=timeout_s, on_grade=lambda g: _print_grade(g, as_json))
        if not grades and not as_json:
            typer.echo(f"no episode graded: the stream from {live} ended without one", err=True)
        return
    result = import_sorties(list(sources), task, ego, ref, window_s, max_steps)
    for k, s in enumerate(result.sorties):
        _print_grade(grade(tree, s, k), as_json)
