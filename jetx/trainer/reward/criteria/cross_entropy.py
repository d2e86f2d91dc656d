"""The Bradley-Terry cross-entropy pruning loss of the authors' variance baseline (`tree (var)`).

The authors' Table 1 variance trees grew on variance and pruned on the mean cross-entropy of
``sigmoid((G_a - G_b) / mean_T)`` against the labels p over all preferences (ties included), with
alpha 0.005 per leaf; mean_T, the mean length of the training trajectories, puts the tree's returns
(whose g have standard deviation mean_T) back on the scale of the Bradley-Terry logits.
"""

from __future__ import annotations

import numpy as np
from numba import njit


class CrossEntropyLoss:
    """Mean Bradley-Terry cross-entropy (nats) of the predicted returns (a `PruneLoss`).

    Args:
        ia, ib, p: all preferences (compact trajectory indices, P(a preferred to b)).
        scale: the logit of a preference is (G_a - G_b) / scale (the mean trajectory length).
    """

    name = "ce"

    def __init__(self, ia: np.ndarray, ib: np.ndarray, p: np.ndarray, scale: float) -> None:
        self.ia = np.ascontiguousarray(ia, dtype=np.int64)
        self.ib = np.ascontiguousarray(ib, dtype=np.int64)
        self.p = np.ascontiguousarray(p, dtype=np.float64)
        self.scale = float(scale)

    def loss(self, G: np.ndarray) -> float:
        """Mean cross-entropy of the returns G."""
        return float(mean_ce(np.ascontiguousarray(G, dtype=np.float64), self.ia, self.ib, self.p, self.scale))

    def merge_losses(self, cands: np.ndarray, left: np.ndarray, right: np.ndarray, value: np.ndarray,
                     counts: np.ndarray, G: np.ndarray) -> np.ndarray:
        """The cross-entropy after each candidate merge (see `base.PruneLoss`)."""
        return merge_ce(cands, left, right, value, counts, np.ascontiguousarray(G, dtype=np.float64),
                        self.ia, self.ib, self.p, self.scale)


@njit(cache=True)
def _softplus(x: float) -> float:
    return max(x, 0.0) + np.log1p(np.exp(-abs(x)))


@njit(cache=True)
def mean_ce(G: np.ndarray, ia: np.ndarray, ib: np.ndarray, p: np.ndarray, scale: float) -> float:
    """Mean cross-entropy of sigmoid((G[ia] - G[ib]) / scale) against p (0 without preferences)."""
    total = 0.0
    for j in range(ia.shape[0]):
        d = (G[ia[j]] - G[ib[j]]) / scale
        total += p[j] * _softplus(-d) + (1.0 - p[j]) * _softplus(d)
    return total / max(ia.shape[0], 1)


@njit(cache=True)
def merge_ce(
    cands: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    value: np.ndarray,
    counts: np.ndarray,
    G: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    p: np.ndarray,
    scale: float,
) -> np.ndarray:
    """Mean cross-entropy after merging each candidate node's two leaf children into one leaf.

    Merging u, v into their parent q changes G_i by counts[i, u] (r_q - r_u) + counts[i, v] (r_q - r_v).
    """
    out = np.zeros(cands.shape[0])
    k = ia.shape[0]
    for c in range(cands.shape[0]):
        q = cands[c]
        u = left[q]
        v = right[q]
        du = value[q] - value[u]
        dv = value[q] - value[v]
        total = 0.0
        for j in range(k):
            a = ia[j]
            b = ib[j]
            ga = G[a] + counts[a, u] * du + counts[a, v] * dv
            gb = G[b] + counts[b, u] * du + counts[b, v] * dv
            d = (ga - gb) / scale
            total += p[j] * _softplus(-d) + (1.0 - p[j]) * _softplus(d)
        out[c] = total / max(k, 1)
    return out
