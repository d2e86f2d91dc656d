"""Hand-built Chase-like run stores for the diagram and report tests (no simulator, no fitting).

Trajectories have smooth, plausible `dist`, `alt`, `los_error` and `abs_roll` profiles (a few dive below
alt 50), oracle rewards come from the real Chase oracle, and the tree is written by hand so every number
in a diagram can be checked: its leaf values are the mean oracle reward of their timesteps and its
provenance is counted from the data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jetx.trainer.flight.features import FEATURE_NAMES
from jetx.trainer.flight.oracles import reward
from jetx.trainer.reward.tree import LeafProvenance, RewardTree
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory

F = {n: i for i, n in enumerate(FEATURE_NAMES)}


def chase_features(rng: np.random.Generator, T: int, dive: bool) -> np.ndarray:
    """[T, 30] features of one synthetic Chase flight."""
    X = rng.normal(0.0, 0.05, size=(T, len(FEATURE_NAMES)))
    t = np.arange(T)
    start, end = rng.uniform(60, 120), rng.uniform(15, 55)
    dist = end + (start - end) * np.exp(-t / rng.uniform(4, 9)) + rng.normal(0, 1.0, T)
    alt0 = rng.uniform(70, 160)
    alt = alt0 + np.cumsum(rng.normal(-1.0, 2.0, T))
    if dive:
        alt = alt0 - (alt0 - rng.uniform(25, 45)) * np.clip((t - T / 2) / (T / 3), 0, 1)
    X[:, F["dist"]] = dist
    X[:, F["closing_speed"]] = np.r_[dist[0] - start, np.diff(dist)]
    X[:, F["alt"]] = alt
    X[:, F["los_error"]] = np.abs(rng.uniform(0.2, 1.2) * np.exp(-t / 8) + rng.normal(0, 0.05, T))
    X[:, F["abs_roll"]] = np.abs(rng.normal(0, 0.25, T))
    X[:, F["speed"]] = rng.uniform(10, 14) + rng.normal(0, 0.2, T)
    X[:, F["g_force"]] = 1 + np.abs(rng.normal(0, 0.3, T))
    return X


def chase_tree(X: np.ndarray | None = None, oracle: np.ndarray | None = None,
               traj: np.ndarray | None = None) -> RewardTree:
    """The hand-written 6-leaf tree (root alt < 50); with data, values and provenance come from it.

        alt < 50                         -> leaf 1
        alt >= 50: dist < 43.3
                      los_error < 0.3    -> leaf 2
                      los_error >= 0.3   -> leaf 3
                   dist >= 43.3
                      closing_speed < 0
                         dist < 73       -> leaf 4
                         dist >= 73      -> leaf 5
                      closing_speed >= 0 -> leaf 6
    """
    feature = [F["alt"], -1, F["dist"], F["los_error"], -1, -1, F["closing_speed"], F["dist"], -1, -1, -1]
    threshold = [50.0, np.nan, 43.3, 0.3, np.nan, np.nan, 0.0, 73.0, np.nan, np.nan, np.nan]
    left = [1, -1, 3, 4, -1, -1, 7, 8, -1, -1, -1]
    right = [2, -1, 6, 5, -1, -1, 10, 9, -1, -1, -1]
    value = [0.0, -60.0, -5.0, -3.0, -8.0, -20.0, -25.0, -30.0, -22.0, -40.0, -35.0]
    tree = RewardTree(FEATURE_NAMES, feature, threshold, left, right, value)
    if X is None:
        return tree
    leaves = tree.apply(X)
    g = {int(i): float(oracle[traj == i].sum()) for i in np.unique(traj)}
    value = np.array(value)
    provenance = {}
    for node in range(tree.n_nodes):
        rows = leaves == tree.leaf_id[node] if tree.feature[node] < 0 else np.zeros(len(X), bool)
        if tree.feature[node] < 0 and rows.any():
            value[node] = float(oracle[rows].mean())
            ids, counts = np.unique(traj[rows], return_counts=True)
            provenance[int(tree.leaf_id[node])] = LeafProvenance(ids, counts, np.array([g[int(i)] for i in ids]))
    # internal nodes: the time-weighted reward of their merged leaf
    for node in reversed(tree.preorder()):
        if tree.feature[node] >= 0:
            under = np.isin(leaves, [l for l in _leaves_under(tree, node)])
            value[node] = float(oracle[under].mean()) if under.any() else 0.0
    return RewardTree(FEATURE_NAMES, feature, threshold, left, right, value, provenance=provenance,
                      fit_info={"note": "hand-built for tests"})


def _leaves_under(tree: RewardTree, node: int) -> list[int]:
    if tree.feature[node] < 0:
        return [int(tree.leaf_id[node])]
    return _leaves_under(tree, int(tree.left[node])) + _leaves_under(tree, int(tree.right[node]))


def make_run(run_dir: Path, seed: int = 0, n_traj: int = 30, T: int = 20, model: str = "tree",
             updates: bool = True) -> Path:
    """A finished Chase run with `n_traj` episodes, ~4 preferences each, one update per episode and
    Figure 4 metrics; returns its folder."""
    rng = np.random.default_rng(seed)
    config = {"task": "chase", "model": model, "seed": seed, "episodes": n_traj, "note": "synthetic test run"}
    feats = [chase_features(rng, T, dive=(i % 7 == 3)) for i in range(n_traj)]
    X = np.concatenate(feats)
    traj = np.repeat(np.arange(n_traj), T)
    oracle = np.asarray(reward("chase", X), dtype=np.float64)
    returns = np.array([oracle[traj == i].sum() for i in range(n_traj)])
    best_ref, random_ref = returns.max() + 50.0, returns.min() - 200.0
    tree = chase_tree(X, oracle, traj)
    with RunStore.create(run_dir, config) as store:
        for i, f in enumerate(feats):
            tr = Trajectory("chase", rng.normal(size=(T + 1, 37)), rng.uniform(-1, 1, (T, 4)), f,
                            oracle[traj == i], seed=i, info={"policy": "pets"})
            store.add_trajectory(tr, episode=i, leaf_ids=tree.apply(f))
            for j in rng.choice(i, size=min(i, 4), replace=False) if i else []:
                store.add_preference(i, int(j), float(returns[i] > returns[j]), "oracle", episode=i)
            if not updates:
                continue
            small = i < n_traj // 3
            up_tree = RewardTree.single_leaf(FEATURE_NAMES, float(oracle[: (i + 1) * T].mean())) if small else tree
            if model == "nn":
                store.add_update(i, "nn", model_blob=b"weights", loss_01=0.3)
            else:
                store.add_update(i, model, tree=up_tree, loss_01=0.3 - 0.004 * i)
            store.put_metrics(i, {
                "oracle_return": float(returns[i]),
                "orr": float((best_ref - returns[i]) / (best_ref - random_ref)),
                **({} if model == "nn" else {"n_leaves": 1 if small else tree.n_leaves}),
                "loss_01": float(0.35 - 0.005 * i + rng.normal(0, 0.02)),
                "reward_corr": float(min(0.95, 0.3 + 0.03 * i + rng.normal(0, 0.03))),
                "rank_corr": float(min(0.9, 0.2 + 0.03 * i + rng.normal(0, 0.03))),
            })
        store.set_status("finished")
    return run_dir
