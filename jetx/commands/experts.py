"""`jetx experts`: compare a run's experts (`jetx.explain.experts`), print the comparison, save their trees."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import typer

from jetx.errors import JetxError
from jetx.explain.experts import compare_experts, format_report
from jetx.jsonable import to_jsonable


def experts_command(run: str | Path, experts: Sequence[str] | None = None, as_json: bool = False,
                    save_trees: str | Path | None = None) -> None:
    """Print the comparison (text, or one JSON object with non-finite numbers as null); with `save_trees`,
    write each expert's tree to FOLDER/EXPERT.json."""
    if save_trees is not None and Path(save_trees).exists() and not Path(save_trees).is_dir():
        raise JetxError(f"--save-trees {save_trees}: exists and is not a folder")
    rep = compare_experts(run, experts)
    if save_trees is not None:
        folder = Path(save_trees)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            for name, tree in rep.trees.items():
                tree.save(str(folder / f"{name}.json"))
        except OSError as exc:
            raise JetxError(f"--save-trees {folder}: cannot write ({exc.strerror})") from None
    typer.echo(json.dumps(to_jsonable(rep.to_dict())) if as_json else format_report(rep))
