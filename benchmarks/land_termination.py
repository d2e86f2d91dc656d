"""Effect of the planner's predicted termination on Land: paired rollouts with and without it.

Usage: python benchmarks/land_termination.py [--episodes 20] [--no-tree]

The authors' planner zeroes the reward of imagined steps after a predicted termination (Land: passing
the touchdown point along the runway); `make_policy` does so (`jetx.trainer.flight.tasks.passed_touchdown`).
This flies rollout k = 0 .. n-1 of the evaluation seeds (`jetx.trainer.loop.orr_reference.fly_rollout`'s
initial conditions and planner seeds) twice per agent, with the termination and with it switched off,
on the shipped Land dynamics and the paper's planner, and reports the median oracle return of each and
how many paired episodes improved. Agents: the oracle agent, and (unless --no-tree) a 0-1 reward tree
fitted offline on the shipped reference data's (jetx/assets/reference_land.npz, read as it is) evaluation trajectories with 1000 oracle preferences
between random pairs of them; its ORR uses the reference data's oracle and random medians.
Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jetx.trainer.flight.features import FEATURE_NAMES  # noqa: E402
from jetx.trainer.flight.tasks import fly_episode  # noqa: E402
from jetx.trainer.loop.metrics import oracle_regret_ratio  # noqa: E402
from jetx.trainer.loop.orr_reference import AGENT_CODES, ROLLOUT_SEED_BASE, ReferenceData, asset_path  # noqa: E402
from jetx.trainer.pets.policies import make_policy  # noqa: E402
from jetx.trainer.reward.fit import PreferencePairs, fit_reward_tree  # noqa: E402
from jetx.trainer.reward.recipes import PaperRecipe  # noqa: E402


def offline_tree(ref, rng: np.random.Generator):
    """A 0-1 tree from 1000 oracle preferences between random pairs of the evaluation trajectories."""
    ids = np.unique(ref.eval_traj)
    rets = {int(i): float(ref.eval_oracle_rewards[ref.eval_traj == i].sum()) for i in ids}
    pairs = set()
    while len(pairs) < 1000:
        i, j = (int(v) for v in rng.choice(ids, 2, replace=False))
        if (j, i) not in pairs:
            pairs.add((i, j))
    a, b = (np.array(v) for v in zip(*sorted(pairs)))
    p = np.array([1.0 if rets[i] > rets[j] else 0.0 if rets[i] < rets[j] else 0.5 for i, j in zip(a, b)])
    return fit_reward_tree(ref.eval_X, ref.eval_traj, PreferencePairs(a, b, p), PaperRecipe(return_sign="negative"),
                           feature_names=FEATURE_NAMES, rng=rng)


def paired(name: str, model, k: int, masked: bool) -> float:
    rng = np.random.default_rng([ROLLOUT_SEED_BASE, int(k), AGENT_CODES["oracle" if name == "oracle" else "model"]])
    policy = make_policy(name, "land", rng, reward_model=model)
    if not masked:
        policy.objective.termination_fn = None
    return fly_episode("land", policy, ROLLOUT_SEED_BASE + int(k)).oracle_return


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--no-tree", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    # the shipped file as it is: validating it would replay rollouts with today's planner, which the
    # predicted termination changes on Land, and so rebuild it
    ref = ReferenceData.from_bytes(asset_path("land").read_bytes(), str(asset_path("land")))
    agents = [("oracle", None)]
    if not args.no_tree:
        tree = offline_tree(ref, np.random.default_rng(0))
        agents.append(("learnt", tree))
    load0, c0 = os.getloadavg()[0], time.process_time()
    out: dict = {"episodes": args.episodes, "median_oracle_ref": ref.median_oracle, "median_random_ref": ref.median_random}
    for name, model in agents:
        off = np.array([paired(name, model, k, False) for k in range(args.episodes)])
        on = np.array([paired(name, model, k, True) for k in range(args.episodes)])
        key = "oracle_agent" if name == "oracle" else "tree_agent"
        out[key] = {"median_return_without": float(np.median(off)), "median_return_with": float(np.median(on)),
                    "improved": int((on > off).sum()), "equal": int((on == off).sum()),
                    "orr_without": oracle_regret_ratio(float(np.median(off)), ref.median_oracle, ref.median_random),
                    "orr_with": oracle_regret_ratio(float(np.median(on)), ref.median_oracle, ref.median_random)}
        if model is not None:
            out[key]["leaves"] = int(model.n_leaves)
        r = out[key]
        print(f"{key}: median oracle return {r['median_return_without']:.1f} without the predicted termination, "
              f"{r['median_return_with']:.1f} with it; {r['improved']} of {args.episodes} paired episodes improved "
              f"(ORR {r['orr_without']:.3f} -> {r['orr_with']:.3f})")
    out.update(cpu_s=round(time.process_time() - c0, 1), load_avg_1min=[round(load0, 2), round(os.getloadavg()[0], 2)])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
