"""Random reward trees on three features for the brute-force and sampling tests of `jetx.explain`."""

from __future__ import annotations

import math

import numpy as np

from jetx.trainer.reward.tree import LinearLeaves, RewardTree

NAMES = ["f0", "f1", "f2"]


def random_tree(rng: np.random.Generator, max_depth: int = 4, slots: int = 0) -> RewardTree:
    """A random tree on 3 features with thresholds k + 0.5 (k in 0..4) and small integer rewards (ties
    between leaves happen, and paths may test one feature twice, even inconsistently).

    With `slots` > 0 most leaves are linear, with up to `slots` slopes (sometimes two on one feature) and
    clip ends on the half-integer grid, so that they often coincide with thresholds.
    """
    feature, threshold, left, right, value = [], [], [], [], []

    def grow(depth: int) -> int:
        node = len(feature)
        feature.append(-1), threshold.append(math.nan), left.append(-1), right.append(-1)
        value.append(float(rng.integers(-3, 4)))
        if depth < max_depth and rng.random() < 0.7:
            feature[node] = int(rng.integers(0, 3))
            threshold[node] = float(rng.integers(0, 5)) + 0.5
            left[node] = grow(depth + 1)
            right[node] = grow(depth + 1)
        return node

    grow(0)
    if slots == 0:
        return RewardTree(NAMES, feature, threshold, left, right, value)
    lin = LinearLeaves.constant(len(feature), slots)
    for node in range(len(feature)):
        if feature[node] >= 0 or rng.random() < 0.2:
            continue
        for j in range(int(rng.integers(1, slots + 1))):
            lo = float(rng.integers(-1, 5)) / 2
            lin.feature[node, j] = int(rng.integers(0, 3))
            lin.slope[node, j] = float(rng.choice([-2.0, -0.5, 0.25, 1.0, 3.0]))
            lin.low[node, j], lin.high[node, j] = lo, lo + float(rng.integers(0, 5)) / 2
            lin.centre[node, j] = float(rng.uniform(lin.low[node, j], lin.high[node, j]))
    return RewardTree(NAMES, feature, threshold, left, right, value, linear=lin)
