"""The reward-tree builder: the splitter that criteria drive, greedy pruning, and the finished tree.

`TreeGrower` owns the partition of the training timesteps (each leaf a sorted segment of every
feature's order, kept sorted by stable partitioning) and asks a split criterion
(`jetx.trainer.reward.criteria`) for the next split; `prune_sequence` merges sibling leaves back to the
root by a pruning loss; `build_tree` cuts the grown tree and renumbers it into a `RewardTree` with its
leaves' provenance. The recipes (`jetx.trainer.reward.paper_fit`, `jetx.trainer.reward.jetx_fit`)
put these together.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jetx.trainer.reward import kernels as K
from jetx.trainer.reward.criteria.base import PruneLoss, SplitCriterion
from jetx.trainer.reward.tree import LeafProvenance, LinearLeaves, RewardTree


def node_capacity(max_leaves: int) -> int:
    """Node slots of a tree of at most `max_leaves` leaves."""
    return 2 * int(max_leaves) - 1


class TreeGrower:
    """A growing tree over a fixed training set: the splitter that a split criterion drives.

    Attributes (growth-time node ids; node 0 is the root):
        feature, threshold, left, right, parent: node arrays (leaves: feature -1).
        node_sum, node_n: sum of targets y and number of timesteps under each node; value = sum / n.
        counts: [N, nodes] timesteps of each trajectory under each node.
        G: current predicted return of each trajectory.
        criterion: the `SplitCriterion` that `best_split` asks and `split` tells.

    Args:
        X: [n, F] features of the training timesteps.
        step_traj: [n] compact trajectory index 0..N-1 of each timestep.
        y: [n] per-timestep targets g_i / T_i.
        n_traj: N.
        max_leaves: leaf limit, fixes the node capacity (`node_capacity`).
        criterion: the split criterion, made for this capacity and N.
    """

    def __init__(
        self,
        X: np.ndarray,
        step_traj: np.ndarray,
        y: np.ndarray,
        n_traj: int,
        max_leaves: int,
        criterion: SplitCriterion,
    ) -> None:
        self.Xt = np.ascontiguousarray(np.asarray(X, dtype=np.float64).T)
        self.n_feat, self.n = self.Xt.shape
        self.order = np.ascontiguousarray(np.argsort(self.Xt, axis=1, kind="stable").astype(np.int64))
        self.step_traj = np.ascontiguousarray(step_traj, dtype=np.int64)
        self.y = np.ascontiguousarray(y, dtype=np.float64)
        self.n_traj = int(n_traj)
        self.max_leaves = int(max_leaves)
        self.criterion = criterion
        cap = self.capacity = node_capacity(self.max_leaves)
        self.feature = np.full(cap, -1, dtype=np.int64)
        self.threshold = np.full(cap, np.nan)
        self.left = np.full(cap, -1, dtype=np.int64)
        self.right = np.full(cap, -1, dtype=np.int64)
        self.parent = np.full(cap, -1, dtype=np.int64)
        self.seg_start = np.zeros(cap, dtype=np.int64)
        self.seg_end = np.zeros(cap, dtype=np.int64)
        self.node_sum = np.zeros(cap)
        self.node_n = np.zeros(cap, dtype=np.int64)
        self.counts = np.zeros((self.n_traj, cap), dtype=np.int64)
        self.n_nodes = 1
        self.seg_end[0] = self.n
        self.node_sum[0] = float(np.sum(self.y))
        self.node_n[0] = self.n
        self.counts[:, 0] = np.bincount(self.step_traj, minlength=self.n_traj)
        self.leaf_of_step = np.zeros(self.n, dtype=np.int64)
        self.leaves: list[int] = [0]
        self._refresh_returns()

    # -- state ---------------------------------------------------------------------------------------

    @property
    def value(self) -> np.ndarray:
        """Reward of every node (mean target of its timesteps)."""
        n = self.node_n[: self.n_nodes]
        return self.node_sum[: self.n_nodes] / np.maximum(n, 1)

    def _refresh_returns(self) -> None:
        """Recompute G from scratch (the reference the fast searches must match)."""
        value = self.value
        self.G = np.bincount(self.step_traj, weights=value[self.leaf_of_step], minlength=self.n_traj)

    def threshold_at(self, node: int, feature: int, pos: int) -> float:
        """Threshold of sweep position `pos` of `feature` in leaf `node`."""
        lo = self.Xt[feature, self.order[feature, pos]]
        hi = self.Xt[feature, self.order[feature, pos + 1]]
        return float(K.midpoint(lo, hi))

    def best_split(self) -> tuple[float, int, int, int] | None:
        """The criterion's next split (score, node, feature, position), or None to stop."""
        return self.criterion.best_split(self)

    def split(self, node: int, feature: int, threshold: float) -> tuple[int, int]:
        """Split leaf `node` by `x[feature] < threshold`; returns the (left, right) child ids."""
        if self.feature[node] >= 0:
            raise ValueError(f"node {node} is not a leaf")
        st, en = int(self.seg_start[node]), int(self.seg_end[node])
        n_left = int(K.partition_segment(self.Xt, self.order, st, en, int(feature), float(threshold)))
        if n_left == 0 or n_left == en - st:
            raise ValueError("split leaves one side empty")
        lc, rc = self.n_nodes, self.n_nodes + 1
        self.n_nodes += 2
        self.feature[node] = feature
        self.threshold[node] = threshold
        self.left[node], self.right[node] = lc, rc
        for child, (s0, s1) in ((lc, (st, st + n_left)), (rc, (st + n_left, en))):
            steps = self.order[0, s0:s1]
            self.parent[child] = node
            self.seg_start[child], self.seg_end[child] = s0, s1
            self.node_sum[child] = float(np.sum(self.y[steps]))
            self.node_n[child] = s1 - s0
            self.leaf_of_step[steps] = child
            self.counts[:, child] = np.bincount(self.step_traj[steps], minlength=self.n_traj)
        self.leaves.remove(node)
        self.leaves += [lc, rc]
        self.leaves.sort()
        self.criterion.node_split(self, node)
        self._refresh_returns()
        return lc, rc


