"""The Bradley-Terry criterion of jetx's recipe: growth that directly lowers the preference loss.

The paper's induction fits leaf rewards by credit assignment from return estimates (the mean of g_i / T_i)
and grows on the 0-1 loss of those. jetx's recipe instead treats the tree as a model of the preferences
themselves: every trajectory's return is ``G_i = sum_l (c_il a_l + s_il b_l)`` with c_il its timesteps in
leaf l and s_il the sum of a standardised feature z_f(l) over them, so a leaf's reward is ``a_l`` or
``a_l + b_l z_f(l)`` (linear in one feature), and all leaf parameters minimise the mean Bradley-Terry
cross-entropy of sigmoid(G_a - G_b) against the labels plus ``ridge * |theta|^2`` (Newton's method; the
loss is convex, and the ridge makes the optimum unique even on separable labels).

Growth is greedy over two kinds of move, each adding one parameter:

* **split** a leaf at a threshold (the left part gets its own intercept);
* **slope**: make a constant leaf linear in one feature.

Each leaf's best threshold (every feature, every midpoint between distinct values, both children at
least `min_steps` timesteps) is found by the score statistic of a left-side offset,
``(sum_k w_k d_k)^2 / (sum_k h_k d_k^2 + lam)`` with w = sigmoid - p, h = sigmoid (1 - sigmoid) and d_k the
difference of the two trajectories' left-side counts: one sorted sweep per feature, each timestep moved
left updating only the preferences of its trajectory. Each leaf's best slope feature is found by the
same statistic on the feature sums. The candidates (one split and one slope per leaf) are then compared
by their exact cross-entropy decrease (a one-parameter Newton fit each), the best one is made and all
parameters are refitted. How many moves to keep is the recipe's business (cross-validated in
`jetx.trainer.reward.fit`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from jetx.trainer.reward.bradley_terry import incidence
from jetx.trainer.reward.criteria.base import GrowerState
from jetx.trainer.reward.kernels import bt_mean_nll, bt_pair_nll, kernel_prefs

NEWTON_TOL = 1e-9
NEWTON_MAX_ITER = 50
GAIN_ITER = 8


class BradleyTerryGrowth:
    """Leaf parameters of a growing tree and the moves that most lower their Bradley-Terry loss.

    A `SplitCriterion` for `fit.TreeGrower` (its `best_split` proposes the best split alone), plus
    `best_slope` and `add_slope` for the second kind of move. Parameters live per growth-time node id.

    Args:
        Z: [n, F] standardised features of the grower's timesteps (columns of zero spread are never sloped).
        ia, ib, p: all preferences (compact trajectory indices, P(a preferred to b)).
        n_traj: N.
        capacity: node slots of the grower.
        ridge: L2 penalty on the parameters, added to the mean cross-entropy.
        lam: regulariser of the score statistic's denominator.
        min_steps: fewest timesteps either child of a split may hold.
        slopes: whether slope moves are allowed.
    """

    name = "bt"

    def __init__(self, Z: np.ndarray, ia: np.ndarray, ib: np.ndarray, p: np.ndarray, n_traj: int,
                 capacity: int, ridge: float, lam: float, min_steps: int, max_slopes: int = 1) -> None:
        self.Z = np.ascontiguousarray(Z, dtype=np.float64)
        self.ia, self.ib, self.p = kernel_prefs(ia, ib, p)
        self.n_traj = int(n_traj)
        self.ridge, self.lam, self.min_steps = float(ridge), float(lam), int(min_steps)
        self.max_slopes = int(max_slopes)
        self.slopable = np.std(self.Z, axis=0) > 0 if len(self.Z) else np.zeros(self.Z.shape[1], dtype=bool)
        self.tp_ptr, self.tp_idx = incidence(self.ia, self.ib, self.n_traj)
        k_s = max(self.max_slopes, 1)
        self.a = np.zeros(capacity)                         # intercept of each node's reward
        self.b = np.zeros((capacity, k_s))                  # slopes on z[:, f[node, j]]
        self.f = np.full((capacity, k_s), -1, dtype=np.int64)  # slope features (-1: free slot)
        self.S = np.zeros((self.n_traj, capacity, k_s))     # per trajectory: sums of z[:, f[node, j]] in node
        self.G = np.zeros(self.n_traj)

    # -- the model --------------------------------------------------------------------------------------

    def loss(self, G: np.ndarray | None = None) -> float:
        """Penalised mean cross-entropy at returns G (default: the current ones)."""
        G = self.G if G is None else G
        theta = self._theta_of(self._leaves)
        return float(bt_mean_nll(G[self.ia] - G[self.ib], self.p)) + self.ridge * float(theta @ theta)

    def _theta_of(self, leaves: np.ndarray) -> np.ndarray:
        on = self.f[leaves] >= 0
        return np.concatenate([self.a[leaves], self.b[leaves][on]])

    def step_rewards(self, grower: GrowerState, node_of_step: np.ndarray) -> np.ndarray:
        """Reward of each of the grower's timesteps, given the leaf node of each."""
        out = self.a[node_of_step].copy()
        rows = np.arange(len(node_of_step))
        for j in range(self.f.shape[1]):
            f = self.f[node_of_step, j]
            out += np.where(f >= 0, self.b[node_of_step, j] * self.Z[rows, np.maximum(f, 0)], 0.0)
        return out

    def refit(self, grower: GrowerState) -> None:
        """All leaf parameters by Newton's method from the current ones (warm start)."""
        leaves = np.asarray(grower.leaves, dtype=np.int64)
        self._leaves = leaves
        on = self.f[leaves] >= 0
        M = np.concatenate([grower.counts[:, leaves].astype(np.float64), self.S[:, leaves][:, on]], axis=1)
        D = np.ascontiguousarray(M[self.ia] - M[self.ib])
        theta = newton_bt(D, self.p, self._theta_of(leaves), self.ridge, NEWTON_TOL, NEWTON_MAX_ITER)
        self.a[leaves] = theta[: len(leaves)]
        b = self.b[leaves]
        b[on] = theta[len(leaves):]
        self.b[leaves] = b
        self.G = M @ theta

    def start(self, grower: GrowerState) -> None:
        """Fit the root's intercept (call once, before growing)."""
        self.refit(grower)

    # -- moves -----------------------------------------------------------------------------------------

    def _weights(self) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """(logits d, the score statistic's preferences: ends, weights w and h, and their incidence)."""
        d = self.G[self.ia] - self.G[self.ib]
        q = 0.5 * (1.0 + np.tanh(0.5 * d))
        return d, (self.ia, self.ib, q - self.p, q * (1.0 - q), self.tp_ptr, self.tp_idx)

    def best_split(self, grower: GrowerState, leaves: list[int] | None = None) -> tuple[float, int, int, int] | None:
        """The split with the largest exact loss decrease: (decrease, node, feature, position), or None.

        `leaves`: the leaves that may be split (default: all), e.g. those a term budget can still afford.
        """
        if len(grower.leaves) >= grower.capacity // 2 + 1:
            return None
        leaves = np.asarray(grower.leaves if leaves is None else leaves, dtype=np.int64)
        if len(leaves) == 0:
            return None
        d0, prefs = self._weights()
        gain, feat, pos = split_scores(grower.Xt, grower.order, grower.step_traj, leaves, grower.seg_start,
                                       grower.seg_end, prefs, self.lam, self.min_steps)
        best: tuple[float, int, int, int] | None = None
        for q in np.flatnonzero(feat >= 0):
            node = int(leaves[q])
            steps = grower.order[feat[q], grower.seg_start[node]: pos[q] + 1]
            cl = np.bincount(grower.step_traj[steps], minlength=self.n_traj).astype(np.float64)
            dec = exact_gain(d0, cl[self.ia] - cl[self.ib], self.p, self.ridge, GAIN_ITER)
            if dec > 0 and (best is None or dec > best[0]):
                best = (float(dec), node, int(feat[q]), int(pos[q]))
        return best

    def best_slope(self, grower: GrowerState) -> tuple[float, int, int] | None:
        """The slope move with the largest exact loss decrease: (decrease, node, feature), or None."""
        if self.max_slopes < 1:
            return None
        leaves = np.asarray([n for n in grower.leaves if np.any(self.f[n] < 0)], dtype=np.int64)
        if len(leaves) == 0:
            return None
        d0, prefs = self._weights()
        best: tuple[float, int, int] | None = None
        for node in leaves:
            steps = grower.order[0, grower.seg_start[node]: grower.seg_end[node]]
            allowed = self.slopable.copy()
            allowed[self.f[node][self.f[node] >= 0]] = False
            feat = slope_score(self.Z, steps, grower.step_traj, prefs, self.lam, allowed)
            if feat < 0:
                continue
            s = np.bincount(grower.step_traj[steps], weights=self.Z[steps, feat], minlength=self.n_traj)
            dec = exact_gain(d0, s[self.ia] - s[self.ib], self.p, self.ridge, GAIN_ITER)
            if dec > 0 and (best is None or dec > best[0]):
                best = (float(dec), int(node), int(feat))
        return best

    def n_slopes(self, node: int) -> int:
        """Linear terms of node `node`'s reward."""
        return int(np.count_nonzero(self.f[node] >= 0))

    def swap_slopes(self, grower: GrowerState) -> int:
        """Replace slope features of full leaves by better ones while that lowers the loss; the swaps made.

        Greedy growth picks a leaf's slopes one at a time and a split hands them on to both children, so
        with few slopes per leaf an early pick (a good first proxy) can hold a slot that another feature
        fills better once the rest are in. For each slope of each leaf holding `max_slopes` of them: drop
        it, refit, take the best other feature by the score statistic, refit, and keep the swap only if
        the penalised loss went down (otherwise everything is put back). Terms stay the same.
        """
        swaps = 0
        for node in list(grower.leaves):
            if self.n_slopes(node) < self.max_slopes:
                continue
            for j in np.flatnonzero(self.f[node] >= 0):
                before = self.loss()
                saved = {k: getattr(self, k).copy() for k in ("a", "b", "f", "S", "G")}
                dropped = int(self.f[node, j])
                self.f[node, j], self.b[node, j], self.S[:, node, j] = -1, 0.0, 0.0
                self.refit(grower)
                _, prefs = self._weights()
                steps = grower.order[0, grower.seg_start[node]: grower.seg_end[node]]
                allowed = self.slopable.copy()
                allowed[self.f[node][self.f[node] >= 0]] = False
                allowed[dropped] = False
                feat = slope_score(self.Z, steps, grower.step_traj, prefs, self.lam, allowed)
                if feat >= 0:
                    self.add_slope(grower, node, int(feat))
                    if self.loss() < before - NEWTON_TOL:
                        swaps += 1
                        continue
                for k, v in saved.items():  # the state before the trial, refit included
                    setattr(self, k, v)
        return swaps

    def add_slope(self, grower: GrowerState, node: int, feature: int) -> None:
        """Add `feature` to the linear terms of leaf `node` (slope 0 to start) and refit."""
        j = int(np.flatnonzero(self.f[node] < 0)[0])
        self.f[node, j] = feature
        self.b[node, j] = 0.0
        self._fill_sums(grower, node)
        self.refit(grower)

    def node_split(self, grower: GrowerState, node: int) -> None:
        """The children of a split leaf start with its reward function; then everything is refitted."""
        for child in (grower.left[node], grower.right[node]):
            self.a[child], self.b[child], self.f[child] = self.a[node], self.b[node], self.f[node]
            self._fill_sums(grower, child)
        self.f[node] = -1
        self.b[node] = 0.0
        self.refit(grower)

    def _fill_sums(self, grower: GrowerState, node: int) -> None:
        steps = grower.order[0, grower.seg_start[node]: grower.seg_end[node]]
        for j in np.flatnonzero(self.f[node] >= 0):
            self.S[:, node, j] = np.bincount(grower.step_traj[steps], weights=self.Z[steps, self.f[node, j]],
                                             minlength=self.n_traj)


