"""Synthetic reward-learning problems with a known threshold reward (for tests, benchmarks, examples).

Trajectories are random walks in feature space (features of consecutive timesteps are correlated, as
flight features are); the hidden reward is the paper-style ``-100 [alt < 50] - |dist - 20|`` on two of the
features, and preferences come from a deterministic oracle (the higher true return wins, equal returns a
tie) between random distinct pairs, each unordered pair at most once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SyntheticProblem:
    """Aligned arrays of the trajectory-data contract plus the hidden truth."""

    X: np.ndarray            # [n_steps, F]
    traj: np.ndarray         # [n_steps]
    a: np.ndarray            # [K]
    b: np.ndarray            # [K]
    p: np.ndarray            # [K], 1.0 / 0.0 / 0.5
    feature_names: list[str]
    true_reward: np.ndarray  # [n_steps]


def true_reward(alt: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """The hidden reward: -100 when alt < 50, minus the distance of dist from 20."""
    return -100.0 * (alt < 50.0) - np.abs(dist - 20.0)


def synthetic_problem(
    n_traj: int = 200,
    n_prefs: int = 1000,
    n_feat: int = 30,
    min_len: int = 20,
    max_len: int = 25,
    seed: int = 0,
    walk: bool = True,
) -> SyntheticProblem:
    """A problem at the paper's scale by default (200 trajectories of 20-25 steps, 30 features, 1000
    preferences). Feature 0 is `alt`, feature 1 `dist`, the rest `f2`... are distractors.

    Args:
        walk: random-walk features (realistic); False gives i.i.d. uniform features per timestep, the
            worst case for split search (every leaf is visited by nearly every trajectory).
    """
    if n_feat < 2:
        raise ValueError("need at least the two features of the hidden reward")
    rng = np.random.default_rng(seed)
    lengths = rng.integers(min_len, max_len + 1, n_traj)
    traj = np.repeat(np.arange(n_traj), lengths)
    if walk:
        parts = [rng.uniform(0, 100, n_feat) + np.cumsum(rng.normal(0, 8, (T, n_feat)), axis=0)
                 for T in lengths]
        X = np.concatenate(parts)
    else:
        X = rng.uniform(0, 100, (len(traj), n_feat))
    X = np.round(X, 3)  # like logged data: finite precision, some repeated values
    r = true_reward(X[:, 0], X[:, 1])
    ret = np.bincount(traj, weights=r, minlength=n_traj)
    max_pairs = n_traj * (n_traj - 1) // 2
    if n_prefs > max_pairs:
        raise ValueError(f"{n_prefs} preferences need more than {n_traj} trajectories")
    seen: set[tuple[int, int]] = set()
    a_list: list[int] = []
    b_list: list[int] = []
    while len(a_list) < n_prefs:
        i, j = (int(v) for v in rng.integers(0, n_traj, 2))
        if i == j or (min(i, j), max(i, j)) in seen:
            continue
        seen.add((min(i, j), max(i, j)))
        a_list.append(i)
        b_list.append(j)
    a = np.asarray(a_list, dtype=np.int64)
    b = np.asarray(b_list, dtype=np.int64)
    p = np.where(ret[a] > ret[b], 1.0, np.where(ret[a] < ret[b], 0.0, 0.5))
    names = ["alt", "dist"] + [f"f{k}" for k in range(2, n_feat)]
    return SyntheticProblem(X, traj, a, b, p, names, r)
