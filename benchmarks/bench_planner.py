"""Planning speed of the PETS agent: decisions per second with the paper's CEM settings, on the CPU.

Usage: python benchmarks/bench_planner.py [--task chase] [--threads 1] [--decisions 200] [--propagation ts1]
       [--rounds 3]

One decision = 10 CEM iterations x 20 candidates x horizon 10 through the dynamics ensemble, with the
features of every predicted transition and the reward model on them (planner.py), and on Land the
predicted termination (imagined steps after passing the touchdown point score zero). Measured for the task's
oracle reward and for a 20-leaf reward tree (built from flat arrays: random splits on the 30 features at
quantiles of real features, so its depth and lookups are like a fitted tree's). The planning path is timed
end to end, alternating ``--rounds`` times with the yardstick `PlainCEM` (the same CEM written plainly in
eager torch: per step the unfolded member network, `features` and the reward model) over the same
decisions; the figure to compare is the ratio of their CPU times (median over rounds), which the load
affects alike. A last, instrumented pass times the rollout through the ensemble, the features
(`trajectory_features`) and reward-model calls separately to give their shares. Wall time and process CPU
time are both reported: on a busy machine the first includes waiting for a core, the second is close to
what an idle core would take (one torch thread).
The 1-minute load average before and after is printed with them. Uses the task's pretrained ensemble when present, else an untrained one of the same
architecture (same cost). Last line: one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from jetx.trainer.pets.agent import PetsAgent  # noqa: E402
from jetx.trainer.pets.dynamics import DynamicsEnsemble, default_weights_path, load_dynamics  # noqa: E402
from jetx.trainer.flight.features import FEATURE_NAMES, features, trajectory_features  # noqa: E402
from jetx.trainer.pets.planner import PlannerConfig, truncated_normal  # noqa: E402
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


class PlainCEM:
    """The yardstick: CEM written plainly in eager torch, at the same settings and on the same models.

    What a direct transcription of PETS with TS1 does per decision: per CEM iteration one member drawn at
    random; per horizon step the member's network on the normalised input (`DynamicsEnsemble.model_input`,
    the layers as `torch.addmm` + ReLU on the unfolded weights, the output de-normalised), the state clamp
    and the attitude axes divided by their norms, then `features` of the step's transition and the reward
    model on them; the elites' weighted mean and std as in `CEMPlanner`, the same truncated-normal sampler
    and warm start. No folding, no preallocation, no batching over the horizon.
    """

    def __init__(self, dyn: DynamicsEnsemble, reward_model, cfg: PlannerConfig, termination, seed: int = 0) -> None:
        self.dyn, self.reward_model, self.cfg, self.termination = dyn, reward_model, cfg, termination
        self.generator = torch.Generator().manual_seed(seed)
        self.mean = torch.zeros(cfg.horizon, 4)

    def reset(self) -> None:
        self.mean = torch.zeros(self.cfg.horizon, 4)

    def _step(self, s: torch.Tensor, a: torch.Tensor, member: int) -> torch.Tensor:
        d = self.dyn
        h = (d.model_input(s, a) - d.in_mean) / d.in_std
        n = len(d.weights)
        for i in range(n):
            h = torch.addmm(d.biases[i][member, 0], h, d.weights[i][member])
            if i < n - 1:
                h = torch.relu(h)
        nxt = torch.clamp(s + h[:, :37] * d.out_std + d.out_mean, d.state_low, d.state_high)
        for start in (12, 15, 31, 34):  # the four attitude axes to unit length
            axis = nxt[:, start:start + 3]
            nxt[:, start:start + 3] = axis / axis.norm(dim=-1, keepdim=True)
        return nxt

    def _returns(self, state: torch.Tensor, seqs: torch.Tensor) -> torch.Tensor:
        member = int(torch.randint(self.dyn.n_members, (1,), generator=self.generator))
        s = state.expand(seqs.shape[0], -1)
        ret = torch.zeros(seqs.shape[0])
        ended = torch.zeros(seqs.shape[0], dtype=torch.bool)
        for h in range(seqs.shape[1]):
            nxt = self._step(s, seqs[:, h], member)
            r = self.reward_model.predict(features(s, nxt))
            ret = ret + torch.where(ended, 0.0, r)
            if self.termination is not None:
                ended = ended | self.termination(s, nxt)
            s = nxt
        return torch.nan_to_num(ret, nan=-math.inf, posinf=-math.inf)

    @torch.inference_mode()
    def act(self, state: np.ndarray) -> np.ndarray:
        c = self.cfg
        x = torch.as_tensor(state, dtype=torch.float32)
        mean, std = self.mean.clone(), torch.full_like(self.mean, c.init_std)
        best = mean
        for _ in range(c.iterations):
            seqs = truncated_normal(mean, std, c.action_low, c.action_high, c.candidates, self.generator)
            ret = self._returns(x, seqs)
            top, idx = torch.topk(ret, c.elites)
            w = torch.exp(c.elite_weight_beta * (top - top[0]))
            w = w / w.sum()
            elites = seqs[idx]
            e_mean = (w[:, None, None] * elites).sum(0)
            e_std = (w[:, None, None] * (elites - e_mean) ** 2).sum(0).sqrt()
            mean = (1 - c.update_rate) * mean + c.update_rate * e_mean
            std = (1 - c.update_rate) * std + c.update_rate * e_std
            best = elites[0]
        self.mean = torch.cat([mean[1:], torch.zeros(1, 4)])
        return best[0].double().numpy()


def warm_up(agent, states: np.ndarray) -> None:
    """A few decisions first: the first calls allocate buffers and fold weights."""
    for s in states[:5]:
        agent.act(s)


def run_decisions(agent, states: np.ndarray, decisions: int) -> tuple[float, float]:
    """Wall and CPU seconds of `decisions` decisions cycling through `states` (a reset every 20)."""
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(decisions):
        if i % 20 == 0:
            agent.reset()
        agent.act(states[i % len(states)])
    return time.perf_counter() - t0, time.process_time() - c0


def stage_shares(dyn: DynamicsEnsemble, reward_model, states: np.ndarray, decisions: int, cfg: PlannerConfig,
                 task: str) -> dict:
    """Shares of a decision's wall time: the rollout through the ensemble, the features, the reward model."""
    agent = PetsAgent(dyn, reward_model, np.random.default_rng(0), cfg, threads=torch.get_num_threads(),
                      termination=success_termination(task))
    obj = agent.objective
    troll = Timed(obj._rollout_time_major)
    tfeat = Timed(trajectory_features)
    tpred = Timed(reward_model.predict)
    obj._rollout_time_major = troll  # type: ignore[method-assign]
    obj.trajectory_reward_fn = lambda traj: tpred(tfeat(traj, 0))  # the agent's path, timed
    warm_up(agent, states)
    troll.seconds = tfeat.seconds = tpred.seconds = 0.0
    total, _ = run_decisions(agent, states, decisions)
    shares = {"dynamics": troll.seconds / total, "features": tfeat.seconds / total,
              "reward_model": tpred.seconds / total}
    shares["other"] = 1.0 - sum(shares.values())
    return shares