# -------------------------------------------------------------------------------------------------
# kernels
# -------------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def newton_bt(D: np.ndarray, p: np.ndarray, theta0: np.ndarray, ridge: float, tol: float, max_iter: int) -> np.ndarray:
    """argmin_theta mean CE(sigmoid(D theta), p) + ridge |theta|^2 by Newton's method with step halving."""
    k, m = D.shape
    theta = theta0.copy()
    d = D @ theta
    cur = bt_mean_nll(d, p) + ridge * np.dot(theta, theta)
    for _ in range(max_iter):
        q = 0.5 * (1.0 + np.tanh(0.5 * d))
        grad = D.T @ (q - p) / k + 2.0 * ridge * theta
        Dw = D * (q * (1.0 - q)).reshape(-1, 1)
        H = D.T @ Dw / k + 2.0 * ridge * np.eye(m)
        step = np.linalg.solve(H, grad)
        t = 1.0
        while True:
            cand = theta - t * step
            dc = D @ cand
            val = bt_mean_nll(dc, p) + ridge * np.dot(cand, cand)
            if val <= cur or t < 1e-6:
                break
            t *= 0.5
        theta, d, improved = cand, dc, cur - val
        cur = val
        if np.max(np.abs(t * step)) < tol or improved < 1e-15:
            break
    return theta


