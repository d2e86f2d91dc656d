"""`jetx experts`: compare a run's experts (`jetx.explain.experts`), print the comparison, save their trees."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import typer

from jetx.errors import JetxError
from jetx.escape import terminal
from jetx.explain.experts import compare_experts, format_report
from jetx.fs import inside, safe_filename, write_text_atomic
from jetx.jsonable import to_jsonable


def expert_tree_paths(names: Sequence[str], folder: str | Path) -> dict[str, Path]:
    """Where each expert's tree goes: FOLDER/NAME.json, the name made a file name by `jetx.fs.safe_filename`
    (annotator names come from the store: `../x` or `/etc/x` must not choose the path) and checked to lie
    inside `folder`."""
    paths = {}
    for name in names:
        paths[name] = inside(folder, Path(folder) / safe_filename(name, ".json"))
    return paths


def save_expert_trees(trees: dict[str, Any], folder: str | Path) -> list[Path]:
    """Write each expert's tree to `expert_tree_paths(...)`, atomically; creates `folder` if needed.

    Every path is checked before the first write; JetxError if the folder cannot be made or written."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise JetxError(f"--save-trees {os.fsdecode(folder)!r}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise JetxError(f"--save-trees {os.fsdecode(folder)!r}: cannot make the folder ({exc.strerror})") from None
    paths = expert_tree_paths(list(trees), folder)
    for name, tree in trees.items():
        write_text_atomic(paths[name], tree.to_json(indent=1))
    return list(paths.values())


def experts_command(run: str | Path, experts: Sequence[str] | None = None, as_json: bool = False,
                    save_trees: str | Path | None = None) -> None:
    """Print the comparison (text, or one JSON object with non-finite numbers as null); with `save_trees`,
    write each expert's tree to FOLDER/EXPERT.json (the name sanitised, see `expert_tree_paths`)."""
    if save_trees is not None and Path(save_trees).exists() and not Path(save_trees).is_dir():
        raise JetxError(f"--save-trees {os.fsdecode(save_trees)!r}: exists and is not a folder")
    rep = compare_experts(run, experts)
    if save_trees is not None:
        save_expert_trees(rep.trees, save_trees)
    typer.echo(json.dumps(to_jsonable(rep.to_dict())) if as_json else terminal(format_report(rep), newlines=True))