def bench(dyn: DynamicsEnsemble, reward_model, states: np.ndarray, decisions: int, cfg: PlannerConfig,
          task: str, rounds: int) -> dict:
    """`rounds` alternations of the agent and `PlainCEM` over the same decisions, then the shares.

    The ratio is agent CPU time / yardstick CPU time per round (median over rounds): both ran in the
    same seconds, so what the machine's load does to one it does to the other.
    """
    term = success_termination(task)  # as make_policy builds the agents (Land: imagined rollouts end)
    walls, cpus, plains = [], [], []
    for _ in range(rounds):
        agent = PetsAgent(dyn, reward_model, np.random.default_rng(0), cfg, threads=torch.get_num_threads(),
                          termination=term)
        plain = PlainCEM(dyn, reward_model, cfg, term)
        warm_up(agent, states)
        warm_up(plain, states)
        wall, cpu = run_decisions(agent, states, decisions)
        walls.append(wall)
        cpus.append(cpu)
        plains.append(run_decisions(plain, states, decisions)[1])
    wall, cpu, plain = statistics.median(walls), statistics.median(cpus), statistics.median(plains)
    return {"decisions_per_s": decisions / wall, "ms_per_decision": 1e3 * wall / decisions,
            "cpu_ms_per_decision": 1e3 * cpu / decisions, "plain_cpu_ms_per_decision": 1e3 * plain / decisions,
            "ratio_to_plain": statistics.median([c / p for c, p in zip(cpus, plains)]),
            "shares": stage_shares(dyn, reward_model, states, max(20, decisions // 2), cfg, task)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="chase", choices=("follow", "chase", "land"))
    ap.add_argument("--threads", type=int, default=1, help="torch threads while planning (the agent's default: 1)")
    ap.add_argument("--decisions", type=int, default=200)
    ap.add_argument("--propagation", default="ts1", choices=("ts1", "all"))
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the planner and the yardstick")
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
    res_oracle = bench(dyn, OracleReward(args.task), states, args.decisions, cfg, args.task, args.rounds)
    res_tree = bench(dyn, tree, states, args.decisions, cfg, args.task, args.rounds)
    load_after = os.getloadavg()[0]
    print(f"1-min load average {load_before:.1f} before, {load_after:.1f} after ({os.cpu_count()} CPUs): "
          "other processes slow these figures down")
    for name, r in (("oracle", res_oracle), (f"tree ({tree.n_leaves} leaves, depth {tree.depth})", res_tree)):
        sh = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["shares"].items())
        print(f"{name:28s} {r['decisions_per_s']:7.1f} decisions/s  {r['ms_per_decision']:6.2f} ms/decision "
              f"(CPU time {r['cpu_ms_per_decision']:.2f} ms = {r['ratio_to_plain']:.3f} of the plain CEM's "
              f"{r['plain_cpu_ms_per_decision']:.1f})  ({sh})")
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
        "plain_cpu_ms_per_decision_oracle": round(res_oracle["plain_cpu_ms_per_decision"], 3),
        "plain_cpu_ms_per_decision_tree": round(res_tree["plain_cpu_ms_per_decision"], 3),
        "ratio_to_plain_oracle": round(res_oracle["ratio_to_plain"], 4),
        "ratio_to_plain_tree": round(res_tree["ratio_to_plain"], 4),
        "rounds": args.rounds,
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
