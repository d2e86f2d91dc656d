"""The Bradley-Terry cross-entropy pruning loss of the authors' variance baseline (`tree (var)`).

The authors' Table 1 variance trees grew on variance and pruned on the mean cross-entropy of
``sigmoid((G_a - G_b) / mean_T)`` against the labels p over all preferences (ties included), with
alpha 0.005 per leaf; mean_T, the mean length of the training trajectories, puts the tree's returns
(whose g have standard deviation mean_T) back on the scale of the Bradley-Terry logits.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jetx.trainer.reward.kernels import bt_mean_nll, bt_pair_nll, kernel_prefs, merge_deltas, merged_return


class CrossEntropyLoss:
    """Mean Bradley-Terry cross-entropy (nats) of the predicted returns (a `PruneLoss`).

    Args:
        ia, ib, p: all preferences (compact trajectory indices, P(a preferred to b)).
        scale: the logit of a preference is (G_a - G_b) / scale (the mean trajectory length).
    """

    name = "ce"

    def __init__(self, ia: np.ndarray, ib: np.ndarray, p: np.ndarray, scale: float) -> None:
        self.ia, self.ib, self.p = kernel_prefs(ia, ib, p)
        self.scale = float(scale)

    def loss(self, G: np.ndarray) -> float:
        """Mean cross-entropy of the returns G (0 without preferences)."""
        G = np.asarray(G, dtype=np.float64)
        return float(bt_mean_nll((G[self.ia] - G[self.ib]) / self.scale, self.p))

    def merge_losses(self, cands: np.ndarray, left: np.ndarray, right: np.ndarray, value: np.ndarray,
                     counts: np.ndarray, G: np.ndarray) -> np.ndarray:
        """The cross-entropy after each candidate merge (see `base.PruneLoss`)."""
        tree = (cands, left, right, value, counts, np.ascontiguousarray(G, dtype=np.float64))
        return merge_ce(tree, self.ia, self.ib, self.p, self.scale)


@njit(cache=True)
def merge_ce(tree: tuple[np.ndarray, ...], ia: np.ndarray, ib: np.ndarray, p: np.ndarray, scale: float) -> np.ndarray:
    """Mean cross-entropy after merging each candidate node's two leaf children into one leaf.

    `tree` = (cands, left, right, value, counts, G), the arguments of `merge_losses`. Merging u, v into
    their parent q changes G_i by counts[i, u] (r_q - r_u) + counts[i, v] (r_q - r_v).
    """
    cands, left, right, value, counts, G = tree
    out = np.zeros(cands.shape[0])
    k = ia.shape[0]
    for c in range(cands.shape[0]):
        u, v, du, dv = merge_deltas(cands[c], left, right, value)
        total = 0.0
        for j in range(k):
            ga = merged_return(G, counts, ia[j], u, v, du, dv)
            gb = merged_return(G, counts, ib[j], u, v, du, dv)
            total += bt_pair_nll((ga - gb) / scale, p[j])
        out[c] = total / max(k, 1)
    return out
