"""A hand-built reward tree, trajectories and preferences whose explanations are worked out by hand.

Features: alt, dist, speed. The tree (node ids in brackets, leaf numbers after 'leaf')::

    [0] alt < 50 ............................. leaf 1
        alt >= 50 -> [2] dist < 73 -> [3] dist < 43.3 ... leaf 2
                                          dist >= 43.3 .. leaf 3
                         dist >= 73 -> [6] speed < 10 ... leaf 4
                                           speed >= 10 .. leaf 5

Trajectories (id: rows as (alt, dist, speed) -> leaf), g and g / T:

    10 (T=4, g 8.0, g/T 2.0):  (60,80,5) 4, (60,85,6) 4, (60,50,5) 3, (40,50,5) 1
    11 (T=3, g 12.0, g/T 4.0): (70,30,8) 2, (70,35,8) 2, (70,60,8) 3
    12 (T=5, g 2.5, g/T 0.5):  (45,20,15) 1, (45,20,15) 1, (55,90,12) 5, (55,95,12) 5, (55,99,12) 5
    20 (T=2, g 6.0, g/T 3.0):  (80,45,9) 3, (80,70,9) 3

Leaf rewards by eq. reward_prediction (sum over visiting trajectories of n_i / N * g_i / T_i):

    leaf 1: 10 x1, 12 x2 -> (1*2.0 + 2*0.5) / 3 = 1.0
    leaf 2: 11 x2        -> 4.0
    leaf 3: 10 x1, 11 x1, 20 x2 -> (2.0 + 4.0 + 2*3.0) / 4 = 3.0
    leaf 4: 10 x2        -> 2.0
    leaf 5: 12 x3        -> 0.5

Preferences (a, b, p, annotator), ids 1..7 in this order:
(11,12,1,oracle) (10,12,1,oracle) (12,20,0,oracle) (10,11,0,oracle) (20,10,0.5,oracle) (12,11,0.2,oracle)
(12,20,0.5,alice). The median g of the four trajectories is 7.0.
"""

from __future__ import annotations

import numpy as np

from jetx.trainer.reward.tree import LeafProvenance, RewardTree
from jetx.trainer.loop.store import RunStore
from jetx.trainer.flight.trajectory import Trajectory

NAMES = ["alt", "dist", "speed"]
G = {10: 8.0, 11: 12.0, 12: 2.5, 20: 6.0}
ROWS = {
    10: [(60, 80, 5), (60, 85, 6), (60, 50, 5), (40, 50, 5)],
    11: [(70, 30, 8), (70, 35, 8), (70, 60, 8)],
    12: [(45, 20, 15), (45, 20, 15), (55, 90, 12), (55, 95, 12), (55, 99, 12)],
    20: [(80, 45, 9), (80, 70, 9)],
}
LEAVES = {10: [4, 4, 3, 1], 11: [2, 2, 3], 12: [1, 1, 5, 5, 5], 20: [3, 3]}
ORACLE = {10: [-5.0, -4.0, -2.0, -100.0], 11: [-1.0, -1.0, -2.0], 12: [-110.0, -110.0, -70.0, -75.0, -79.0],
          20: [-25.0, -50.0]}
LEAF_REWARD = {1: 1.0, 2: 4.0, 3: 3.0, 4: 2.0, 5: 0.5}
VISITS = {1: {10: 1, 12: 2}, 2: {11: 2}, 3: {10: 1, 11: 1, 20: 2}, 4: {10: 2}, 5: {12: 3}}
PREFS = [(11, 12, 1.0, "oracle"), (10, 12, 1.0, "oracle"), (12, 20, 0.0, "oracle"), (10, 11, 0.0, "oracle"),
         (20, 10, 0.5, "oracle"), (12, 11, 0.2, "oracle"), (12, 20, 0.5, "alice")]
PREF_EPISODE = [2, 2, 3, 1, 3, 2, 3]  # the episode of the later trajectory of each pair
EPISODE = {10: 0, 11: 1, 12: 2, 20: 3}


