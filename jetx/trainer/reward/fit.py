"""Reward-tree induction from pairwise preferences: the paper's four stages, exact and fast.

Paper section "Interpretable Reward Learning with Trees" (Bewley et al.):

1. **Return estimation** (eq. proxy_loss_trajectory_level): g = argmin of the Bradley-Terry negative
   log-likelihood over the preferences, with soft labels p = P(a preferred to b) (0.5 is a tie). As in
   the authors' code the loss is the *mean* cross-entropy, minimised by full-batch Adam (lr 0.1) from a
   seeded standard-normal start until it changes by < 1e-5 between steps; `max_iter` (default 100 000)
   caps it with a warning. g is then post-normalised to a common sign and a standard deviation equal to
   the mean trajectory length: ``(g - min g) / std g * mean_T`` (all returns >= 0, the default) or
   ``(g - max g) / std g * mean_T`` (all <= 0, ``return_sign="negative"``, what the authors used for tasks
   whose rewards are all negative, such as Land). std is the population std (ddof 0); mean_T is over the
   trajectories used. Trajectories in no preference have no g: they are left out of the fit and listed
   in ``fit_info["unused_traj"]``.
2. **Leaf rewards** (eq. reward_prediction): a leaf's reward is the mean over its timesteps of
   g_i / T_i, i.e. the time-weighted average of the g of the trajectories visiting it.
3. **Growth**: greedily add the split (leaf, feature, threshold) minimising the 0-1 loss of the enlarged
   tree over all preferences (eq. split_criterion), or, for the baseline ``split="var"``, maximising the
   CART variance reduction of the per-timestep targets g_i / T_i (best-first over leaves). Candidates are
   every midpoint between adjacent distinct values of each feature within the leaf; ``x < t`` goes
   left. 0-1 growth stops when no split lowers the 0-1 loss, var growth when no split lowers the
   variance; both stop at ``max_leaves``.
4. **Pruning**: the nested subtree sequence obtained by repeatedly merging the sibling leaf pair whose
   merge gives the lowest 0-1 loss (ties: the most recently grown split), back to the root; the subtree
   minimising ``loss + alpha * leaves`` is kept (ties to the smaller tree). Used for both criteria.

**0-1 loss** here is the fraction of strict preferences (p != 0.5) whose direction the tree gets wrong;
equal predicted returns count as wrong, and ties inform return estimation only. The default
alpha = 2.5e-3 on this fractional scale equals the paper's 5e-3 on the [0, 2] scale of its code. Returns
are "equal" when they differ by at most ``1e-9 * max_i T_i * max_s |g_s / T_s|`` (a bound on any
predicted return), so that sums that are equal up to rounding compare the same whichever order they
were added in; the fast search and a from-scratch evaluation therefore agree exactly.

**Speed** (why this is ~100x faster than the authors' code while exact): splitting leaf l at threshold c
changes only the returns of trajectories visiting l, and each such return is linear in the trajectory's
timestep counts on the two sides (``G_i' = base_i + c_i r_R + cL_i (r_L - r_R)``). So for each feature the
leaf's timesteps are swept once in sorted order (kept sorted per leaf by stable partitioning, never
re-sorted), updating the two child rewards by running sums and the margin coefficients of only the
preferences that touch the moved timestep's trajectory; at each distinct threshold one SIMD pass over the
preferences touching the leaf counts the wrong ones. A leaf's best split is cached until a split changes
a return that one of its touching preferences depends on, and leaves whose untouchable wrong count
already rules them out are skipped (exact branch-and-bound). The kernels are numba
(`jetx.trainer.reward.kernels`, which explains the choice over torch).

Disconnected preference graphs fit with a warning (returns of different components are not comparable).
"""

from __future__ import annotations

import time
import warnings
from typing import Any, Sequence

import numpy as np

from jetx.errors import JetxError
from jetx.limits import MAX_LEAVES
from jetx.trainer.reward import kernels as K
from jetx.trainer.reward.tree import LeafProvenance, RewardTree

SPLITS = ("0-1", "var")
RETURN_LR = 0.1
RETURN_TOL = 1e-5
RETURN_MAX_ITER = 100_000
_EQ_REL_TOL = 1e-9
_BIG = np.iinfo(np.int64).max
_fits_in_process = 0  # the first fit of a process also pays numba's start-up (~0.7 s, cache loading)


