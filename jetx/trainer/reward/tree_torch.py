"""Torch lookup of a reward tree: the planner's path, with the tree's tensors cached per device and dtype.

`jetx.trainer.reward.tree.RewardTree` answers numpy rows itself and hands torch tensors here. Two forms
give the same rewards: the level-by-level walk (`nodes`), and for batches that fit in memory the matrix
form (`predict_matrix`), which tests every split on every row at once and needs ~10 operations whatever
the depth.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# rows x internal nodes above which `predict` walks the tree level by level instead (memory)
MATRIX_LOOKUP_MAX = 1 << 22


class TorchLookup:
    """The torch side of one tree's lookup.

    Args:
        tree: the `RewardTree` (its node arrays, depth, leaf numbers, linear leaves and `path`).
    """

    def __init__(self, tree: Any) -> None:
        self.tree = tree
        self._cache: dict[tuple, tuple] = {}

    def arrays(self, device: Any, dtype: Any) -> tuple:
        """(split feature (0 at leaves), threshold, left, right, is-internal, value, leaf number) per node."""
        import torch

        key = (str(device), str(dtype))
        if key not in self._cache:
            feat_safe = np.where(self.tree.feature >= 0, self.tree.feature, 0)
            thr = np.where(self.tree.feature >= 0, self.tree.threshold, 0.0)
            self._cache[key] = (
                torch.as_tensor(feat_safe, device=device),
                torch.as_tensor(thr, dtype=dtype, device=device),
                torch.as_tensor(self.tree.left, device=device),
                torch.as_tensor(self.tree.right, device=device),
                torch.as_tensor(self.tree.feature >= 0, device=device),
                torch.as_tensor(self.tree.value, dtype=dtype, device=device),
                torch.as_tensor(self.tree.leaf_id, device=device),
            )
        return self._cache[key]

    def nodes(self, X: Any) -> Any:
        """Node id of the leaf each row of X [..., F] falls in, walking the tree level by level."""
        import torch

        feat, thr, left, right, internal, _, _ = self.arrays(X.device, X.dtype)
        flat = X.reshape(-1, X.shape[-1])
        node = torch.zeros(flat.shape[0], dtype=torch.int64, device=X.device)
        for _ in range(self.tree.depth):
            x = flat.gather(1, feat[node].unsqueeze(1)).squeeze(1)
            nxt = torch.where(x < thr[node], left[node], right[node])
            node = torch.where(internal[node], nxt, node)
        return node.reshape(X.shape[:-1])

    def path_arrays(self, device: Any, dtype: Any) -> tuple:
        """Tensors of the matrix form of the lookup (`predict_matrix`), cached per device and dtype.

        For the K internal nodes: split feature [K] and threshold [K] (in ``dtype``); the path matrix
        P [K, L] (+1 where leaf l's path goes left at the node, -1 where it goes right, 0 off its path),
        each leaf's number of left turns [L], the leaves' positions 0..L-1 and rewards [L] (``dtype``).
        """
        import torch

        key = ("path", str(device), str(dtype))
        if key not in self._cache:
            internal = np.flatnonzero(self.tree.feature >= 0)
            row = {int(node): k for k, node in enumerate(internal)}
            leaves = np.flatnonzero(self.tree.feature < 0)
            P = np.zeros((len(internal), len(leaves)), dtype=np.float32)
            for j, leaf in enumerate(leaves):
                nodes = self.tree.path(int(leaf))
                for parent, child in zip(nodes[:-1], nodes[1:]):
                    P[row[parent], j] = 1.0 if self.tree.left[parent] == child else -1.0
            self._cache[key] = (
                torch.as_tensor(self.tree.feature[internal], device=device),
                torch.as_tensor(self.tree.threshold[internal], dtype=dtype, device=device),
                torch.as_tensor(P, device=device),
                torch.as_tensor((P > 0).sum(0).astype(np.float32), device=device),
                torch.arange(len(leaves), dtype=torch.float32, device=device),
                torch.as_tensor(self.tree.value[leaves], dtype=dtype, device=device),
                self.linear_tensors(leaves, device, dtype),
            )
        return self._cache[key]

    def linear_tensors(self, nodes: np.ndarray, device: Any, dtype: Any) -> tuple | None:
        """(feature (safe), slope, centre, low, high) [len(nodes), K] of `nodes` as tensors; None without
        linear leaves."""
        import torch

        if not self.tree.has_linear_leaves:
            return None
        lin = self.tree.linear
        return (torch.as_tensor(np.maximum(lin.feature[nodes], 0), device=device),
                *(torch.as_tensor(arr[nodes], dtype=dtype, device=device)
                  for arr in (lin.slope, lin.centre, lin.low, lin.high)))

    def linear_terms(self, flat: Any, idx: Any, arrays: tuple) -> Any:
        """The slope terms of rows `flat` [n, F] in leaves `idx` [n] (positions into `arrays`)."""
        import torch

        feat, slope, centre, low, high = arrays
        x = flat.gather(1, feat[idx])  # [n, K]
        s = slope[idx]
        term = s * (torch.minimum(torch.maximum(x, low[idx]), high[idx]) - centre[idx])
        return torch.where(s != 0, term, torch.zeros_like(term)).sum(1)

    def predict_matrix(self, X: Any) -> Any:
        """Rewards of torch rows [..., F] -> [...] without a loop over tree levels (the planner's path).

        Every split is tested on every row at once, D = [x_f(k) < t_k] (NaN fails: goes right, as in
        the walk), and a row is in leaf l exactly when D @ P[:, l] equals the leaf's number of left turns
        (every left turn taken, no right turn violated): small integers, exact in float32. Exactly one
        leaf matches, so the matching leaf's position is one more matmul, and its reward one lookup.
        The same rewards as the level-by-level walk, in ~10 operations whatever the depth.
        """
        import torch

        feat, thr, P, n_left, pos, value, linear = self.path_arrays(X.device, X.dtype)
        flat = X.reshape(-1, X.shape[-1])
        if feat.shape[0] == 0:  # a single leaf
            leaf = torch.zeros(flat.shape[0], dtype=torch.int64, device=X.device)
        else:
            hit = (flat.index_select(1, feat) < thr).to(torch.float32) @ P == n_left  # [rows, L]
            leaf = (hit.to(torch.float32) @ pos).to(torch.int64)
        out = value[leaf]
        if linear is not None:
            out = out + self.linear_terms(flat, leaf, linear)
        return out.reshape(X.shape[:-1])

    def predict(self, X: Any) -> Any:
        """Rewards of torch rows [..., F] -> [...] in X's dtype and device."""
        tree = self.tree
        rows = X.numel() // max(X.shape[-1], 1)
        if rows * (tree.n_nodes + 1) <= MATRIX_LOOKUP_MAX:
            return self.predict_matrix(X)
        nodes = self.nodes(X)
        out = self.arrays(X.device, X.dtype)[5][nodes]
        if tree.has_linear_leaves:
            flat = X.reshape(-1, X.shape[-1])
            arrays = self.linear_tensors(np.arange(tree.n_nodes), X.device, X.dtype)
            out = out + self.linear_terms(flat, nodes.reshape(-1), arrays).reshape(nodes.shape)
        return out