@njit(cache=True, nogil=True)
def exact_gain(d0: np.ndarray, dv: np.ndarray, p: np.ndarray, ridge: float, iters: int) -> float:
    """Decrease of mean CE + ridge t^2 when one new parameter t with pref design dv is fitted (others fixed).

    Only the preferences with dv != 0 change, so only they are visited (a leaf's move touches the few
    preferences of the trajectories that visit it); the mean is still over all of them.
    """
    k = d0.shape[0]
    nz = np.flatnonzero(dv)
    t = 0.0
    for _ in range(iters):
        g = 0.0
        hh = 0.0
        for j in nz:
            q = 0.5 * (1.0 + np.tanh(0.5 * (d0[j] + t * dv[j])))
            g += (q - p[j]) * dv[j]
            hh += q * (1.0 - q) * dv[j] * dv[j]
        g = g / k + 2.0 * ridge * t
        hh = hh / k + 2.0 * ridge
        t -= g / hh
    dec = 0.0
    for j in nz:
        dec += bt_pair_nll(d0[j], p[j]) - bt_pair_nll(d0[j] + t * dv[j], p[j])
    return dec / max(k, 1) - ridge * t * t


@njit(cache=True, nogil=True)
def split_scores(
    Xt: np.ndarray,
    order: np.ndarray,
    step_traj: np.ndarray,
    leaves: np.ndarray,
    seg_start: np.ndarray,
    seg_end: np.ndarray,
    prefs: tuple[np.ndarray, ...],
    lam: float,
    min_steps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per leaf, the threshold with the largest left-offset score: (score, feature, position) arrays.

    With cL_i the left-side timesteps of trajectory i, the score's numerator is sum_k w_k (cL_a - cL_b)
    = sum_i u_i cL_i (u_i: trajectory i's summed signed w) and its denominator sum_k h_k (cL_a - cL_b)^2
    = sum_i H_i cL_i^2 - 2 sum_k h_k cL_a cL_b (H_i: its summed h). Moving one timestep of i left
    therefore costs O(1) plus one term per preference whose both trajectories visit the leaf.
    Feature -1 when a leaf has no admissible threshold. Ties go to the lowest feature, then position.
    `prefs` = (pa, pb, w, h, tp_ptr, tp_idx): the preferences' ends, their weights and `incidence`.
    """
    pa, pb, w, h, tp_ptr, tp_idx = prefs
    n_traj = tp_ptr.shape[0] - 1
    n_feat = Xt.shape[0]
    n_leaves = leaves.shape[0]
    best = np.zeros(n_leaves)
    bfeat = np.full(n_leaves, -1, dtype=np.int64)
    bpos = np.full(n_leaves, -1, dtype=np.int64)
    u = np.zeros(n_traj)
    H = np.zeros(n_traj)
    for k in range(pa.shape[0]):
        u[pa[k]] += w[k]
        u[pb[k]] -= w[k]
        H[pa[k]] += h[k]
        H[pb[k]] += h[k]
    cl = np.zeros(n_traj)
    slot = np.full(n_traj, -1, dtype=np.int64)
    trajs = np.empty(n_traj, dtype=np.int64)
    # per leaf: the preferences with both trajectories in it, listed per trajectory (CSR by slot)
    start = np.zeros(n_traj + 1, dtype=np.int64)
    in_h = np.empty(tp_idx.shape[0])
    in_other = np.empty(tp_idx.shape[0], dtype=np.int64)
    for q in range(n_leaves):
        node = leaves[q]
        st = seg_start[node]
        en = seg_end[node]
        n = en - st
        if n < 2 * min_steps:
            continue
        n_tr = 0
        for j in range(st, en):
            i = step_traj[order[0, j]]
            if slot[i] < 0:
                slot[i] = n_tr
                trajs[n_tr] = i
                n_tr += 1
        pos = 0
        for t in range(n_tr):
            i = trajs[t]
            start[t] = pos
            for e in range(tp_ptr[i], tp_ptr[i + 1]):
                k = tp_idx[e]
                other = pb[k] if pa[k] == i else pa[k]
                if slot[other] >= 0:
                    in_h[pos] = h[k]
                    in_other[pos] = other
                    pos += 1
        start[n_tr] = pos
        for f in range(n_feat):
            num = 0.0
            den = 0.0
            for j in range(st, en - 1):
                s = order[f, j]
                i = step_traj[s]
                c = cl[i]
                num += u[i]
                den += H[i] * (2.0 * c + 1.0)
                t = slot[i]
                for e in range(start[t], start[t + 1]):
                    den -= 2.0 * in_h[e] * cl[in_other[e]]
                cl[i] = c + 1.0
                n_left = j - st + 1
                if n_left >= min_steps and n - n_left >= min_steps and Xt[f, s] < Xt[f, order[f, j + 1]]:
                    score = num * num / (max(den, 0.0) + lam)
                    if score > best[q]:
                        best[q] = score
                        bfeat[q] = f
                        bpos[q] = j
            for t in range(n_tr):
                cl[trajs[t]] = 0.0
        for t in range(n_tr):
            slot[trajs[t]] = -1
    return best, bfeat, bpos


@njit(cache=True, nogil=True)
def slope_score(
    Z: np.ndarray,
    steps: np.ndarray,
    step_traj: np.ndarray,
    prefs: tuple[np.ndarray, ...],
    lam: float,
    slopable: np.ndarray,
) -> int:
    """The feature whose slope in the leaf holding `steps` has the largest score (-1 if none); `prefs` as
    for `split_scores`."""
    pa, pb, w, h, tp_ptr, tp_idx = prefs
    n_traj = tp_ptr.shape[0] - 1
    n_feat = Z.shape[1]
    sums = np.zeros((n_traj, n_feat))
    seen = np.zeros(n_traj, dtype=np.bool_)
    mark = np.zeros(pa.shape[0], dtype=np.bool_)
    trajs = np.empty(steps.shape[0], dtype=np.int64)
    n_tr = 0
    for s in steps:
        i = step_traj[s]
        if not seen[i]:
            seen[i] = True
            trajs[n_tr] = i
            n_tr += 1
        for f in range(n_feat):
            sums[i, f] += Z[s, f]
    num = np.zeros(n_feat)
    den = np.zeros(n_feat)
    for q in range(n_tr):
        i = trajs[q]
        for e in range(tp_ptr[i], tp_ptr[i + 1]):
            k = tp_idx[e]
            if mark[k]:
                continue
            mark[k] = True
            for f in range(n_feat):
                dv = sums[pa[k], f] - sums[pb[k], f]
                num[f] += w[k] * dv
                den[f] += h[k] * dv * dv
    best = 0.0
    bf = -1
    for f in range(n_feat):
        if slopable[f]:
            score = num[f] * num[f] / (den[f] + lam)
            if score > best:
                best = score
                bf = f
    return bf