def make_tree(with_provenance: bool = True, with_fit_info: bool = True) -> RewardTree:
    """The tree of the module docstring (internal node values are their merged-leaf rewards)."""
    nan = float("nan")
    tree = RewardTree(
        NAMES,
        feature=[0, -1, 1, 1, -1, -1, 2, -1, -1],
        threshold=[50, nan, 73, 43.3, nan, nan, 10, nan, nan],
        left=[1, -1, 3, 4, -1, -1, 7, -1, -1],
        right=[2, -1, 6, 5, -1, -1, 8, -1, -1],
        value=[28.5 / 14, 1.0, 25.5 / 11, 20.0 / 6, 4.0, 3.0, 1.1, 2.0, 0.5],
    )
    if with_provenance:
        tree.provenance = {
            leaf: LeafProvenance(
                traj=np.array(list(v), dtype=np.int64), n_steps=np.array(list(v.values()), dtype=np.int64),
                g=np.array([G[i] for i in v]),
            )
            for leaf, v in VISITS.items()
        }
    if with_fit_info:
        tree.fit_info = {"return_estimation": {"traj": sorted(G), "g": [G[i] for i in sorted(G)]},
                         "loss_01": 0.0}
    return tree


def arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, traj, oracle) stacked in id order."""
    ids = sorted(ROWS)
    X = np.array([r for i in ids for r in ROWS[i]], dtype=np.float64)
    traj = np.array([i for i in ids for _ in ROWS[i]], dtype=np.int64)
    oracle = np.array([o for i in ids for o in ORACLE[i]])
    return X, traj, oracle


def source(with_provenance: bool = True, with_fit_info: bool = True, prefs: bool = True):
    """The in-memory ExplainSource of the fixture (task chase, oracle rewards known)."""
    from jetx.explain.source import make_preferences, source_from_arrays

    X, traj, oracle = arrays()
    a, b, p, who = zip(*PREFS)
    return source_from_arrays(
        make_tree(with_provenance, with_fit_info), X, traj, make_preferences(a, b, p, who) if prefs else None,
        oracle=oracle, task="chase", origin="fixture",
    )


def build_run(run_dir, nn: bool = False) -> None:
    """A run store with the four trajectories, the preferences and two updates.

    Update 1 (episode 1) is a single-leaf tree fitted on trajectories 10 and 11; update 2 (episode 3) is
    `make_tree()`. With `nn=True` the only update is an NN model instead.
    """
    rng = np.random.default_rng(0)
    with RunStore.create(run_dir, {"task": "chase", "model": "nn" if nn else "tree", "seed": 0}) as store:
        for i in sorted(ROWS):
            T = len(ROWS[i])
            traj = Trajectory(
                "chase", rng.normal(size=(T + 1, 37)), np.zeros((T, 4)),
                np.array(ROWS[i], dtype=np.float64), np.array(ORACLE[i]), seed=i, info={"policy": "test"},
            )
            store.add_trajectory(traj, episode=EPISODE[i], traj_id=i)
        added = set()
        for (a, b, p, who), ep in zip(PREFS, PREF_EPISODE):
            added.add((a, b, who))
            if (b, a, who) in added:
                # A second answer to a pair: the store refuses one now, runs written before it did hold
                # them, and every reader must still count both.
                store._conn.execute("INSERT INTO preferences(a, b, p, annotator, episode, created) "
                                    "VALUES (?, ?, ?, ?, ?, 0)", (a, b, p, who, ep))
            else:
                store.add_preference(a, b, p, who, episode=ep)
        if nn:
            store.add_update(3, "nn", model_blob=b"weights")
            return
        first = RewardTree.single_leaf(NAMES, 0.5)
        first.provenance = {1: LeafProvenance(np.array([10, 11]), np.array([4, 3]), np.array([0.0, 3.5]))}
        first.fit_info = {"return_estimation": {"traj": [10, 11], "g": [0.0, 3.5]}}
        store.add_update(1, "tree", tree=first)
        store.add_update(3, "tree", tree=make_tree(), loss_01=0.0)
