"""Quality of the PETS oracle agent against the random agent: median oracle return over seeded episodes.

Usage: python benchmarks/eval_agents.py [--tasks follow chase land] [--episodes 50] [--threads 1]
                                        [--policies oracle random] [--propagation ts1] [--weights PATTERN]
                                        [--save-trajectories DIR]

Episode k of a task starts from the initial conditions of seed k (the same for every agent); each agent
draws its randomness from that seed's policy stream (`jetx.trainer.flight.policies.policy_rng`). Reported per
task and agent: median / mean / IQR of the oracle return (these medians are the reference points of the
paper's oracle regret ratio), how episodes ended, and task-specific checks:

* chase: share of steps with EJ below the safe altitude (alt < 50 u = 750 m), median distance to RJ (u);
* land: share of steps descending (delta_alt_error <= 0), at the end: |lateral offset| from the centre
  line (m), height (m), |roll| (deg), and the share of episodes that touched down on the gear or passed
  the touchdown point;
* follow: final distance to RJ (u) and final up_error (rad).

Last line: one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jetx.trainer.pets.dynamics import load_dynamics  # noqa: E402
from jetx.trainer.pets.policies import make_policy  # noqa: E402
from jetx.trainer.flight.features import FEATURE_INDEX  # noqa: E402
from jetx.trainer.pets.planner import PlannerConfig  # noqa: E402
from jetx.trainer.flight.policies import policy_rng  # noqa: E402
from jetx.trainer.flight.tasks import fly_episode  # noqa: E402

F = FEATURE_INDEX


def task_checks(task: str, trajs: list) -> dict:
    """Task-specific statistics of a list of Trajectory records."""
    out: dict = {}
    if task == "chase":
        alt = np.concatenate([t.features[:, F["alt"]] for t in trajs])
        out["share_steps_below_safe_alt"] = float(np.mean(alt < 50.0))
        out["episodes_below_safe_alt"] = float(np.mean([np.any(t.features[:, F["alt"]] < 50.0) for t in trajs]))
        out["median_dist_u"] = float(np.median(np.concatenate([t.features[:, F["dist"]] for t in trajs])))
        out["median_los_error_rad"] = float(np.median(np.concatenate([t.features[:, F["los_error"]] for t in trajs])))
    elif task == "land":
        d_alt = np.concatenate([t.features[:, F["delta_alt_error"]] for t in trajs])
        out["share_steps_descending"] = float(np.mean(d_alt <= 0.0))
        out["final_abs_lateral_m"] = float(np.median([abs(t.states[-1, 0] - t.states[-1, 19]) for t in trajs]))
        out["final_height_m"] = float(np.median([t.states[-1, 2] for t in trajs]))
        out["final_abs_roll_deg"] = float(np.median([math.degrees(t.features[-1, F["abs_roll"]]) for t in trajs]))
        out["share_touched_gear"] = float(np.mean([t.states[:, 2].min() < 3.0 and t.end_reason not in
                                                   ("ground_contact", "hard_landing") for t in trajs]))
    else:
        out["final_dist_u"] = float(np.median([t.features[-1, F["dist"]] for t in trajs]))
        out["final_up_error_rad"] = float(np.median([t.features[-1, F["up_error"]] for t in trajs]))
    return out


def evaluate(task: str, policy_name: str, episodes: int, cfg: PlannerConfig, save_dir: Path | None = None,
             weights: str | None = None) -> dict:
    """Fly `episodes` seeded episodes of `task` with the policy; returns the statistics.

    With `save_dir`, the flown states and actions go to SAVE_DIR/<task>_<policy>.npz (a
    `jetx.trainer.pets.pretrain.Transitions` file, e.g. for benchmarks/dynamics_errors.py).
    """
    dynamics = None if weights is None or policy_name == "random" else load_dynamics(task, weights.format(task=task))
    trajs, t0 = [], time.perf_counter()
    fallbacks = 0
    for k in range(episodes):
        policy = make_policy(policy_name, task, policy_rng(k), config=cfg, dynamics=dynamics)
        trajs.append(fly_episode(task, policy, seed=k))
        fallbacks += getattr(policy, "n_fallbacks", 0)
    secs = time.perf_counter() - t0
    if save_dir is not None:
        from jetx.trainer.pets.pretrain import Transitions

        Transitions.from_trajectories(trajs).save(save_dir / f"{task}_{policy_name}.npz")
    ret = np.array([t.oracle_return for t in trajs])
    ends: dict[str, int] = {}
    for t in trajs:
        ends[t.end_reason] = ends.get(t.end_reason, 0) + 1
    steps = sum(t.length for t in trajs)
    return {
        "median_return": float(np.median(ret)),
        "mean_return": float(np.mean(ret)),
        "q25_return": float(np.quantile(ret, 0.25)),
        "q75_return": float(np.quantile(ret, 0.75)),
        "mean_length": steps / episodes,
        "end_reasons": ends,
        "seconds": secs,
        "s_per_step": secs / max(steps, 1),
        "planner_fallbacks": fallbacks,
        **task_checks(task, trajs),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["follow", "chase", "land"])
    ap.add_argument("--policies", nargs="+", default=["oracle", "random"])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--propagation", default="ts1", choices=("ts1", "all"))
    ap.add_argument("--save-trajectories", type=Path, default=None, help="folder for <task>_<policy>.npz")
    ap.add_argument("--weights", default=None, help="dynamics weights file, '{task}' replaced (default: shipped)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = PlannerConfig(propagation=args.propagation)
    results: dict = {}
    for task in args.tasks:
        results[task] = {}
        for pol in args.policies:
            r = evaluate(task, pol, args.episodes, cfg, args.save_trajectories, args.weights)
            results[task][pol] = r
            extra = ", ".join(f"{k} {v:.3g}" for k, v in r.items() if k not in
                              ("median_return", "mean_return", "q25_return", "q75_return", "end_reasons", "seconds",
                               "mean_length", "s_per_step", "planner_fallbacks"))
            print(f"{task:6s} {pol:7s} median {r['median_return']:9.2f}  IQR [{r['q25_return']:.1f}, "
                  f"{r['q75_return']:.1f}]  ends {r['end_reasons']}  {r['s_per_step'] * 1e3:.0f} ms/step  {extra}",
                  flush=True)
    print(json.dumps({"episodes": args.episodes, "propagation": args.propagation, "results": results}))


if __name__ == "__main__":
    main()
