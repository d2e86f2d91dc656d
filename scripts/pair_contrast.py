"""How different in oracle return the pairs a run asked about were: what a pair-selection strategy asks.

Random pairs often set a good flight against a poor one; active strategies ask about flights the tree
scores alike. For each run given this reads its online flights' oracle returns G and its preferences, and
reports the median return gap |G_a - G_b| of the asked pairs in units of the sd of G over the run's
flights, and the share of pairs with at least one of the run's worst flights (bottom quartile of G).
Runs are then pooled per task, strategy (`query`) and budget (`prefs`): the median over runs.

    python scripts/pair_contrast.py ../jetx-study-query-*/runs/sweeps/query/runs/*   # JSON last
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jetx.errors import JetxError  # noqa: E402
from jetx.trainer.loop.store import RunStore  # noqa: E402


def pair_contrast(returns: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(median |G_a - G_b| / sd(G), share of pairs with a flight at or below G's 25th percentile).

    Args:
        returns: [N] oracle return of every flight, indexed by trajectory id.
        a, b: [K] trajectory ids of the asked pairs (K >= 1).
    """
    gap = np.abs(returns[a] - returns[b])
    sd = float(returns.std())
    q25 = np.percentile(returns, 25)
    worst = (returns[a] <= q25) | (returns[b] <= q25)
    return (float(np.median(gap) / sd) if sd > 0 else float("nan")), float(worst.mean())


def run_contrast(run: Path) -> dict | None:
    """One finished run's pair contrast, with the settings that group it; None for unfinished runs."""
    with RunStore.open(run) as store:
        if store.status != "finished":
            return None
        rewards, owner = store.oracle_rewards()
        prefs = store.preferences()
        train = store.config.get("train", {})
    if len(prefs) == 0:
        return None
    returns = np.bincount(owner, weights=rewards)
    gap, worst = pair_contrast(returns, prefs.a, prefs.b)
    return {"run": run.name, "task": train.get("task"), "query": train.get("query", "random"),
            "prefs": train.get("prefs"), "asked": len(prefs), "gap_sd": gap, "worst_share": worst}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run folders")
    args = ap.parse_args()
    rows = []
    for run in args.runs:
        try:
            row = run_contrast(Path(run))
        except JetxError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if row is not None:
            rows.append(row)
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["task"], r["query"], r["prefs"]), []).append(r)
    cells = []
    for (task, query, prefs), members in sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0]))):
        cell = {"task": task, "query": query, "prefs": prefs, "runs": len(members),
                "gap_sd": float(np.median([m["gap_sd"] for m in members])),
                "worst_share": float(np.median([m["worst_share"] for m in members]))}
        cells.append(cell)
        print(f"{task:7s} {query:13s} K_max {prefs!s:5s} runs {len(members):2d}  median gap {cell['gap_sd']:.2f} sd"
              f"  pairs with a bottom-quartile flight {cell['worst_share']:.2f}")
    print(json.dumps({"cells": cells, "runs": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