def prune_sequence(grower: TreeGrower, loss: PruneLoss) -> list[dict[str, Any]]:
    """Merge sibling leaves greedily back to the root, lowest `loss` after the merge first.

    Does not change the grower. Returns one entry per tree size, from the grown size down to 1:
    {n_leaves, loss, G, merged} with G the predicted returns at that size and `merged` the node whose
    children were merged to reach it (None for the grown tree). Ties go to the highest node id (the
    most recent split).
    """
    n_nodes = grower.n_nodes
    is_leaf = grower.feature[:n_nodes] < 0
    value = grower.value
    counts = np.ascontiguousarray(grower.counts[:, :n_nodes])
    left, right = grower.left[:n_nodes], grower.right[:n_nodes]
    G = grower.G.copy()
    seq: list[dict[str, Any]] = [{"n_leaves": int(is_leaf.sum()), "loss": loss.loss(G), "G": G, "merged": None}]
    while not is_leaf[0]:
        internal = ~is_leaf
        cands = np.flatnonzero(internal & is_leaf[np.maximum(left, 0)] & is_leaf[np.maximum(right, 0)])
        after = loss.merge_losses(cands, left, right, value, counts, G)
        best = np.min(after)
        node = int(cands[np.flatnonzero(after == best)[-1]])
        is_leaf[node] = True
        leaves = np.flatnonzero(is_leaf & _reachable(left, right, is_leaf))
        G = counts[:, leaves] @ value[leaves]
        seq.append({"n_leaves": len(leaves), "loss": loss.loss(G), "G": G, "merged": node})
    return seq


def _reachable(left: np.ndarray, right: np.ndarray, is_leaf: np.ndarray) -> np.ndarray:
    """Nodes reachable from the root when the nodes marked in is_leaf are treated as leaves."""
    seen = np.zeros(len(left), dtype=bool)
    stack = [0]
    while stack:
        node = stack.pop()
        seen[node] = True
        if not is_leaf[node]:
            stack += [int(left[node]), int(right[node])]
    return seen



def build_tree(
    grower: TreeGrower, is_leaf: np.ndarray, names: list[str], used_ids: np.ndarray, g: np.ndarray,
    value: np.ndarray | None = None, linear: LinearLeaves | None = None,
) -> RewardTree:
    """The RewardTree of the grower's tree cut at `is_leaf`, nodes renumbered depth first.

    `value` and `linear` (per growth-time node) default to the grower's mean targets, all constant.
    """
    order: list[int] = []
    stack = [0]
    while stack:
        node = stack.pop()
        order.append(node)
        if not is_leaf[node]:
            stack += [int(grower.right[node]), int(grower.left[node])]  # left popped first
    new_id = {old: i for i, old in enumerate(order)}
    n = len(order)
    feature = np.full(n, -1, dtype=np.int64)
    threshold = np.full(n, np.nan)
    left = np.full(n, -1, dtype=np.int64)
    right = np.full(n, -1, dtype=np.int64)
    value = (grower.value if value is None else value)[order].astype(np.float64)
    lin = None
    if linear is not None:
        lin = LinearLeaves(*(np.asarray(getattr(linear, k))[order] for k in ("feature", "slope", "centre", "low", "high")))
    for old, i in new_id.items():
        if not is_leaf[old]:
            feature[i] = grower.feature[old]
            threshold[i] = grower.threshold[old]
            left[i] = new_id[int(grower.left[old])]
            right[i] = new_id[int(grower.right[old])]
    tree = RewardTree(names, feature, threshold, left, right, value, linear=lin)
    provenance: dict[int, LeafProvenance] = {}
    for old, i in new_id.items():
        if is_leaf[old]:
            c = grower.counts[:, old]
            idx = np.flatnonzero(c > 0)
            provenance[int(tree.leaf_id[i])] = LeafProvenance(
                traj=used_ids[idx].astype(np.int64), n_steps=c[idx].astype(np.int64),
                g=g[idx].astype(np.float64),
            )
    tree.provenance = provenance
    return tree
