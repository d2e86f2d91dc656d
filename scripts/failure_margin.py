"""How strongly each run's final reward model charges for a failed flight, against the oracle.

A planner only avoids a crash if the reward model makes crashing cost more than the alternatives
within its horizon. For each run given, this scores every online trajectory of the run with its final
model (tree or NN) and compares the mean per-step reward on flights that failed (`FAILURE_REASONS`:
ground contact, hard landing, ...; padded with their last transition) with the mean on flights that
did not, in units of the model's own per-step reward sd over all of the run's steps (so models on
different scales compare). The oracle reward on the same steps gives the margin to aim for.

    python scripts/failure_margin.py runs/sweeps/table1/runs/land-*      # one line per run, JSON last

Output per run: online flights that failed, and the margin (not-failed minus failed mean step reward,
in sd) of the model and of the oracle. A model margin far below the oracle's means the model orders
flights but barely penalises the failure itself.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jetx.errors import JetxError  # noqa: E402
from jetx.trainer.flight.tasks import FAILURE_REASONS  # noqa: E402
from jetx.trainer.loop.evaluate import load_model  # noqa: E402
from jetx.trainer.loop.store import RunStore  # noqa: E402


def margin(rewards: np.ndarray, failed: np.ndarray) -> float | None:
    """(mean reward of not-failed steps - mean of failed steps) / sd of all steps; None if undefined."""
    sd = float(rewards.std())
    if sd == 0.0 or failed.all() or not failed.any():
        return None
    return float((rewards[~failed].mean() - rewards[failed].mean()) / sd)


def _fmt(value: float | None) -> str:
    return "  n/a" if value is None else f"{value:5.2f}"


def run_margin(run: Path) -> dict:
    """The failure margins of one run's final model and of the oracle over its online trajectories."""
    with RunStore.open(run) as store:
        model = load_model(store)
        trajs = store.trajectories()
    predicted, oracle, failed = [], [], []
    for t in trajs:
        X = np.asarray(t.features, dtype=float)
        predicted.append(np.asarray(model.predict(X), dtype=float).ravel())
        oracle.append(np.asarray(t.oracle_rewards, dtype=float).ravel())
        failed.append(np.full(len(X), t.end_reason in FAILURE_REASONS))
    p, o, f = np.concatenate(predicted), np.concatenate(oracle), np.concatenate(failed)
    return {"run": run.name, "flights": len(trajs), "failed": sum(t.end_reason in FAILURE_REASONS for t in trajs),
            "margin_model": margin(p, f), "margin_oracle": margin(o, f)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run folders")
    args = ap.parse_args()
    rows = []
    for run in args.runs:
        try:
            row = run_margin(Path(run))
        except JetxError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        rows.append(row)
        print(f"{row['run']:20s} failed {row['failed']:3d} of {row['flights']}  margin (sd): "
              f"model {_fmt(row['margin_model'])}  oracle {_fmt(row['margin_oracle'])}")
    print(json.dumps({"runs": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
