"""Planning speed of the PETS agent: decisions per second with the paper's CEM settings, on the CPU.

Usage: python benchmarks/bench_planner.py [--task chase] [--threads 1] [--decisions 200] [--propagation ts1]

One decision = 10 CEM iterations x 20 candidates x horizon 10 through the dynamics ensemble, with the
features of every predicted transition and the reward model on them (planner.py), and on Land the
predicted termination (imagined steps after passing the touchdown point score zero). Measured for the task's
oracle reward and for a 20-leaf reward tree (built from flat arrays: random splits on the 30 features at
quantiles of real features, so its depth and lookups are like a fitted tree's). The planning path is timed
end to end; a second, instrumented pass times the dynamics (`DynamicsEnsemble.rollout`), features
(`trajectory_features`) and reward-model calls separately to give their shares. Wall time and process CPU
time are both reported: on a busy machine the first includes waiting for a core, the second is close to
what an idle core would take (one torch thread).
The 1-minute load average before and after is printed with them. Uses the task's pretrained ensemble when present, else an untrained one of the same
architecture (same cost). Last line: one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jetx.trainer.pets.agent import PetsAgent  # noqa: E402
from jetx.trainer.pets.dynamics import DynamicsEnsemble, default_weights_path, load_dynamics  # noqa: E402
from jetx.trainer.flight.features import FEATURE_NAMES, features, trajectory_features  # noqa: E402
from jetx.trainer.pets.planner import PlannerConfig  # noqa: E402
from jetx.trainer.reward.models import OracleReward  # noqa: E402
from jetx.trainer.reward.tree import RewardTree  # noqa: E402
from jetx.trainer.flight.tasks import success_termination  # noqa: E402


def start_states(task: str, n: int) -> np.ndarray:
    """Initial states of n seeded episodes of the task, plus a few random-policy steps for variety."""
    from jetx.trainer.flight.policies import RandomPolicy
    from jetx.trainer.flight.tasks import TaskEpisode

    out = []
    for i in range(n):
        rng = np.random.default_rng(1000 + i)
        ep = TaskEpisode(task, rng)
        pol = RandomPolicy(np.random.default_rng(i))
        for _ in range(i % 4):
            res = ep.step(pol.act(ep.state))
            if res.terminated or res.truncated:
                break
        out.append(np.array(ep.state, dtype=np.float64))
    return np.stack(out)


def random_tree(feats: np.ndarray, n_leaves: int, rng: np.random.Generator) -> RewardTree:
    """A tree of n_leaves leaves: repeatedly split a random leaf on a random feature at a data quantile."""
    feature, threshold, left, right, value = [-1], [np.nan], [-1], [-1], [0.0]
    leaves = [0]
    while len(leaves) < n_leaves:
        node = leaves.pop(int(rng.integers(len(leaves))))
        f = int(rng.integers(feats.shape[1]))
        t = float(np.quantile(feats[:, f], rng.uniform(0.1, 0.9)))
        feature[node], threshold[node] = f, t
        for side in (left, right):
            side[node] = len(feature)
            leaves.append(len(feature))
            feature.append(-1), threshold.append(np.nan), left.append(-1), right.append(-1)
            value.append(float(rng.normal()))
    return RewardTree(list(FEATURE_NAMES), np.array(feature), np.array(threshold), np.array(left),
                      np.array(right), np.array(value))


class Timed:
    """Wraps a callable, accumulating its wall time (torch CPU ops are synchronous: timings are exact)."""

    def __init__(self, fn):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.seconds += time.perf_counter() - t
        return out


class TimedDynamics:
    """The ensemble with its rollout and step calls timed."""

    def __init__(self, dyn: DynamicsEnsemble):
        self.dyn = dyn
        self.n_members = dyn.n_members
        self.rollout = Timed(dyn.rollout)
        self.step = Timed(dyn.step)
        self.step_all = Timed(dyn.step_all)

    def eval(self) -> "TimedDynamics":
        return self

    @property
    def seconds(self) -> float:
        return self.rollout.seconds + self.step.seconds + self.step_all.seconds


def bench(dyn: DynamicsEnsemble, reward_model, states: np.ndarray, decisions: int, cfg: PlannerConfig,
          task: str) -> dict:
    """Median-free throughput over `decisions` decisions cycling through `states`, then the shares."""
    threads = torch.get_num_threads()
    term = success_termination(task)  # as make_policy builds the agents (Land: imagined rollouts end)
    agent = PetsAgent(dyn, reward_model, np.random.default_rng(0), cfg, threads=threads, termination=term)
    for s in states[:5]:  # warm-up: first calls allocate and fold weights
        agent.act(s)
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(decisions):
        if i % 20 == 0:
            agent.reset()
        agent.act(states[i % len(states)])
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    # instrumented pass: time each stage of the objective
    tdyn = TimedDynamics(dyn)
    tfeat = Timed(trajectory_features)
    tpred = Timed(reward_model.predict)
    agent2 = PetsAgent(tdyn, reward_model, np.random.default_rng(0), cfg, threads=threads,  # type: ignore[arg-type]
                       termination=term)
    agent2.objective.trajectory_reward_fn = lambda traj: tpred(tfeat(traj, 0))  # the agent's path, timed
    n2 = max(20, decisions // 2)
    t1 = time.perf_counter()
    for i in range(n2):
        agent2.act(states[i % len(states)])
    total2 = time.perf_counter() - t1
    shares = {
        "dynamics": tdyn.seconds / total2,
        "features": tfeat.seconds / total2,
        "reward_model": tpred.seconds / total2,
    }
    shares["other"] = 1.0 - sum(shares.values())
    return {"decisions_per_s": decisions / total, "ms_per_decision": 1e3 * total / decisions,
            "cpu_ms_per_decision": 1e3 * cpu / decisions, "shares": shares}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="chase", choices=("follow", "chase", "land"))
    ap.add_argument("--threads", type=int, default=1, help="torch threads while planning (the agent's default: 1)")
    ap.add_argument("--decisions", type=int, default=200)
    ap.add_argument("--propagation", default="ts1", choices=("ts1", "all"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    pretrained = default_weights_path(args.task).exists()
    if pretrained:
        dyn = load_dynamics(args.task)
    else:
        dyn = DynamicsEnsemble()
        print("note: no pretrained weights, timing an untrained ensemble of the same size")
    states = start_states(args.task, 20)
    if not pretrained:
        s = torch.as_tensor(states, dtype=torch.float32)
        dyn.set_normalisation(s, torch.zeros(len(s), 4), s + 1.0)
    dyn.eval()
    cfg = PlannerConfig(propagation=args.propagation)

    with torch.inference_mode():  # quantiles of features of predicted transitions for the tree
        st = torch.as_tensor(states, dtype=torch.float32)
        nxt = dyn.predict_next(st, torch.rand(len(st), 4) * 2 - 1)
        feats = features(st.expand_as(nxt), nxt).reshape(-1, len(FEATURE_NAMES)).numpy()
    tree = random_tree(feats, 20, np.random.default_rng(0))

    load_before = os.getloadavg()[0]
    res_oracle = bench(dyn, OracleReward(args.task), states, args.decisions, cfg, args.task)
    res_tree = bench(dyn, tree, states, args.decisions, cfg, args.task)
    load_after = os.getloadavg()[0]
    print(f"1-min load average {load_before:.1f} before, {load_after:.1f} after ({os.cpu_count()} CPUs): "
          "other processes slow these figures down")
    for name, r in (("oracle", res_oracle), (f"tree ({tree.n_leaves} leaves, depth {tree.depth})", res_tree)):
        sh = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["shares"].items())
        print(f"{name:28s} {r['decisions_per_s']:7.1f} decisions/s  {r['ms_per_decision']:6.2f} ms/decision "
              f"(CPU time {r['cpu_ms_per_decision']:.2f} ms)  ({sh})")
    summary = {
        "task": args.task,
        "threads": args.threads,
        "propagation": args.propagation,
        "pretrained_weights": pretrained,
        "settings": {"horizon": cfg.horizon, "iterations": cfg.iterations, "candidates": cfg.candidates,
                     "elites": cfg.elites, "members": dyn.n_members},
        "decisions_per_s_oracle": round(res_oracle["decisions_per_s"], 2),
        "decisions_per_s_tree": round(res_tree["decisions_per_s"], 2),
        "ms_per_decision_oracle": round(res_oracle["ms_per_decision"], 3),
        "ms_per_decision_tree": round(res_tree["ms_per_decision"], 3),
        "cpu_ms_per_decision_oracle": round(res_oracle["cpu_ms_per_decision"], 3),
        "cpu_ms_per_decision_tree": round(res_tree["cpu_ms_per_decision"], 3),
        "shares_oracle": {k: round(v, 3) for k, v in res_oracle["shares"].items()},
        "shares_tree": {k: round(v, 3) for k, v in res_tree["shares"].items()},
        "tree_leaves": tree.n_leaves,
        "tree_depth": tree.depth,
        "load_avg_1min": [round(load_before, 2), round(load_after, 2)],
        "cpus": os.cpu_count(),
        "cpu": platform.processor() or platform.machine(),
        "torch": torch.__version__,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
