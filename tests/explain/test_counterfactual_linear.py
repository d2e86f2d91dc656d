"""Counterfactuals on trees with linear leaves: every option checked by the tree, and none beaten by a
sampled point that changes as few features, lies in the same leaf and scores as much."""

from __future__ import annotations

import numpy as np

from jetx.explain.counterfactual import explain_step, feature_spreads, min_gain_of
from jetx.explain.source import source_from_arrays
from jetx.trainer.reward.tree import LinearLeaves, RewardTree
from random_trees import NAMES, random_tree


def distinct_slopes(tree: RewardTree) -> bool:
    """Whether no leaf has two slopes on one feature (where the cheapest moves are exact)."""
    f = np.where(tree.linear.slope != 0, tree.linear.feature, -1)
    return all(len(set(row[row >= 0].tolist())) == int(np.sum(row >= 0)) for row in f)


def samples(tree: RewardTree, x: np.ndarray, rng: np.random.Generator, k: int, n: int) -> np.ndarray:
    """Points changing at most k features of x, to values on the grid of thresholds and clip ends (just
    below and at each), uniform, or a small step from x (where the smallest slope moves lie)."""
    grid = np.unique(np.r_[tree.threshold[tree.feature >= 0], tree.linear.low.ravel(), tree.linear.high.ravel()])
    grid = np.r_[grid, grid - 1e-9, grid + 0.25, grid - 0.25]
    P = np.repeat(x[None], n, axis=0)
    for i in range(n):
        for j in rng.choice(3, size=int(rng.integers(1, k + 1)), replace=False):
            u = rng.random()
            P[i, j] = rng.choice(grid) if u < 0.5 else rng.uniform(-2, 7) if u < 0.7 else x[j] + rng.normal(0, 0.2)
    return P


def test_counterfactuals_on_random_linear_trees_are_checked_and_smallest():
    rng = np.random.default_rng(5)
    checked = along = 0
    for _ in range(60):
        tree = random_tree(rng, max_depth=3, slots=2)
        if not distinct_slopes(tree):
            continue
        X = rng.uniform(-1, 6, (30, 3))
        s = source_from_arrays(tree, X, np.repeat(np.arange(3), 10), g={})
        spreads = feature_spreads(s)
        min_gain = min_gain_of(tree)
        for row in rng.choice(30, 4, replace=False):
            x = X[row]
            for k in (1, 2):
                ex = explain_step(s, int(s.traj[row]), int(s.t[row]), max_changes=k, max_options=100)
                assert ex.reward == tree.predict(x[None])[0]
                assert not any("landed in" in note for note in ex.notes)
                P = samples(tree, x, rng, k, 3000)
                leaf_p, reward_p = tree.apply(P), tree.predict(P)
                dist_p = np.sum(np.abs(P - x) / spreads, axis=1)
                offered = {cf.leaf: cf for cf in ex.options}
                for cf in ex.options:
                    x2 = x.copy()
                    for c in cf.changes:
                        x2[NAMES.index(c.feature)] = c.new
                    assert tree.apply(x2[None])[0] == cf.leaf
                    assert tree.predict(x2[None])[0] == cf.reward > ex.reward
                    assert len({c.feature for c in cf.changes}) <= k
                    assert cf.distance == np.sum(np.abs(x2 - x) / spreads) or abs(
                        cf.distance - np.sum(np.abs(x2 - x) / spreads)) < 1e-9
                    # smallest: no sampled point of that leaf nearer, scoring more than the step (at least
                    # the least gain more, when the option needed moves along slopes)
                    rivals = (leaf_p == cf.leaf) & (reward_p >= min(cf.reward, ex.reward + min_gain) - 1e-9)
                    assert not np.any(dist_p[rivals] < cf.distance - 1e-5)
                    along += any(c.along_slope for c in cf.changes)
                # a leaf not offered holds no sampled point scoring clearly more
                for leaf in tree.leaves():
                    if leaf not in offered:
                        assert not np.any((leaf_p == leaf) & (reward_p > ex.reward + min_gain + 1e-9))
                checked += 1
    assert checked > 100 and along > 20


def test_a_linear_leaf_offers_the_move_along_its_own_slope():
    # one leaf: reward = 2 x clip(f0, 0, 4); at f0 = 1 the smallest gain of 1% of the range (8) is 0.08
    lin = LinearLeaves(np.array([[0]]), np.array([[2.0]]), np.array([[0.0]]), np.array([[0.0]]), np.array([[4.0]]))
    tree = RewardTree(NAMES, [-1], [np.nan], [-1], [-1], [0.0], linear=lin)
    X = np.array([[1.0, 0.0, 0.0], [3.0, 1.0, 1.0]])
    s = source_from_arrays(tree, X, np.array([0, 0]), g={})
    ex = explain_step(s, 0, 0)
    (cf,) = ex.options
    assert cf.leaf == 1 and cf.changes[0].along_slope and cf.changes[0].feature == "f0"
    assert abs(cf.gain - 0.08) < 1e-9 and abs(cf.changes[0].new - 1.04) < 1e-9
    assert "moving f0 along its leaf's slope" in ex.to_text() and "(the same leaf)" in ex.to_text()
    assert explain_step(s, 0, 1).options  # at f0 = 3 there is still room up to the clip end 4
