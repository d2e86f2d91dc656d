"""Prediction errors of the pretrained dynamics ensembles, per state group, on held-out data.

Usage: python benchmarks/dynamics_errors.py [--tasks follow chase land] [--random-transitions 5000]
                                            [--oracle-dir DIR] [--weights PATTERN]

For each task: k-step open-loop rollouts (k = 1 and 10) of every member from every start step of
(a) fresh uniform-random episodes (seeds disjoint from the pretraining data's) and (b) oracle-agent
episodes saved by ``benchmarks/eval_agents.py --save-trajectories DIR`` (if DIR/<task>_oracle.npz exists),
driven by the recorded actions. RMSE per `jetx.trainer.flight.state.STATE_GROUPS` group in SI units (m, m/s,
m/s^2, rad/s, unit-vector components, N), averaged over members, beside the RMSE of predicting "no change"
over the same k steps. Prints Markdown tables; last line one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jetx.trainer.pets.dynamics import load_dynamics  # noqa: E402
from jetx.trainer.pets.pretrain import Transitions, collect_random, prediction_errors  # noqa: E402
from jetx.trainer.flight.state import STATE_GROUPS  # noqa: E402


def table(task: str, source: str, errs: dict) -> str:
    """Markdown table: group x (1-step, 10-step) model / no-change RMSE."""
    lines = [f"**{task}, {source}** ({errs['1']['n']} one-step, {errs['10']['n']} ten-step windows; "
             "RMSE model / no-change)", "", "| group | 1 step | 10 steps |", "| --- | --- | --- |"]
    for g in STATE_GROUPS:
        cells = [f"{errs[k]['model'][g]:.3g} / {errs[k]['no_change'][g]:.3g}" for k in ("1", "10")]
        lines.append(f"| {g} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["follow", "chase", "land"])
    ap.add_argument("--random-transitions", type=int, default=5000)
    ap.add_argument("--oracle-dir", type=Path, default=None)
    ap.add_argument("--weights", default=None, help="weights file pattern with {task} (default: the shipped ones)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    out: dict = {}
    for task in args.tasks:
        model = load_dynamics(task, args.weights.format(task=task) if args.weights else None)
        out[task] = {}
        fresh = collect_random(task, args.random_transitions, seed=1)  # seed 1: not the pretraining episodes
        out[task]["random"] = prediction_errors(model, fresh)
        print(table(task, "held-out random-policy episodes", out[task]["random"]) + "\n", flush=True)
        path = args.oracle_dir / f"{task}_oracle.npz" if args.oracle_dir else None
        if path is not None and path.exists():
            out[task]["oracle"] = prediction_errors(model, Transitions.load(path))
            print(table(task, "oracle-agent episodes", out[task]["oracle"]) + "\n", flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
