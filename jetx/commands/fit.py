"""`jetx fit` and `jetx score`: fit a reward tree to files and print it; score trajectories with a tree.

The library side is `jetx.trainer.reward.tabular` (files in, data out) and the recipe registry
`jetx.trainer.reward.recipes` (options in, one validated recipe out).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from jetx.fs import check_output_path, write_text_atomic
from jetx.trainer.reward import tabular
from jetx.trainer.reward.recipes import recipe_for


def fit_command(
    trajectories: str | Path,
    preferences: str | Path,
    out: str | Path,
    recipe: str = "jetx",
    split: str | None = None,
    alpha: float | None = None,
    folds: int | None = None,
    max_leaves: int | None = None,
    features: str | None = None,
    seed: int = 0,
    return_sign: str = "auto",
    annotator: str | None = None,
) -> None:
    """`jetx fit`: fit the named recipe with the given options, save the tree JSON, print the summary
    (warnings to stderr). Options the recipe does not have (`--split`/`--alpha` for jetx's, `--folds` for
    the paper's) are errors."""
    t0 = time.perf_counter()
    check_output_path(out)  # before the fit: a bad --out fails at once
    settings = recipe_for(recipe, split=split, alpha=alpha, folds=folds, max_leaves=max_leaves,
                          return_sign=return_sign)
    result = tabular.fit_files(trajectories, preferences, settings, features, seed, annotator)
    write_text_atomic(out, result.tree.to_json(indent=1))
    empty = result.trajectories.empty_note()
    if empty:
        print(f"note: {empty}", file=sys.stderr)
    for note in result.notes:
        print(f"warning: {note}", file=sys.stderr)
    print(fit_summary(result.tree))
    print(f"\nwrote {out} ({time.perf_counter() - t0:.2f} s including file reading)")


def fit_summary(tree: Any) -> str:
    """The summary `jetx fit` prints: sizes, losses, time, then the tree as indented rules."""
    from jetx.trainer.reward.export import export_text

    fi = tree.fit_info
    unused = fi.get("unused_traj", [])
    tm = fi["timings"]
    if fi.get("recipe") == "jetx":
        cv = fi["cv"]
        order = str(cv.get("order", "greedy")).replace("_", "-")
        size = (f"{cv['moves']} moves, {order} growth, chosen by {cv['folds']}-fold cross-validation"
                if "fallback" not in cv else f"{cv['moves']} moves of {order} growth kept by the BIC test (too "
                "few preferences to cross-validate)")
        lines = [
            f"reward tree (jetx recipe): {_count(tree.n_leaves, 'leaf', 'leaves')}, {fi['n_linear']} of them "
            f"linear, {_count(tree.n_terms, 'term', 'terms')} ({size})",
            f"0-1 loss {fi['loss_01']:.4f} on {fi['n_strict']} strict preferences ({fi['n_ties']} ties)"
            + (f"; held-out 0-1 loss {cv['heldout_loss_01']:.4f}" if "heldout_loss_01" in cv else ""),
            f"return sign: learnt by the leaf fit (the rewards' level is fitted to the preferences); g for "
            f"provenance normalised {fi['return_estimation']['sign']}",
        ]
        timing = f"cross-validation {tm['cv_s']:.3f}, growth {tm['growth_s']:.3f}, tree {tm['build_s']:.3f}"
    else:
        lines = [
            f"reward tree ({fi['split']} split, paper recipe): {_count(tree.n_leaves, 'leaf', 'leaves')} "
            f"(grown to {fi['n_leaves_grown']}, pruned on {fi['prune']} loss with alpha {fi['alpha']:g})",
            f"0-1 loss {fi['loss_01']:.4f} on {fi['n_strict']} strict preferences "
            f"({fi['n_ties']} ties used for return estimation only); grown tree {fi['loss_01_grown']:.4f}",
            fi["sign_choice"]["message"] if "sign_choice" in fi else
            f"return sign: {fi['return_estimation']['sign']} (as given)",
        ]
        timing = f"returns {tm['return_s']:.3f}, growth {tm['growth_s']:.3f}, pruning {tm['pruning_s']:.3f}"
    lines += [
        f"trajectories: {fi['n_used']} used"
        + (f", {len(unused)} in no preference left out ({_id_list(unused)})" if unused else ""),
        f"time {tm['total_s']:.3f} s ({timing})"
        + ("; the first fit of a process includes numba's start-up (~0.7 s)" if tm.get("first_in_process") else ""),
    ]
    ignored = fi.get("inputs", {}).get("ignored_columns") or []
    if ignored:
        lines.append(f"ignored non-numeric columns: {', '.join(ignored)}")
    lines.append("")
    lines.append(export_text(tree))
    return "\n".join(lines)


def _id_list(ids: list[int], limit: int = 10) -> str:
    shown = ", ".join(str(i) for i in ids[:limit])
    return shown + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")


def score_command(tree_path: str | Path, trajectories: str | Path, out: str | Path | None = None,
                  per_step: bool = False) -> None:
    """`jetx score`: the tree's predicted returns (or per-step rewards) of a trajectories file, as CSV on
    stdout or to `out`."""
    from jetx.trainer.reward.tree import RewardTree

    if out is not None:
        tabular.check_table_output(out)
    tree = RewardTree.load(str(tree_path))
    rows = tabular.score_file(tree, str(tree_path), trajectories, per_step)
    if out is None:
        sys.stdout.write(tabular.rows_csv(rows))
    else:
        tabular.write_rows(rows, out)


def _count(n: int, one: str, many: str) -> str:
    """'1 leaf', '3 leaves'."""
    return f"{n} {one if n == 1 else many}"
