"""Held-out data for reward-model generalisation studies: flown trajectories split into train and test.

A reward model is useful when it scores flights it has never seen the way the expert would. This module
makes, per task, a fixed **pool** of flown trajectories from a mix of agents, and draws from it, per seed,
disjoint training and test sets with the oracle's per-step rewards:

* ``oracle`` (100): PETS planning on the oracle reward with action noise ``frac(k * golden ratio)``
  (0 to 1), made as the shipped evaluation set is (`jetx.trainer.loop.orr_reference`, same planner and
  noise) but other flights;
* ``random`` (150): uniform random actions;
* ``tree`` (120): PETS planning on paper-recipe reward trees, 30 flights for each of 4 trees fitted on
  25, 50, 100 and 200 of the trajectories above with 5 oracle preferences per trajectory (so from poor
  to good trees), with action noise ``0.5 * frac(k * golden ratio)`` and 5 CEM iterations (half the
  paper's: half the flying time).

Pool flight k (0-99 oracle, 100-249 random, 250-369 tree) starts from the initial conditions of seed
``POOL_SEED_BASE + k``, and its generators are seeded from the same base, so the pool (370
trajectories) shares no flight with Table 1's evaluation set (seeds ``EVALSET_SEED_BASE + k``) nor with
the reference rollouts of the ORR medians (``ROLLOUT_SEED_BASE + k``): models tuned and scored on it
never see the flights Table 1 scores them on. Building a pool flies 370 episodes (1.5-2 minutes per
task on 2 shared cores).

The pools ship in the repository (``benchmarks/data/heldout_<task>.npz``, features stored as float32)
so that every machine scores the same flights: a PETS flight depends on the last bits of torch's CPU
arithmetic, which differ between processors, and the planner amplifies them, so pools built on two
machines differ (the same machine rebuilds its own exactly). Each file records the sha256 of the
assets it was flown with (the task's reference data and dynamics); loading warns when those assets have
changed since, and ``--rebuild`` flies the pool again with the current ones.

    from benchmarks.heldout import heldout_split
    d = heldout_split("chase", seed=0)             # 200 train, 100 test trajectories
    a, b, p = d["sample_prefs"](1000, np.random.default_rng(0), error_rate=0.2)
    acc = pair_accuracy(d["returns_test"], predicted_test_returns)

    python benchmarks/heldout.py --task chase             # check the pool of a task (build it if missing)
    python benchmarks/heldout.py --task chase --rebuild   # fly it again with the current assets
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

POOL_VERSION = 2  # 1 held the evaluation set itself in place of the oracle flights
POOL_SEED_BASE = 700_000_000
N_RANDOM = 150
TREE_SIZES = (25, 50, 100, 200)
FLIGHTS_PER_TREE = 30
TREE_NOISE_MAX = 0.5
TREE_PLANNER = {"iterations": 5}  # half the paper's CEM iterations: half the flying time, similar flights
N_ORACLE = 100
AGENTS = ("oracle", "random", "tree")
_GOLDEN = 0.6180339887498949


POOL_DIR = Path(__file__).resolve().parent / "data"


def pool_path(task: str) -> Path:
    """The shipped file of a task's pool."""
    return POOL_DIR / f"heldout_{task}.npz"


def pool_assets(task: str) -> dict[str, str]:
    """sha256 of the files a task's pool is flown with: its reference data (whose settings make the
    oracle flights, and whose evaluation set the pool avoids) and the dynamics weights its PETS flights
    plan with."""
    from jetx.trainer.loop.orr_reference import asset_path, dynamics_sha256, file_sha256

    return {"reference": file_sha256(asset_path(task)), "dynamics": dynamics_sha256(task, None) or "missing"}


def changed_assets(task: str, pool: dict[str, np.ndarray]) -> list[str]:
    """The assets ("reference", "dynamics") whose files differ from those `pool` was flown with."""
    return [k for k, v in pool_assets(task).items() if str(pool[f"{k}_sha256"]) != v]


