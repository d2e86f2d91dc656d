"""The variance criterion (CART; the authors' earlier method and the paper's `tree (var)` baseline).

The split maximising the reduction of the squared error of the per-timestep targets y = g_i / T_i
around the leaf means, best-first over leaves; growth stops when no split reduces it (child means
differing by less than `min_diff` count as equal: rounding). The reduction is local to a leaf, so each
leaf is scanned once and its result kept until it is split. Ties (gains within a relative 1e-10) go to
the lowest node id, then feature, then threshold.
"""

from __future__ import annotations

import numpy as np

from jetx.trainer.reward.criteria.base import GrowerState
from jetx.trainer.reward.jit import cached_njit


class VarianceSplit:
    """The CART split search over a grower's leaves (a `SplitCriterion`).

    Args:
        min_diff: child means closer than this count as equal (no reduction).
        capacity: node slots of the grower.
    """

    name = "var"

    def __init__(self, min_diff: float, capacity: int) -> None:
        self.min_diff = float(min_diff)
        self.gain = np.full(capacity, np.nan)
        self.feat = np.full(capacity, -1, dtype=np.int64)
        self.pos = np.full(capacity, -1, dtype=np.int64)

    def best_split(self, grower: GrowerState) -> tuple[float, int, int, int] | None:
        """The best CART split over all leaves: (SSE reduction, node, feature, position), or None."""
        best: tuple[float, int, int, int] | None = None
        for node in grower.leaves:
            if np.isnan(self.gain[node]):
                st, en = int(grower.seg_start[node]), int(grower.seg_end[node])
                if en - st < 2:
                    gain, f, pos = 0.0, -1, -1
                else:
                    gain, f, pos = best_split_var(grower.Xt, grower.order, grower.y, st, en,
                                                  float(grower.node_sum[node]), self.min_diff)
                self.gain[node], self.feat[node], self.pos[node] = gain, f, pos
            clearly_better = best is None or self.gain[node] > best[0] * (1 + GAIN_REL_TIE)
            if self.pos[node] >= 0 and clearly_better:
                best = (float(self.gain[node]), node, int(self.feat[node]), int(self.pos[node]))
        return best

    def node_split(self, grower: GrowerState, node: int) -> None:
        """Nothing to drop: a split changes no other leaf's reduction, and new children start unscanned."""


GAIN_REL_TIE = 1e-10
_GAIN_REL = 1.0 + GAIN_REL_TIE


@cached_njit()
def best_split_var(
    Xt: np.ndarray,
    order: np.ndarray,
    y: np.ndarray,
    start: int,
    end: int,
    total: float,
    min_diff: float,
) -> tuple[float, int, int]:
    """Best CART split of one leaf: (largest SSE reduction, feature, position), or (0, -1, -1).

    The reduction of a split is nL nR / n (r_L - r_R)^2, which is exactly zero when the child means are
    equal; differences of child means below `min_diff` count as no reduction (rounding). Gains within
    a relative 1e-10 of each other are ties (the same partition reached through different features sums
    in a different order), which go to the lowest feature, then the lowest threshold.
    """
    n_feat = Xt.shape[0]
    n = end - start
    gains = np.zeros(n_feat)
    poss = np.full(n_feat, -1, dtype=np.int64)
    for f in range(n_feat):
        sum_left = 0.0
        bg = 0.0
        bp = -1
        for j in range(start, end - 1):
            s = order[f, j]
            sum_left += y[s]
            if Xt[f, s] < Xt[f, order[f, j + 1]]:
                nl = j - start + 1
                nr = n - nl
                d = sum_left / nl - (total - sum_left) / nr
                if abs(d) > min_diff:
                    gain = (nl * nr / n) * d * d
                    if gain > bg * _GAIN_REL:
                        bg = gain
                        bp = j
        gains[f] = bg
        poss[f] = bp
    best = 0.0
    bf = -1
    bpos = -1
    for f in range(n_feat):
        if poss[f] >= 0 and gains[f] > best * _GAIN_REL:
            best = gains[f]
            bf = f
            bpos = poss[f]
    return best, bf, bpos

