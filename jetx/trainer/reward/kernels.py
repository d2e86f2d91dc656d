"""Compiled inner loops shared by every reward-tree fit (used by `jetx.trainer.reward.fit`).

The criterion-specific kernels live with their criterion (`jetx.trainer.reward.criteria`); these are
the ones every fit runs: the Bradley-Terry loss (the numba twins of `jetx.trainer.reward.bradley_terry`'s
`pair_nll` and `mean_nll`) and return estimation, split thresholds and the partition of a leaf.

Tool choice: numba (`njit(cache=True)`), not torch. The hot loop of the 0-1 criterion is an incremental
sweep over the sorted timesteps of one leaf and one feature, with a branch-and-bound over windows of
thresholds: each step moves one timestep to the left child (one counter update), windows are classified
by interval arithmetic and mostly skipped, and only the few undecided preferences are evaluated per
threshold. That is branchy, loop-carried work on small arrays; as torch ops it would be thousands of
tiny dispatches per feature, while numba compiles it to plain machine code. `cache=True` keeps the JIT
cost (a few seconds) to the first run on a machine; later processes pay only numba's start-up (~0.7 s,
once per process).

Single-threaded on purpose: numba's `parallel=True` (OpenMP threads over the features of a leaf) made a
paper-scale 0-1 fit 13x slower in wall time (6-14 s against 0.45 s) on the 2 shared, oversubscribed
cores this project runs on, because every leaf's parallel region waits for a descheduled thread. Serial
features also share their bound (each feature's sweep is pruned by the best of the features before it),
which parallel features could not do deterministically.

Conventions (all arrays int64 / float64): Xt[f, s] is feature f of timestep s (feature-major); order[f, :]
a permutation of timesteps in which every leaf owns one contiguous segment, sorted by Xt[f] within it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jetx.trainer.reward.bradley_terry import pair_nll

# -------------------------------------------------------------------------------------------------
# the Bradley-Terry loss and return estimation
# -------------------------------------------------------------------------------------------------

bt_pair_nll = njit(inline="always", cache=True)(pair_nll)


@njit(cache=True, nogil=True)
def bt_mean_nll(d: np.ndarray, p: np.ndarray) -> float:
    """Mean `bt_pair_nll` of labels p at logits d, summed in order (0.0 without pairs): the numba twin of
    `bradley_terry.mean_nll`."""
    total = 0.0
    for k in range(d.shape[0]):
        total += bt_pair_nll(d[k], p[k])
    return total / max(d.shape[0], 1)


def kernel_prefs(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Preferences as the kernels take them: ends a, b as contiguous int64, labels p as contiguous float64."""
    return (np.ascontiguousarray(a, dtype=np.int64), np.ascontiguousarray(b, dtype=np.int64),
            np.ascontiguousarray(p, dtype=np.float64))


@njit(cache=True)
def bt_nll_adam(
    g: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    p: np.ndarray,
    lr: float,
    tol: float,
    max_iter: int,
) -> tuple[int, float, bool]:
    """Minimise the mean Bradley-Terry cross-entropy of sigmoid(g[a] - g[b]) against soft labels p.

    Full-batch Adam (torch's defaults: beta1 0.9, beta2 0.999, eps 1e-8), updating g in place. Stops when
    the loss changes by less than `tol` between successive steps, or after `max_iter` steps.

    Returns:
        (steps taken, final loss, converged).
    """
    n = g.shape[0]
    k = a.shape[0]
    m = np.zeros(n)
    v = np.zeros(n)
    grad = np.zeros(n)
    b1, b2, eps = 0.9, 0.999, 1e-8
    prev = np.inf
    loss = np.inf
    for it in range(1, max_iter + 1):
        grad[:] = 0.0
        loss = 0.0
        for j in range(k):
            d = g[a[j]] - g[b[j]]
            loss += bt_pair_nll(d, p[j])
            q = 1.0 / (1.0 + np.exp(-d))
            gr = (q - p[j]) / k
            grad[a[j]] += gr
            grad[b[j]] -= gr
        loss /= k
        if abs(prev - loss) < tol:
            return it, loss, True
        prev = loss
        c1 = 1.0 - b1**it
        c2 = 1.0 - b2**it
        for i in range(n):
            m[i] = b1 * m[i] + (1.0 - b1) * grad[i]
            v[i] = b2 * v[i] + (1.0 - b2) * grad[i] * grad[i]
            g[i] -= lr * (m[i] / c1) / (np.sqrt(v[i] / c2) + eps)
    return max_iter, loss, False


# -------------------------------------------------------------------------------------------------
# shared helpers
# -------------------------------------------------------------------------------------------------


@njit(cache=True)
def midpoint(lo: float, hi: float) -> float:
    """Threshold between adjacent distinct values lo < hi such that lo < t <= hi.

    The midpoint can round onto lo for adjacent floats; then hi itself separates them under `x < t`.
    """
    t = lo + 0.5 * (hi - lo)
    if not (lo < t and t <= hi):
        t = hi
    return t


@njit(inline="always", cache=True)
def merge_deltas(q: int, left: np.ndarray, right: np.ndarray, value: np.ndarray) -> tuple[int, int, float, float]:
    """Merging node q's two leaf children into q: (left child u, right child v, r_q - r_u, r_q - r_v)."""
    u = left[q]
    v = right[q]
    return u, v, value[q] - value[u], value[q] - value[v]


@njit(inline="always", cache=True)
def merged_return(G: np.ndarray, counts: np.ndarray, i: int, u: int, v: int, du: float, dv: float) -> float:
    """Trajectory i's return after a merge (`merge_deltas`): counts[i, node] is its timesteps in node."""
    return G[i] + counts[i, u] * du + counts[i, v] * dv


@njit(cache=True, nogil=True)
def partition_segment(
    Xt: np.ndarray, order: np.ndarray, start: int, end: int, feature: int, threshold: float
) -> int:
    """Stable-partition every feature row of segment [start, end) into `x[feature] < threshold` first.

    Keeps each half sorted by its row's feature, so the children of a split own contiguous sorted
    segments without re-sorting. Returns the number of timesteps that went left.
    """
    n_feat = order.shape[0]
    width = end - start
    buf = np.empty(width, dtype=np.int64)
    n_left = 0
    for f in range(n_feat):
        nl = 0
        nr = 0
        for j in range(start, end):
            s = order[f, j]
            if Xt[feature, s] < threshold:
                order[f, start + nl] = s
                nl += 1
            else:
                buf[nr] = s
                nr += 1
        for j in range(nr):
            order[f, start + nl + j] = buf[j]
        n_left = nl
    return n_left