def _oracle_prefs(ids: np.ndarray, returns: np.ndarray, n: int, rng: np.random.Generator) -> tuple:
    """n distinct random pairs of `ids` labelled by the deterministic oracle (ties at random)."""
    a, b = random_pairs(len(ids), n, rng)
    ga, gb = returns[a], returns[b]
    p = np.where(ga > gb, 1.0, np.where(ga < gb, 0.0, (rng.random(len(a)) < 0.5).astype(float)))
    return ids[a], ids[b], p


def random_pairs(n_items: int, n_pairs: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """`n_pairs` distinct unordered pairs of 0..n_items-1, uniformly at random, in random order of ends."""
    total = n_items * (n_items - 1) // 2
    if n_pairs > total:
        raise ValueError(f"{n_pairs} pairs asked of {n_items} items ({total} distinct pairs)")
    flat = rng.choice(total, size=n_pairs, replace=False)
    iu, ju = np.triu_indices(n_items, 1)
    i, j = iu[flat], ju[flat]
    swap = rng.random(n_pairs) < 0.5
    return np.where(swap, j, i), np.where(swap, i, j)


def build_pool(task: str, log: Callable[[str], None] = print) -> dict[str, np.ndarray]:
    """Fly the pool of `task` (see the module docstring); arrays X, traj, reward, agent, noise."""
    import torch

    from jetx.trainer.flight.features import FEATURE_NAMES
    from jetx.trainer.flight.tasks import fly_episode
    from jetx.trainer.loop.orr_reference import (NoisyPolicy, ReferenceData, asset_path, fly_evalset_trajectory,
                                                 planner_config)
    from jetx.trainer.pets.policies import make_policy
    from jetx.trainer.reward.fit import PreferencePairs, fit_reward_tree
    from jetx.trainer.reward.recipes import recipe_for, task_return_sign

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    settings = ReferenceData.from_bytes(asset_path(task).read_bytes(), source=str(asset_path(task))).settings
    X: list[np.ndarray] = []
    traj: list[np.ndarray] = []
    reward: list[np.ndarray] = []
    agent: list[np.ndarray] = []
    noise: list[np.ndarray] = []
    k = 0  # pool flight number = trajectory id (initial conditions POOL_SEED_BASE + k)

    def add(tr: Any, code: int, sigma: float) -> None:
        nonlocal k
        X.append(np.asarray(tr.features, dtype=np.float64))
        traj.append(np.full(tr.length, k, dtype=np.int64))
        reward.append(np.asarray(tr.oracle_rewards, dtype=np.float64))
        agent.append(np.array([code]))
        noise.append(np.array([sigma]))
        k += 1

    for _ in range(N_ORACLE):
        tr, sigma = fly_evalset_trajectory(settings, k, seed_base=POOL_SEED_BASE)
        add(tr, 0, sigma)
    log(f"{task}: {N_ORACLE} noisy oracle flights ({time.perf_counter() - t0:.0f} s)")
    for _ in range(N_RANDOM):
        rng = np.random.default_rng([POOL_SEED_BASE, k, 1])
        add(fly_episode(task, make_policy("random", task, rng), POOL_SEED_BASE + k), 1, 1.0)
    log(f"{task}: {N_RANDOM} random flights ({time.perf_counter() - t0:.0f} s)")
    # trees from poor to good, fitted on oracle and random flights
    Xs, ts, rs = np.concatenate(X), np.concatenate(traj), np.concatenate(reward)
    ids = np.unique(ts)
    rets = np.bincount(np.searchsorted(ids, ts), weights=rs)
    order = np.random.default_rng([POOL_SEED_BASE, 99]).permutation(len(ids))
    for size in TREE_SIZES:
        pick = np.sort(order[:size])
        rng = np.random.default_rng([POOL_SEED_BASE, 100 + size])
        a, b, p = _oracle_prefs(ids[pick], rets, min(5 * size, size * (size - 1) // 2), rng)
        mask = np.isin(ts, ids[pick])
        tree = fit_reward_tree(Xs[mask], ts[mask], PreferencePairs(a, b, p),
                               recipe_for("paper", return_sign=task_return_sign(task)), feature_names=FEATURE_NAMES,
                               rng=size)
        for f in range(FLIGHTS_PER_TREE):
            sigma = TREE_NOISE_MAX * ((k * _GOLDEN) % 1.0)
            rng = np.random.default_rng([POOL_SEED_BASE, k, 2])
            base = make_policy("learnt", task, rng, reward_model=tree, config=planner_config(TREE_PLANNER))
            add(fly_episode(task, NoisyPolicy(base, sigma, rng), POOL_SEED_BASE + k), 2, sigma)
        log(f"{task}: tree of {size} trajectories ({tree.n_leaves} leaves) flown {FLIGHTS_PER_TREE} times "
            f"({time.perf_counter() - t0:.0f} s)")
    assets = pool_assets(task)
    return {"X": np.concatenate(X), "traj": np.concatenate(traj), "reward": np.concatenate(reward),
            "agent": np.concatenate(agent), "noise": np.concatenate(noise),
            "feature_names": np.array(FEATURE_NAMES), "build_s": np.array(time.perf_counter() - t0),
            "version": np.array(POOL_VERSION), "reference_sha256": np.array(assets["reference"]),
            "dynamics_sha256": np.array(assets["dynamics"])}


def load_pool(task: str, build: bool = True, rebuild: bool = False,
              log: Callable[[str], None] = print) -> dict[str, np.ndarray]:
    """The shipped pool of `task` (features as float64), built and saved when missing and `build`, or
    when `rebuild` (progress through `log`). Warns on stderr when the assets it was flown with have
    changed since."""
    path = pool_path(task)
    if path.is_file() and not rebuild:
        with np.load(path, allow_pickle=False) as f:
            pool = {key: f[key] for key in f.files}
        pool["X"] = pool["X"].astype(np.float64)
        if int(pool.get("version", -1)) != POOL_VERSION:
            raise ValueError(f"{path} holds pool version {int(pool.get('version', -1))}, this code expects "
                             f"{POOL_VERSION}: rebuild it with python benchmarks/heldout.py --task {task} --rebuild")
        changed = changed_assets(task, pool)
        if changed:
            print(f"warning: the {task} held-out pool was flown with other {' and '.join(changed)} assets than "
                f"today's; its flights are still fixed data, but rebuild it to score today's agents: "
                f"python benchmarks/heldout.py --task {task} --rebuild", file=sys.stderr)
        return pool
    if not build:
        raise FileNotFoundError(f"no held-out pool for {task} at {path}; run benchmarks/heldout.py --task {task}")
    pool = build_pool(task, log=log)
    pool["X"] = pool["X"].astype(np.float32).astype(np.float64)  # what the saved file gives back
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp{os.getpid()}.npz")
    np.savez_compressed(tmp, **dict(pool, X=pool["X"].astype(np.float32)))
    os.replace(tmp, path)
    log(f"{task}: pool saved to {path}")
    return pool


def pair_accuracy(true_returns: np.ndarray, pred_returns: np.ndarray) -> float:
    """Share of all pairs with unequal true returns that the predicted returns order the same way.

    Equal predicted returns count as wrong (the fit's 0-1 rule); pairs the oracle ties are left out.
    """
    t = np.asarray(true_returns, dtype=np.float64)
    q = np.asarray(pred_returns, dtype=np.float64)
    i, j = np.triu_indices(len(t), 1)
    dt = t[i] - t[j]
    keep = dt != 0
    scale = max(float(np.max(np.abs(q))), 1e-300)
    dq = q[i] - q[j]
    right = np.sign(dt[keep]) * dq[keep] > 1e-9 * scale
    return float(np.mean(right))


def heldout_split(task: str, seed: int, n_train: int = 200, n_test: int = 100) -> dict[str, Any]:
    """Disjoint train and test trajectories of the task's pool, drawn by `seed`.

    Returns a dict with, for part in ("train", "test"): ``X_<part>`` [steps, 30] features, ``traj_<part>``
    [steps] trajectory ids (pool ids, rows contiguous), ``ids_<part>`` sorted ids, ``returns_<part>``
    oracle returns aligned with the ids, ``rewards_<part>`` per-step oracle rewards, ``agent_<part>``
    agent names per id; ``feature_names``; and ``sample_prefs(n, rng, error_rate=0.0) -> (a, b, p)``:
    n distinct random pairs of training trajectories labelled by the oracle, deterministic for
    error_rate 0 (ties at random), otherwise Bradley-Terry with the temperature beta whose expected error
    rate over all training pairs is `error_rate` (the paper's noise study; `beta_for(error_rate)` gives it).
    """
    from jetx.trainer.flight.oracles import calibrate_beta, preference_probability

    pool = load_pool(task)
    X, traj, reward = pool["X"], pool["traj"], pool["reward"]
    ids = np.unique(traj)
    if n_train + n_test > len(ids):
        raise ValueError(f"the {task} pool has {len(ids)} trajectories, {n_train} + {n_test} asked")
    rng = np.random.default_rng([POOL_VERSION, int(seed), 7])
    perm = rng.permutation(ids)
    out: dict[str, Any] = {"task": task, "seed": int(seed), "feature_names": [str(n) for n in pool["feature_names"]]}
    starts = np.searchsorted(traj, ids)
    ends = np.r_[starts[1:], len(traj)]
    for part, chosen in (("train", perm[:n_train]), ("test", perm[n_train:n_train + n_test])):
        chosen = np.sort(chosen)
        rows = np.concatenate([np.arange(starts[i], ends[i]) for i in np.searchsorted(ids, chosen)])
        out[f"X_{part}"] = X[rows]
        out[f"traj_{part}"] = traj[rows]
        out[f"rewards_{part}"] = reward[rows]
        out[f"ids_{part}"] = chosen
        out[f"returns_{part}"] = np.bincount(np.searchsorted(chosen, traj[rows]), weights=reward[rows],
                                             minlength=len(chosen))
        out[f"agent_{part}"] = [AGENTS[int(pool["agent"][i])] for i in np.searchsorted(ids, chosen)]
    train_ids, train_ret = out["ids_train"], out["returns_train"]
    iu, ju = np.triu_indices(len(train_ids), 1)
    betas: dict[float, float] = {}

    def beta_for(error_rate: float) -> float:
        if error_rate not in betas:
            betas[error_rate] = calibrate_beta(train_ret[iu], train_ret[ju], error_rate)
        return betas[error_rate]

    def sample_prefs(n: int, rng: np.random.Generator, error_rate: float = 0.0) -> tuple:
        i, j = random_pairs(len(train_ids), int(n), rng)
        ga, gb = train_ret[i], train_ret[j]
        if error_rate == 0.0:
            p = np.where(ga > gb, 1.0, np.where(ga < gb, 0.0, (rng.random(len(i)) < 0.5).astype(float)))
        else:
            p = (rng.random(len(i)) < preference_probability(ga, gb, beta_for(error_rate))).astype(float)
        return train_ids[i], train_ids[j], p

    out["sample_prefs"] = sample_prefs
    out["beta_for"] = beta_for
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", action="append", choices=("follow", "chase", "land"))
    parser.add_argument("--rebuild", action="store_true", help="fly the pools again with the current assets")
    args = parser.parse_args(argv)
    summary = {}
    for task in args.task or ["follow", "chase", "land"]:
        pool = load_pool(task, rebuild=args.rebuild, log=lambda s: print(s, flush=True))
        ids, inv = np.unique(pool["traj"], return_inverse=True)
        ret = np.bincount(inv, weights=pool["reward"])
        summary[task] = {"trajectories": int(len(ids)), "steps": int(len(pool["traj"])),
                         "build_s": float(pool["build_s"]), "assets_changed": changed_assets(task, pool),
                         "median_return": {a: float(np.median(ret[pool["agent"] == c])) for c, a in enumerate(AGENTS)}}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