class TreeFitWarning(UserWarning):
    """A fit that completed but whose result deserves a look (disconnected graph, capped optimiser...)."""


# -------------------------------------------------------------------------------------------------
# input checking
# -------------------------------------------------------------------------------------------------


def _check_inputs(
    X: Any, traj: Any, a: Any, b: Any, p: Any, feature_names: Sequence[str] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Validate the arrays of the trajectory-data contract; JetxError naming the first problem."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise JetxError(f"features must be a non-empty 2-D array [steps, features], got shape {X.shape}")
    bad = ~np.isfinite(X)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise JetxError(f"feature row {r}, column {c}: value {X[r, c]} is not finite")
    traj = np.asarray(traj)
    if traj.shape != (X.shape[0],):
        raise JetxError(f"traj must have one id per feature row ({X.shape[0]}), got shape {traj.shape}")
    if not np.issubdtype(traj.dtype, np.integer):
        raise JetxError("traj ids must be integers")
    traj = traj.astype(np.int64)
    # rows of one trajectory must be contiguous: each id starts exactly one run
    starts = np.flatnonzero(np.r_[True, traj[1:] != traj[:-1]])
    run_ids = traj[starts]
    if len(np.unique(run_ids)) != len(run_ids):
        uniq, first = np.unique(run_ids, return_index=True)
        dup = run_ids[np.setdiff1d(np.arange(len(run_ids)), first)[0]]
        raise JetxError(f"rows of trajectory {dup} are not contiguous")
    a = np.asarray(a)
    b = np.asarray(b)
    p = np.asarray(p, dtype=np.float64)
    if not (a.shape == b.shape == p.shape) or a.ndim != 1:
        raise JetxError(f"preference arrays a, b, p must be 1-D of equal length, got {a.shape}, {b.shape}, "
                        f"{p.shape}")
    if a.shape[0] == 0:
        raise JetxError("there are no preferences to learn from")
    if not (np.issubdtype(a.dtype, np.integer) and np.issubdtype(b.dtype, np.integer)):
        raise JetxError("preference trajectory ids a, b must be integers")
    a = a.astype(np.int64)
    b = b.astype(np.int64)
    known = np.unique(traj)
    for name, ids in (("a", a), ("b", b)):
        unknown = ~np.isin(ids, known)
        if unknown.any():
            k = int(np.flatnonzero(unknown)[0])
            raise JetxError(f"preference {k}: {name} = {ids[k]} is not a known trajectory id")
    same = np.flatnonzero(a == b)
    if len(same):
        raise JetxError(f"preference {same[0]}: compares trajectory {a[same[0]]} with itself")
    badp = np.flatnonzero(~(np.isfinite(p) & (p >= 0.0) & (p <= 1.0)))
    if len(badp):
        raise JetxError(f"preference {badp[0]}: p = {p[badp[0]]} is outside [0, 1]")
    if feature_names is None:
        names = [f"x{j}" for j in range(X.shape[1])]
    else:
        names = [str(n) for n in feature_names]
        if len(names) != X.shape[1]:
            raise JetxError(f"{len(names)} feature names for {X.shape[1]} feature columns")
        if len(set(names)) != len(names):
            raise JetxError("feature names must be distinct")
    return X, traj, a, b, p, names


def _components(n: int, a: np.ndarray, b: np.ndarray) -> int:
    """Number of connected components of the undirected preference graph on n nodes."""
    parent = np.arange(n)

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for u, v in zip(a.tolist(), b.tolist()):
        ru, rv = find(u), find(v)
        if ru != rv:
            parent[max(ru, rv)] = min(ru, rv)
    return len({find(i) for i in range(n)})


# -------------------------------------------------------------------------------------------------
# stage 1: return estimation
# -------------------------------------------------------------------------------------------------


def estimate_returns(
    n_traj: int,
    a: np.ndarray,
    b: np.ndarray,
    p: np.ndarray,
    lengths: np.ndarray,
    rng: np.random.Generator,
    return_sign: str = "positive",
    max_iter: int = RETURN_MAX_ITER,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Bradley-Terry return estimates g for trajectories 0..n_traj-1, post-normalised.

    Args:
        n_traj: number of trajectories (all of them appear in some preference).
        a, b, p: preferences as compact trajectory indices and P(a preferred to b).
        lengths: T_i of each trajectory.
        rng: source of the standard-normal initial g.
        return_sign: "positive" (g - min g) or "negative" (g - max g) for the common sign.
        max_iter: Adam step cap; reaching it warns.

    Returns:
        (g, info) with info = {iterations, converged, nll, sign}.
    """
    if return_sign not in ("positive", "negative"):
        raise JetxError(f"return_sign must be 'positive' or 'negative', got {return_sign!r}")
    g = rng.standard_normal(n_traj)
    steps, nll, converged = K.bt_nll_adam(
        g, a.astype(np.int64), b.astype(np.int64), p.astype(np.float64), RETURN_LR, RETURN_TOL, int(max_iter)
    )
    info: dict[str, Any] = {"iterations": int(steps), "converged": bool(converged), "nll": float(nll),
                            "sign": return_sign}
    std = float(np.std(g))
    if std > 0.0:
        shift = g.min() if return_sign == "positive" else g.max()
        g = (g - shift) / std * float(np.mean(lengths))
    else:
        g = np.zeros_like(g)
    return g, info


# -------------------------------------------------------------------------------------------------
# stages 3 and 4: growth and pruning on a partition of the timesteps
# -------------------------------------------------------------------------------------------------


class TreeGrower:
    """A growing tree over a fixed training set, with the exact fast split searches.

    Attributes (growth-time node ids; node 0 is the root):
        feature, threshold, left, right, parent: node arrays (leaves: feature -1).
        node_sum, node_n: sum of targets y and number of timesteps under each node; value = sum / n.
        counts: [N, nodes] timesteps of each trajectory under each node.
        G: current predicted return of each trajectory; wrong: current wrong strict preferences.

    Args:
        X: [n, F] features of the training timesteps.
        step_traj: [n] compact trajectory index 0..N-1 of each timestep.
        y: [n] per-timestep targets g_i / T_i.
        n_traj: N.
        pa, pb, sgn: strict preferences (compact indices; sgn +1 when pa is preferred).
        tol: equality tolerance on returns (see the module docstring).
        max_leaves: leaf limit, fixes the node capacity.
        window, leaf_window: sizes of the top and the smallest interval-pruning windows of the 0-1
            sweep (any values >= 1 give the same result; they only change the speed).
    """

    def __init__(
        self,
        X: np.ndarray,
        step_traj: np.ndarray,
        y: np.ndarray,
        n_traj: int,
        pa: np.ndarray,
        pb: np.ndarray,
        sgn: np.ndarray,
        tol: float,
        max_leaves: int,
        window: int = 128,
        leaf_window: int = 2,
    ) -> None:
        self.Xt = np.ascontiguousarray(np.asarray(X, dtype=np.float64).T)
        self.n_feat, self.n = self.Xt.shape
        self.order = np.ascontiguousarray(np.argsort(self.Xt, axis=1, kind="stable").astype(np.int64))
        self.step_traj = np.ascontiguousarray(step_traj, dtype=np.int64)
        self.y = np.ascontiguousarray(y, dtype=np.float64)
        self.n_traj = int(n_traj)
        self.pa = np.ascontiguousarray(pa, dtype=np.int64)
        self.pb = np.ascontiguousarray(pb, dtype=np.int64)
        self.sgn = np.ascontiguousarray(sgn, dtype=np.float64)
        self.tol = float(tol)
        # clearance for the sweep's interval pruning: >> rounding (1e-16 relative), << tol
        self.margin = float(tol) * 1e-3
        self.window = int(window)
        self.leaf_window = int(leaf_window)
        # thresholds, thresholds evaluated, undecided preference evaluations, classifications
        self.sweep_stats = np.zeros(4)
        self.max_leaves = int(max_leaves)
        cap = 2 * self.max_leaves - 1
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
        # per-trajectory CSR of strict preferences, for the sweeps and for cache invalidation
        k = self.pa.shape[0]
        ends = np.concatenate([self.pa, self.pb])
        prefs = np.concatenate([np.arange(k), np.arange(k)])
        srt = np.argsort(ends, kind="stable")
        self.tp_idx = np.ascontiguousarray(prefs[srt], dtype=np.int64)
        self.tp_ptr = np.zeros(self.n_traj + 1, dtype=np.int64)
        np.cumsum(np.bincount(ends, minlength=self.n_traj), out=self.tp_ptr[1:])
        self.cache_valid = np.zeros(cap, dtype=np.bool_)
        self.cache_exact = np.zeros(cap, dtype=np.bool_)
        self.cache_best = np.full(cap, _BIG, dtype=np.int64)
        self.cache_feat = np.full(cap, -1, dtype=np.int64)
        self.cache_pos = np.full(cap, -1, dtype=np.int64)
        self.var_gain = np.full(cap, np.nan)
        self.var_feat = np.full(cap, -1, dtype=np.int64)
        self.var_pos = np.full(cap, -1, dtype=np.int64)
        self.ymax = float(np.max(np.abs(self.y))) if self.n else 0.0
        self._refresh_returns()

    # -- state ---------------------------------------------------------------------------------------

    @property
    def value(self) -> np.ndarray:
        """Reward of every node (mean target of its timesteps)."""
        n = self.node_n[: self.n_nodes]
        return self.node_sum[: self.n_nodes] / np.maximum(n, 1)

    def _refresh_returns(self) -> None:
        """Recompute G and the wrong count from scratch (the reference the fast search must match)."""
        value = self.value
        self.G = np.bincount(self.step_traj, weights=value[self.leaf_of_step], minlength=self.n_traj)
        self.wrong = int(K.count_wrong(self.G, self.pa, self.pb, self.sgn, self.tol))

    def threshold_at(self, node: int, feature: int, pos: int) -> float:
        """Threshold of sweep position `pos` of `feature` in leaf `node`."""
        lo = self.Xt[feature, self.order[feature, pos]]
        hi = self.Xt[feature, self.order[feature, pos + 1]]
        return float(K.midpoint(lo, hi))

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
            self.cache_feat[child] = feature  # scan hint: children often split on their parent's feature
        self.leaves.remove(node)
        self.leaves += [lc, rc]
        self.leaves.sort()
        self._invalidate_after_split(node)
        self._refresh_returns()
        return lc, rc

    def _invalidate_after_split(self, node: int) -> None:
        """Drop the cached 0-1 best splits that the split of `node` may have changed.

        A leaf's sweep depends on the returns of the ends of the preferences touching it; splitting
        `node` changes only the returns of trajectories visiting it (A). So a leaf stays valid iff no
        trajectory in it is in A or shares a strict preference with one in A.
        """
        in_a = self.counts[:, node] > 0
        touched = in_a.copy()
        hit = in_a[self.pa] | in_a[self.pb]
        touched[self.pa[hit]] = True
        touched[self.pb[hit]] = True
        leaves = np.asarray(self.leaves)
        valid = self.cache_valid[leaves]
        if valid.any():
            cand = leaves[valid]
            stale = (self.counts[touched][:, cand] > 0).any(axis=0)
            self.cache_valid[cand[stale]] = False
        self.cache_valid[node] = False
        for child in (self.left[node], self.right[node]):
            self.cache_valid[child] = False

    # -- 0-1 split search ----------------------------------------------------------------------------

    def best_split_01(self, use_bound: bool = True) -> tuple[int, int, int, int] | None:
        """The 0-1 best split of the current tree: (wrong count after it, node, feature, position).

        With `use_bound`, returns None unless some split strictly lowers the wrong count (and then the
        best one); without it, the best candidate overall (None only when no leaf has a threshold).
        Ties: lowest node id, then feature, then threshold.
        """
        leaves = np.asarray(self.leaves, dtype=np.int64)
        const = np.zeros(len(leaves), dtype=np.int64)
        loss, node = K.best_splits_01(
            self.Xt, self.order, self.step_traj, self.y, self.G, leaves, self.seg_start, self.seg_end,
            self.node_sum, self.pa, self.pb, self.sgn, self.tp_ptr, self.tp_idx, self.n_traj, self.tol,
            self.wrong, use_bound, self.cache_valid, self.cache_exact, self.cache_best, self.cache_feat,
            self.cache_pos, const, self.margin, self.window, self.leaf_window, self.sweep_stats,
        )
        if node < 0:
            return None
        return int(loss), int(node), int(self.cache_feat[node]), int(self.cache_pos[node])

    # -- variance split search -----------------------------------------------------------------------

    def best_split_var(self) -> tuple[float, int, int, int] | None:
        """The best CART split over all leaves: (SSE reduction, node, feature, position), or None.

        The reduction is local to a leaf, so each leaf is scanned once and its result kept. Ties (within a
        relative 1e-10, i.e. rounding) go to the lowest node id, then feature, then threshold.
        """
        min_diff = _EQ_REL_TOL * self.ymax
        best: tuple[float, int, int, int] | None = None
        for node in self.leaves:
            if np.isnan(self.var_gain[node]):
                st, en = int(self.seg_start[node]), int(self.seg_end[node])
                if en - st < 2:
                    gain, f, pos = 0.0, -1, -1
                else:
                    gain, f, pos = K.best_split_var(
                        self.Xt, self.order, self.y, st, en, float(self.node_sum[node]), min_diff
                    )
                self.var_gain[node], self.var_feat[node], self.var_pos[node] = gain, f, pos
            clearly_better = best is None or self.var_gain[node] > best[0] * (1 + K.GAIN_REL_TIE)
            if self.var_pos[node] >= 0 and clearly_better:
                best = (float(self.var_gain[node]), node, int(self.var_feat[node]), int(self.var_pos[node]))
        return best

    # -- pruning -------------------------------------------------------------------------------------

    def prune_sequence(self) -> list[dict[str, Any]]:
        """Merge sibling leaves greedily back to the root, lowest 0-1 loss first.

        Does not change the grower. Returns one entry per tree size, from the grown size down to 1:
        {n_leaves, wrong, merged} where `merged` is the node whose children were merged to reach this
        size (None for the grown tree). Ties go to the highest node id (the most recent split).
        """
        n_nodes = self.n_nodes
        is_leaf = self.feature[:n_nodes] < 0
        value = self.value
        counts = np.ascontiguousarray(self.counts[:, :n_nodes])
        left, right = self.left[:n_nodes], self.right[:n_nodes]
        G = self.G.copy()
        seq: list[dict[str, Any]] = [{"n_leaves": int(is_leaf.sum()), "wrong": self.wrong, "merged": None}]
        while not is_leaf[0]:
            internal = ~is_leaf
            cands = np.flatnonzero(internal & is_leaf[np.maximum(left, 0)] & is_leaf[np.maximum(right, 0)])
            wrong = K.merge_wrong(cands, left, right, value, counts, G, self.pa, self.pb, self.sgn, self.tol)
            best = int(np.min(wrong))
            node = int(cands[np.flatnonzero(wrong == best)[-1]])
            is_leaf[node] = True
            leaves = np.flatnonzero(is_leaf & _reachable(left, right, is_leaf))
            G = counts[:, leaves] @ value[leaves]
            w = int(K.count_wrong(G, self.pa, self.pb, self.sgn, self.tol))
            seq.append({"n_leaves": len(leaves), "wrong": w, "merged": node})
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


# -------------------------------------------------------------------------------------------------
# the whole fit
# -------------------------------------------------------------------------------------------------


def fit_reward_tree(
    X: Any,
    traj: Any,
    prefs_a: Any,
    prefs_b: Any,
    prefs_p: Any,
    split: str = "0-1",
    alpha: float = 2.5e-3,
    max_leaves: int = 100,
    feature_names: Sequence[str] | None = None,
    rng: np.random.Generator | int | None = None,
    return_sign: str = "positive",
    max_iter: int = RETURN_MAX_ITER,
) -> RewardTree:
    """Fit a reward tree to trajectories and pairwise preferences (all four stages).

    Args:
        X: [n_steps, F] features, trajectories concatenated (rows of one trajectory contiguous).
        traj: [n_steps] integer trajectory id of each row.
        prefs_a, prefs_b, prefs_p: preferences; p = P(a preferred to b) in [0, 1], 0.5 a tie.
        split: "0-1" (the paper's criterion) or "var" (CART variance baseline).
        alpha: size penalty per leaf on the fractional 0-1 loss in pruning.
        max_leaves: growth limit L_max.
        feature_names: F names (default x0, x1, ...).
        rng: generator or seed for the initial g (default seed 0); the fit is deterministic given it.
        return_sign: common sign of the normalised g, "positive" or "negative".
        max_iter: cap on Adam steps of return estimation (warns when reached).

    Returns:
        The pruned RewardTree, with provenance for every leaf and `fit_info` holding g per trajectory,
        losses, the growth and pruning history (growth-time node ids, with the grown tree's arrays),
        warnings and timings.

    Raises:
        JetxError: for inputs that break the trajectory-data contract.
    """
    global _fits_in_process
    t_start = time.perf_counter()
    if split not in SPLITS:
        raise JetxError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    if not (np.isfinite(alpha) and alpha >= 0):
        raise JetxError(f"alpha must be a finite number >= 0, got {alpha}")
    if not 1 <= int(max_leaves) <= MAX_LEAVES:
        raise JetxError(f"max_leaves must be in 1..{MAX_LEAVES}, got {max_leaves}")
    max_leaves = int(max_leaves)
    X, traj, a, b, p, names = _check_inputs(X, traj, prefs_a, prefs_b, prefs_p, feature_names)
    if rng is None or isinstance(rng, (int, np.integer)):
        seed = 0 if rng is None else int(rng)
        rng = np.random.default_rng(seed)
    else:
        seed = None
    notes: list[str] = []

    def warn(msg: str) -> None:
        notes.append(msg)
        warnings.warn(msg, TreeFitWarning, stacklevel=3)

    # -- the trajectories that take part --------------------------------------------------------------
    all_ids = np.unique(traj)
    used_ids = np.unique(np.concatenate([a, b]))
    unused_ids = np.setdiff1d(all_ids, used_ids)
    step_mask = np.isin(traj, used_ids)
    Xu = X[step_mask]
    step_traj = np.searchsorted(used_ids, traj[step_mask])
    n_traj = len(used_ids)
    lengths = np.bincount(step_traj, minlength=n_traj)
    ia = np.searchsorted(used_ids, a)
    ib = np.searchsorted(used_ids, b)
    n_comp = _components(n_traj, ia, ib)
    if n_comp > 1:
        warn(f"the preference graph has {n_comp} disconnected parts; returns of different parts are "
             "not comparable, so the tree may order them arbitrarily")

    # -- stage 1: return estimation ---------------------------------------------------------------------
    t0 = time.perf_counter()
    g, ret_info = estimate_returns(n_traj, ia, ib, p, lengths, rng, return_sign, max_iter)
    if not ret_info["converged"]:
        warn(f"return estimation stopped at the {max_iter}-step cap before the loss settled "
             f"(last change >= {RETURN_TOL})")
    t_ret = time.perf_counter() - t0

    # -- stage 2 targets and the strict preferences ---------------------------------------------------
    y = (g / lengths)[step_traj]
    strict = p != 0.5
    pa, pb = ia[strict], ib[strict]
    sgn = np.where(p[strict] > 0.5, 1.0, -1.0)
    n_strict = int(strict.sum())
    if n_strict == 0:
        warn("all preferences are ties (p = 0.5): the 0-1 loss is undefined, so the tree stays a single leaf"
             if split == "0-1" else "all preferences are ties (p = 0.5): pruning has no 0-1 loss to use")
    tol = _EQ_REL_TOL * float(lengths.max()) * float(np.max(np.abs(y)))
    frac = (lambda w: w / n_strict) if n_strict else (lambda w: 0.0)

    # -- stage 3: growth ---------------------------------------------------------------------------------
    t0 = time.perf_counter()
    grower = TreeGrower(Xu, step_traj, y, n_traj, pa, pb, sgn, tol, max_leaves)
    growth: list[dict[str, Any]] = []
    mismatches = 0
    while len(grower.leaves) < max_leaves:
        if split == "0-1":
            cand = grower.best_split_01() if n_strict else None
            if cand is None:
                break
            expect, node, f, pos = cand
        else:
            vcand = grower.best_split_var()
            if vcand is None:
                break
            _, node, f, pos = vcand
            expect = None
        thr = grower.threshold_at(node, f, pos)
        grower.split(node, f, thr)
        if expect is not None and expect != grower.wrong:
            mismatches += 1  # cannot happen unless returns sit exactly at the tolerance edge
        growth.append({"node": int(node), "feature": names[f], "threshold": thr,
                       "n_leaves": len(grower.leaves), "loss_01": frac(grower.wrong)})
    if mismatches:
        notes.append(f"{mismatches} split(s) where the fast and from-scratch 0-1 losses differed")
    t_grow = time.perf_counter() - t0

    # -- stage 4: pruning -------------------------------------------------------------------------------
    t0 = time.perf_counter()
    seq = grower.prune_sequence()
    objective = [frac(s["wrong"]) + alpha * s["n_leaves"] for s in seq]
    best_obj = min(objective)
    # ties go to the smaller tree: the last (smallest) size reaching the minimum
    keep = max(i for i, o in enumerate(objective) if o == best_obj)
    is_leaf = grower.feature[: grower.n_nodes] < 0
    for s in seq[1 : keep + 1]:
        is_leaf[s["merged"]] = True
    tree = _build_tree(grower, is_leaf, names, used_ids, g)
    t_prune = time.perf_counter() - t0

    # -- report ------------------------------------------------------------------------------------------
    rows = np.flatnonzero(step_mask)
    final_ids, final_returns = tree.returns(X[rows], traj[rows])
    final_wrong = int(K.count_wrong(final_returns, pa, pb, sgn, tol))
    grown_n = grower.n_nodes
    fit_info: dict[str, Any] = {
        "split": split,
        "alpha": float(alpha),
        "max_leaves": max_leaves,
        "seed": seed,
        "n_steps": int(X.shape[0]),
        "n_trajectories": int(len(all_ids)),
        "n_used": int(n_traj),
        "unused_traj": unused_ids.tolist(),
        "n_preferences": int(len(p)),
        "n_ties": int(len(p) - n_strict),
        "n_strict": n_strict,
        "n_components": int(n_comp),
        "equal_tol": tol,
        "return_estimation": {**ret_info, "traj": used_ids.tolist(), "g": g.tolist(),
                              "mean_length": float(np.mean(lengths))},
        "loss_01": frac(final_wrong),
        "loss_01_root": frac(seq[-1]["wrong"]),
        "loss_01_grown": frac(seq[0]["wrong"]),
        "n_leaves": int(tree.n_leaves),
        "n_leaves_grown": int(seq[0]["n_leaves"]),
        "growth": growth,
        "pruning": [
            {"n_leaves": s["n_leaves"], "loss_01": frac(s["wrong"]), "objective": o,
             "merged": s["merged"],
             "removed": None if s["merged"] is None else
             {"feature": names[int(grower.feature[s["merged"]])],
              "threshold": float(grower.threshold[s["merged"]])}}
            for s, o in zip(seq, objective)
        ],
        "pruned_to": int(seq[keep]["n_leaves"]),
        "grown_tree": {
            "feature": grower.feature[:grown_n].tolist(),
            "threshold": [None if not np.isfinite(t) else float(t) for t in grower.threshold[:grown_n]],
            "left": grower.left[:grown_n].tolist(),
            "right": grower.right[:grown_n].tolist(),
        },
        "warnings": notes,
        "kernel": "numba",
        "timings": {"return_s": t_ret, "growth_s": t_grow, "pruning_s": t_prune,
                    "total_s": time.perf_counter() - t_start, "first_in_process": _fits_in_process == 0},
    }
    _fits_in_process += 1
    tree.fit_info = fit_info
    return tree


def _build_tree(
    grower: TreeGrower, is_leaf: np.ndarray, names: list[str], used_ids: np.ndarray, g: np.ndarray
) -> RewardTree:
    """The RewardTree of the grower's tree cut at `is_leaf`, nodes renumbered depth first."""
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
    value = grower.value[order].astype(np.float64)
    for old, i in new_id.items():
        if not is_leaf[old]:
            feature[i] = grower.feature[old]
            threshold[i] = grower.threshold[old]
            left[i] = new_id[int(grower.left[old])]
            right[i] = new_id[int(grower.right[old])]
    tree = RewardTree(names, feature, threshold, left, right, value)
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
